"""Small geometric building blocks of the featurizer: rigid transforms, the RANSAC table plane, and the
minimum-area yaw-only rectangle of a footprint."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError


def transform_points(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Apply a 4x4 homogeneous transform to (N, 3) points; float32 in, float32 out (the cloud's dtype)."""
    rotation = transform[:3, :3].astype(points.dtype)
    translation = transform[:3, 3].astype(points.dtype)
    return np.asarray(points @ rotation.T + translation)


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . p + offset = 0`` with a unit ``normal`` pointing up (positive robot z)."""

    normal: np.ndarray  # (3,), unit
    offset: float  # m
    inlier_count: int  # points of the fitting sample within the inlier distance

    def height_of(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of (N, 3) points above the plane, m (positive on the normal's side)."""
        return np.asarray(points @ self.normal.astype(points.dtype) + np.asarray(self.offset, points.dtype))

    def z_at(self, x: float, y: float) -> float:
        """The plane's z at robot-frame (x, y): where an object standing there touches the table."""
        nx, ny, nz = self.normal
        return float(-(self.offset + nx * x + ny * y) / nz)

    def tilt_deg(self) -> float:
        """Angle between the plane's normal and the robot's z axis, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))


def fit_horizontal_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    *,
    iterations: int,
    inlier_distance: float,
    max_tilt_deg: float,
    score_points: int = 2000,
) -> Plane | None:
    """RANSAC: the plane with the most points within ``inlier_distance`` (m) among planes tilted at most
    ``max_tilt_deg`` from horizontal, refined by least squares on its inliers; None if no such plane.

    All ``iterations`` hypotheses are scored at once (one (n, iterations) distance matrix) on a random
    ``score_points`` of the points - enough to rank planes that differ by thousands of inliers - which is
    what makes RANSAC cheap in numpy; the refinement and the final count use every point. The tilt limit
    keeps walls and the robot's body from winning.
    """
    if len(points) < 3:
        return None
    scored = points if len(points) <= score_points else points[rng.choice(len(points), score_points, replace=False)]
    samples = scored[rng.integers(0, len(scored), size=(iterations, 3))].astype(np.float64)
    normals = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-9
    normals[usable] /= lengths[usable, None]
    normals[normals[:, 2] < 0] *= -1.0
    usable &= normals[:, 2] >= np.cos(np.radians(max_tilt_deg))
    if not usable.any():
        return None
    normals, samples = normals[usable], samples[usable]
    offsets = -np.einsum("ij,ij->i", normals, samples[:, 0])
    distances = np.abs(scored @ normals.T.astype(points.dtype) + offsets.astype(points.dtype))
    best = int(np.argmax((distances < inlier_distance).sum(axis=0)))
    best_distance = np.abs(points @ normals[best].astype(points.dtype) + points.dtype.type(offsets[best]))
    inliers = points[best_distance < inlier_distance].astype(np.float64)
    # Least-squares refinement: the plane through the inliers' centroid normal to their least spread.
    centroid = inliers.mean(axis=0)
    centred = inliers - centroid
    normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]  # direction of least spread
    if normal[2] < 0:
        normal = -normal
    if normal[2] < np.cos(np.radians(max_tilt_deg)):
        return None
    offset = -float(normal @ centroid)
    inlier_count = int((np.abs(points @ normal.astype(points.dtype) + offset) < inlier_distance).sum())
    return Plane(normal=normal, offset=offset, inlier_count=inlier_count)


@dataclass(frozen=True)
class Rectangle:
    """A rectangle in the x-y plane: centre, edge lengths, and the yaw of its ``length`` edge."""

    center: np.ndarray  # (2,), m
    length: float  # m, the longer edge
    width: float  # m, the shorter edge
    yaw: float  # rad in [-pi/2, pi/2): direction of the longer edge from the robot x axis

    def corners(self) -> np.ndarray:
        """The four corners, (4, 2), counter-clockwise."""
        along = np.array([np.cos(self.yaw), np.sin(self.yaw)]) * self.length / 2
        across = np.array([-np.sin(self.yaw), np.cos(self.yaw)]) * self.width / 2
        return np.asarray(self.center + np.array([along + across, -along + across, -along - across, along - across]))


def wrap_half_turn(angle: float) -> float:
    """An undirected line's angle in [-pi/2, pi/2)."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def min_area_rectangle(xy: np.ndarray) -> Rectangle:
    """The minimum-area rectangle enclosing (N, 2) points (rotating calipers over the convex hull edges:
    one side of the optimal rectangle lies on a hull edge, so trying each edge direction is exact)."""
    try:
        hull = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        hull = xy  # collinear or too few points: every point is on the "hull"
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.arctan2(edges[:, 1], edges[:, 0]) % (np.pi / 2))
    cos, sin = np.cos(angles), np.sin(angles)
    # Hull points in each candidate frame: u along the edge direction, v across it.
    u = hull[:, 0, None] * cos + hull[:, 1, None] * sin
    v = -hull[:, 0, None] * sin + hull[:, 1, None] * cos
    extent_u, extent_v = u.max(0) - u.min(0), v.max(0) - v.min(0)
    best = int(np.argmin(extent_u * extent_v))
    mid_u, mid_v = (u[:, best].max() + u[:, best].min()) / 2, (v[:, best].max() + v[:, best].min()) / 2
    center = np.array([mid_u * cos[best] - mid_v * sin[best], mid_u * sin[best] + mid_v * cos[best]])
    yaw, length, width = float(angles[best]), float(extent_u[best]), float(extent_v[best])
    if width > length:
        yaw, length, width = yaw + np.pi / 2, width, length
    return Rectangle(center=center, length=length, width=width, yaw=wrap_half_turn(yaw))
