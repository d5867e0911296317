"""Rigid-transform helpers and the tessellation of world shapes into triangle meshes.

Everything the camera sees is triangles: boxes exactly, meshes as they come, and cylinders, spheres and
capsules as polyhedra fine enough that no facet strays more than ``FACET_TOLERANCE`` (0.1 mm) from the
true surface, a tenth of the Kinect's depth noise at the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspling.shared import messages as m

FACET_TOLERANCE = 1e-4  # m, the most a facet's middle may lie inside the true curved surface
MIN_SEGMENTS, MAX_SEGMENTS = 12, 96  # facets around an axis, whatever the radius


def segments_for(radius: float) -> int:
    """Facets around an axis so that the chord's sagitta r (1 - cos(pi / n)) stays under FACET_TOLERANCE."""
    needed = np.pi / np.arccos(max(1.0 - FACET_TOLERANCE / max(radius, 1e-9), -1.0))
    return int(np.clip(np.ceil(needed), MIN_SEGMENTS, MAX_SEGMENTS))


# ----------------------------------------------------------------------------------------------- poses


def quaternion_to_matrix(quaternion: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternions (..., 4) in (x, y, z, w) order; normalises them."""
    q = np.asarray(quaternion, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    matrix = np.empty(q.shape[:-1] + (3, 3))
    matrix[..., 0, 0] = 1 - 2 * (y * y + z * z)
    matrix[..., 0, 1] = 2 * (x * y - z * w)
    matrix[..., 0, 2] = 2 * (x * z + y * w)
    matrix[..., 1, 0] = 2 * (x * y + z * w)
    matrix[..., 1, 1] = 1 - 2 * (x * x + z * z)
    matrix[..., 1, 2] = 2 * (y * z - x * w)
    matrix[..., 2, 0] = 2 * (x * z - y * w)
    matrix[..., 2, 1] = 2 * (y * z + x * w)
    matrix[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return matrix


def pose_matrix(position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous matrix of a position (3,) and an (x, y, z, w) quaternion (4,)."""
    matrix = np.eye(4)
    matrix[:3, :3] = quaternion_to_matrix(orientation)
    matrix[:3, 3] = position
    return matrix


def pose_matrices(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous matrices of N positions and N quaternions."""
    count = len(positions)
    matrices = np.zeros((count, 4, 4))
    matrices[:, :3, :3] = quaternion_to_matrix(orientations) if count else np.zeros((0, 3, 3))
    matrices[:, :3, 3] = positions
    matrices[:, 3, 3] = 1.0
    return matrices


def invert_rigid(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (rotation transposed, translation rotated back)."""
    inverse = np.eye(4)
    inverse[:3, :3] = matrix[:3, :3].T
    inverse[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return inverse


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about ``axis`` (Rodrigues' formula)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * (cross @ cross))


def rotation_angle(rotation: np.ndarray) -> float:
    """The angle (rad) of a 3x3 rotation matrix."""
    return float(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Camera-to-world 4x4 of an optical-convention camera (x right, y down, z forward) at ``eye``
    looking at ``target``, with ``up`` (world, default +z) appearing upward in the image."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("the camera looks along its up vector; choose another up")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = right, down, forward, eye
    return matrix


# ------------------------------------------------------------------------------------------- triangles


@dataclass(frozen=True)
class TriangleMesh:
    """Triangles in some frame. ``closed_outward``: a closed surface whose triangles wind
    counter-clockwise seen from outside, so a rasterizer may skip the ones facing away."""

    vertices: np.ndarray  # (V, 3) float64, m
    triangles: np.ndarray  # (T, 3) int32 indices into vertices
    closed_outward: bool

    def transformed(self, matrix: np.ndarray) -> TriangleMesh:
        """The same mesh with its vertices moved by a 4x4 rigid transform."""
        vertices = self.vertices @ matrix[:3, :3].T + matrix[:3, 3]
        return TriangleMesh(vertices, self.triangles, self.closed_outward)


def box_mesh(extents: np.ndarray) -> TriangleMesh:
    """A box centred at the origin with the given full extents along x, y, z."""
    half = np.asarray(extents, dtype=np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    vertices = corners * half
    # corner index = 4*ix + 2*iy + iz; each face as two counter-clockwise triangles seen from outside
    triangles = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],  # -x
            [4, 6, 7],
            [4, 7, 5],  # +x
            [0, 4, 5],
            [0, 5, 1],  # -y
            [2, 3, 7],
            [2, 7, 6],  # +y
            [0, 2, 6],
            [0, 6, 4],  # -z
            [1, 5, 7],
            [1, 7, 3],  # +z
        ],
        dtype=np.int32,
    )
    return TriangleMesh(vertices, triangles, closed_outward=True)


def _revolved_mesh(profile_radius: np.ndarray, profile_z: np.ndarray, segments: int) -> TriangleMesh:
    """A closed surface of revolution about z from a profile running from the bottom (radius 0) to the
    top (radius 0); the poles are single vertices."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring_count = len(profile_radius) - 2  # the rings between the two poles
    rings = profile_radius[1:-1, None]
    ring_vertices = np.stack(
        [
            rings * np.cos(angles),
            rings * np.sin(angles),
            np.broadcast_to(profile_z[1:-1, None], rings.shape[:1] + angles.shape),
        ],
        -1,
    )
    vertices = np.concatenate([[[0.0, 0.0, profile_z[0]]], ring_vertices.reshape(-1, 3), [[0.0, 0.0, profile_z[-1]]]])
    bottom, top = 0, len(vertices) - 1
    step = np.arange(segments)
    following = (step + 1) % segments
    faces = [np.stack([np.full(segments, bottom), 1 + following, 1 + step], -1)]
    for ring in range(ring_count - 1):
        lower, upper = 1 + ring * segments, 1 + (ring + 1) * segments
        faces.append(np.stack([lower + step, lower + following, upper + following], -1))
        faces.append(np.stack([lower + step, upper + following, upper + step], -1))
    last = 1 + (ring_count - 1) * segments
    faces.append(np.stack([np.full(segments, top), last + step, last + following], -1))
    return TriangleMesh(vertices, np.concatenate(faces).astype(np.int32), closed_outward=True)


def cylinder_mesh(radius: float, length: float, segments: int | None = None) -> TriangleMesh:
    """A closed cylinder along z, centred at the origin."""
    segments = segments or segments_for(radius)
    half = length / 2.0
    profile_radius = np.array([0.0, radius, radius, 0.0])
    profile_z = np.array([-half, -half, half, half])
    return _revolved_mesh(profile_radius, profile_z, segments)


def ellipsoid_mesh(radii: np.ndarray, segments: int | None = None) -> TriangleMesh:
    """An ellipsoid (a sphere when the radii are equal) centred at the origin."""
    segments = segments or segments_for(float(np.max(radii)))
    rings = max(segments // 2, 4)  # latitude bands: as fine along a meridian as around the axis
    polar = np.linspace(np.pi, 0.0, rings + 1)  # from the bottom pole to the top pole
    unit = _revolved_mesh(np.sin(polar), np.cos(polar), segments)
    return TriangleMesh(unit.vertices * np.asarray(radii, dtype=np.float64), unit.triangles, True)


def capsule_mesh(radius: float, length: float, segments: int | None = None) -> TriangleMesh:
    """A capsule along z: a cylinder of ``length`` (between the hemisphere centres, PyBullet's
    convention) capped by two hemispheres of ``radius``; total extent ``length + 2 radius``."""
    segments = segments or segments_for(radius)
    half_rings = max(segments // 4, 2)  # latitude bands per hemisphere
    polar_bottom = np.linspace(np.pi, np.pi / 2.0, half_rings + 1)
    polar_top = np.linspace(np.pi / 2.0, 0.0, half_rings + 1)
    profile_radius = np.concatenate([radius * np.sin(polar_bottom), radius * np.sin(polar_top)])
    profile_z = np.concatenate(
        [radius * np.cos(polar_bottom) - length / 2.0, radius * np.cos(polar_top) + length / 2.0]
    )
    return _revolved_mesh(profile_radius, profile_z, segments)


class ShapeError(ValueError):
    """A shape the camera cannot render (unknown kind, bad size, broken mesh)."""


def shape_mesh(shape: m.Shape) -> TriangleMesh:
    """The triangles of one world shape, in its body's frame (the shape's local pose applied)."""
    size = np.asarray(shape.size, dtype=np.float64)
    if shape.kind == "mesh":
        if shape.vertices is None or shape.triangles is None:
            raise ShapeError("a mesh shape needs vertices and triangles")
        vertices = np.asarray(shape.vertices, dtype=np.float64)
        triangles = np.asarray(shape.triangles, dtype=np.int32)
        if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(vertices)):
            raise ShapeError(f"mesh triangle indices outside 0..{len(vertices) - 1}")
        # Winding of a foreign mesh is unknown: never cull its triangles.
        mesh = TriangleMesh(vertices, triangles, closed_outward=False)
    else:
        if not np.all(size > 0.0) or not np.all(size < 100.0):
            raise ShapeError(f"{shape.kind} size must be positive and below 100 m, got {size.tolist()}")
        if shape.kind == "box":
            mesh = box_mesh(size)
        elif shape.kind == "cylinder":
            mesh = cylinder_mesh(size[0] / 2.0, size[2])
        elif shape.kind == "sphere":
            mesh = ellipsoid_mesh(size / 2.0)
        elif shape.kind == "capsule":
            mesh = capsule_mesh(size[0] / 2.0, size[2])
        else:
            raise ShapeError(f"unknown shape kind {shape.kind!r}")
    return mesh.transformed(pose_matrix(shape.local_position, shape.local_orientation))


def merge_meshes(meshes: list[TriangleMesh]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate meshes into (vertices, triangles, cullable-per-triangle) arrays."""
    if not meshes:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, bool)
    offsets = np.cumsum([0] + [len(mesh.vertices) for mesh in meshes[:-1]])
    vertices = np.concatenate([mesh.vertices for mesh in meshes])
    triangles = np.concatenate([mesh.triangles + offset for mesh, offset in zip(meshes, offsets, strict=True)])
    cullable = np.concatenate([np.full(len(mesh.triangles), mesh.closed_outward) for mesh in meshes])
    return vertices, triangles.astype(np.int32), cullable
