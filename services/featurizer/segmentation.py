"""Table-top segmentation: find the table, the points above it, group them, pick the object of interest.

This is the thesis' PCL table-top pipeline (§5.1: SAC plane, then region growing above it) done in numpy
on the organized Kinect cloud, in the ``robot`` frame:

1. **Table.** The frame is sampled every ``table_stride`` pixels; the samples whose x-y lies over the
   workspace (grown by ``crop_margin``) go to a RANSAC plane fit that only accepts near-horizontal planes.
   The table is therefore *the dominant horizontal plane under the workspace*: the floor is hidden under
   the table there, and a wall or the robot's body is not horizontal. Its height is detected, never assumed.
2. **Crop.** The samples standing between ``min_height`` and ``max_height`` above that plane, over the grown
   workspace, give a pixel rectangle; only that rectangle of the full-resolution frame is transformed
   and tested point by point (a few thousand points instead of 307,200).
3. **Region growing.** Points above the table are connected to their neighbours within ``grow_reach``
   pixels in the image when they are closer than ``grow_distance`` in space; connected components are the
   clusters (the organized cloud makes neighbour search free).
4. **Object of interest.** A cluster is a *candidate* when it has at least ``min_cluster_points`` points,
   rests on the table (its lowest point is within ``support_gap`` of the plane, so an arm link or hand
   hovering above the table is not an object), its centroid lies inside the workspace (so clutter beyond
   it is not), and it is whole inside the crop (no point within ``boundary_tolerance`` of the grown
   workspace's sides or of the ``max_height`` ceiling: a cluster that goes on beyond them is part of
   something larger - the robot's arm reaching in from above or from its side of the table, its body at
   the table's edge - since an object in the workspace is at most ``crop_margin`` from its edge and far
   below the ceiling). The object of interest is the candidate with the most points; the number of
   candidates is reported so a caller sees when there were several.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.geometry import Plane, fit_horizontal_plane, transform_points


@dataclass(frozen=True)
class SegmentationConfig:
    """Where objects are and how the table-top segmentation separates them (robot frame, metres)."""

    workspace_x: tuple[float, float] = (-0.52, -0.18)  # m: the table region objects are placed in
    workspace_y: tuple[float, float] = (-0.08, 0.38)  # m: (objects at x -0.45..-0.25, y 0..0.3)
    crop_margin: float = 0.08  # m: the workspace is grown by this for the table fit and the crop, so an
    #                            object whose centre is near the edge is not cut (objects are <= 8 cm)
    table_stride: int = 4  # px: the table is fitted on every 4th pixel of every 4th row (19,200 samples)
    ransac_iterations: int = 64  # hypotheses; the table covers most samples, so 64 is plenty
    ransac_inlier_distance: float = 0.008  # m: about 4 sigma of Kinect depth noise at 1.2 m
    max_table_tilt_deg: float = 20.0  # deg: planes steeper than this are not a table (calibration < 2 deg)
    min_table_points: int = 400  # samples on the plane for it to count as a table (~6% of the crop)
    min_height: float = 0.008  # m above the plane: closer points are table (noise) not object
    max_height: float = 0.35  # m above the plane: objects are at most 0.20 m tall; above is the arm
    grow_reach: int = 1  # px: 8-connected growing (a lone missing pixel is walked around; 2 would
    #                      also bridge a missing line, at three times the cost)
    grow_distance: float = 0.012  # m: neighbours closer than this belong to the same surface
    min_cluster_points: int = 60  # a smaller cluster is noise or a fragment, not an object
    support_gap: float = 0.03  # m: a candidate's lowest point is at most this far above the table
    boundary_tolerance: float = 0.01  # m: a cluster this close to the crop's sides or ceiling goes on
    #                                   beyond it (an arm, the robot's body): not a candidate


@dataclass(frozen=True)
class Segmentation:
    """The object of interest and what was found around it."""

    table: Plane
    points: np.ndarray  # (N, 3) float32, robot frame: the object of interest
    rows: np.ndarray  # (N,) int: pixel row of each object point in the frame
    cols: np.ndarray  # (N,) int: pixel column
    candidates: int  # clusters that qualified as objects (the object of interest is one of them)
    clusters: int  # all clusters above the table in the crop, qualified or not
    crop: tuple[int, int, int, int]  # row0, row1, col0, col1 of the full-resolution crop


# Half of a (2 * reach + 1)^2 pixel neighbourhood: every unordered neighbour pair is visited once.
def _half_neighbourhood(reach: int) -> list[tuple[int, int]]:
    return [(dr, dc) for dr in range(0, reach + 1) for dc in range(-reach, reach + 1) if (dr, dc) > (0, 0)]


def _in_box(
    xy: np.ndarray, x_range: tuple[float, float], y_range: tuple[float, float], margin: float = 0.0
) -> np.ndarray:
    return (
        (xy[..., 0] >= x_range[0] - margin)
        & (xy[..., 0] <= x_range[1] + margin)
        & (xy[..., 1] >= y_range[0] - margin)
        & (xy[..., 1] <= y_range[1] + margin)
    )


def check_frame(points: np.ndarray, kinect_to_robot: np.ndarray) -> None:
    """Refuse inputs that are not an organized cloud and a rigid transform, with the field at fault."""
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[0] < 8 or points.shape[1] < 8:
        raise FeaturizerError("bad_request", f"expected an organized HxWx3 cloud, got shape {points.shape}", "points")
    transform = np.asarray(kinect_to_robot, dtype=np.float64)
    if transform.shape != (4, 4) or not np.isfinite(transform).all():
        raise FeaturizerError("bad_request", "the kinect->robot transform must be a finite 4x4 matrix", "matrix")
    rotation = transform[:3, :3]
    if (
        not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3)
        or np.linalg.det(rotation) < 0
        or not np.allclose(transform[3], (0, 0, 0, 1))
    ):
        raise FeaturizerError("bad_request", "the kinect->robot transform is not a rigid motion", "matrix")


def segment(
    points_kinect: np.ndarray, kinect_to_robot: np.ndarray, config: SegmentationConfig, rng: np.random.Generator
) -> Segmentation:
    """Find the table and the object of interest in an organized kinect-frame cloud (see module doc).

    Raises :class:`FeaturizerError`: ``failed`` for an empty frame or no table, ``not_found`` when nothing
    on the table qualifies as an object.
    """
    check_frame(points_kinect, kinect_to_robot)
    transform = np.asarray(kinect_to_robot, dtype=np.float64)
    sample = _sample_frame(points_kinect, transform, config.table_stride)
    over_workspace = _in_box(sample.robot, config.workspace_x, config.workspace_y, config.crop_margin)
    table = _fit_table(sample.robot[over_workspace], config, rng)
    row0, row1, col0, col1 = _crop_window(sample, over_workspace, table, points_kinect.shape[:2], config)
    crop_robot, crop_height, above = _points_above_table(points_kinect[row0:row1, col0:col1], transform, table, config)
    cluster_count, labels = _grow_regions(above, crop_robot, config)
    point_rows, point_cols = np.nonzero(above)
    points, heights = crop_robot[above], crop_height[above]
    sizes, qualified, cut = _qualify_clusters(labels, cluster_count, points, heights, config)
    candidates = int(qualified.sum())
    if candidates == 0:
        raise FeaturizerError(
            "not_found",
            f"no object: {cluster_count} cluster(s) above the table, none with at least "
            f"{config.min_cluster_points} points resting on the table inside the workspace "
            f"({int(cut.sum())} reach beyond it: the robot or clutter)",
        )
    chosen = int(np.argmax(np.where(qualified, sizes, -1)))
    members = labels == chosen
    return Segmentation(
        table=table,
        points=points[members],
        rows=point_rows[members] + row0,
        cols=point_cols[members] + col0,
        candidates=candidates,
        clusters=int(cluster_count),
        crop=(row0, row1, col0, col1),
    )


@dataclass(frozen=True)
class _FrameSample:
    """The valid points among every ``stride``-th pixel of every ``stride``-th row, in the robot frame."""

    robot: np.ndarray  # (S, 3): the valid samples, robot frame
    index: np.ndarray  # (S,) int: each sample's flat index in the sampled grid
    grid_columns: int  # columns of the sampled grid (to turn a flat index back into a pixel)
    stride: int  # px between samples


def _sample_frame(points_kinect: np.ndarray, transform: np.ndarray, stride: int) -> _FrameSample:
    """Step 1's sparse sample of the frame; ``failed`` when it holds no valid point."""
    grid = points_kinect[::stride, ::stride]
    sample = grid.reshape(-1, 3)
    # One pass for all three coordinates: a NaN or an infinity anywhere makes the sum non-finite.
    sample_valid = np.isfinite(sample[:, 0] + sample[:, 1] + sample[:, 2])
    if not sample_valid.any():
        raise FeaturizerError("failed", "the frame holds no valid points (empty or all NaN)", "points")
    return _FrameSample(
        robot=transform_points(sample[sample_valid], transform),
        index=np.flatnonzero(sample_valid),
        grid_columns=grid.shape[1],
        stride=stride,
    )


def _fit_table(table_sample: np.ndarray, config: SegmentationConfig, rng: np.random.Generator) -> Plane:
    """Step 1: the dominant horizontal plane of the samples over the workspace; ``failed`` when none is."""
    table = fit_horizontal_plane(
        table_sample,
        rng,
        iterations=config.ransac_iterations,
        inlier_distance=config.ransac_inlier_distance,
        max_tilt_deg=config.max_table_tilt_deg,
    )
    if table is None or table.inlier_count < config.min_table_points:
        found = 0 if table is None else table.inlier_count
        raise FeaturizerError(
            "failed",
            f"no table: no horizontal plane under the workspace ({found} of {len(table_sample)} "
            f"samples on the best one, {config.min_table_points} needed)",
            "points",
        )
    return table


def _crop_window(
    sample: _FrameSample,
    over_workspace: np.ndarray,
    table: Plane,
    frame_shape: tuple[int, int],
    config: SegmentationConfig,
) -> tuple[int, int, int, int]:
    """Step 2: the pixel rectangle (row0, row1, col0, col1) of the samples standing on the table over the
    workspace, a sample's spacing wider on every side; ``not_found`` when nothing stands there."""
    sample_height = table.height_of(sample.robot)
    standing = over_workspace & (sample_height > config.min_height) & (sample_height < config.max_height)
    if not standing.any():
        raise FeaturizerError("not_found", "no object: nothing stands on the table in the workspace")
    stride = sample.stride
    rows = sample.index[standing] // sample.grid_columns * stride
    cols = sample.index[standing] % sample.grid_columns * stride
    height, width = frame_shape
    row0, row1 = max(int(rows.min()) - stride, 0), min(int(rows.max()) + stride + 1, height)
    col0, col1 = max(int(cols.min()) - stride, 0), min(int(cols.max()) + stride + 1, width)
    return row0, row1, col0, col1


def _points_above_table(
    crop: np.ndarray, transform: np.ndarray, table: Plane, config: SegmentationConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2, point by point over the crop: its robot-frame points (NaN where invalid), their heights
    above the table, and the mask of those between ``min_height`` and ``max_height`` over the grown
    workspace."""
    crop_valid = np.isfinite(crop[..., 0] + crop[..., 1] + crop[..., 2])
    crop_robot = np.full(crop.shape, np.nan, dtype=np.float32)
    crop_robot[crop_valid] = transform_points(crop[crop_valid], transform)
    with np.errstate(invalid="ignore"):
        crop_height = table.height_of(crop_robot)
        above = (
            crop_valid
            & (crop_height > config.min_height)
            & (crop_height < config.max_height)
            & _in_box(crop_robot, config.workspace_x, config.workspace_y, config.crop_margin)
        )
    return crop_robot, crop_height, above


def _grow_regions(above: np.ndarray, crop_robot: np.ndarray, config: SegmentationConfig) -> tuple[int, np.ndarray]:
    """Step 3: (cluster count, cluster label of each point above the table in ``np.nonzero`` order).

    Region growing over the organized neighbourhood: pixel pairs up to grow_reach apart whose points are
    closer than grow_distance are joined; shifted image slices compare all pairs of one offset at once.
    """
    index = np.full(above.shape, -1, dtype=np.int64)
    count = int(above.sum())
    index[above] = np.arange(count)
    coordinates = [np.where(above, crop_robot[..., axis], np.nan) for axis in range(3)]
    sources, targets = [], []
    crop_h, crop_w = above.shape
    for dr, dc in _half_neighbourhood(config.grow_reach):
        here = (slice(0, crop_h - dr), slice(max(-dc, 0), crop_w - max(dc, 0)))
        there = (slice(dr, crop_h), slice(max(dc, 0), crop_w + min(dc, 0)))
        squared = sum((coordinate[here] - coordinate[there]) ** 2 for coordinate in coordinates)
        with np.errstate(invalid="ignore"):
            close = squared < np.float32(config.grow_distance**2)  # NaN (not above) compares False
        sources.append(index[here][close])
        targets.append(index[there][close])
    source, target = np.concatenate(sources), np.concatenate(targets)
    graph = coo_matrix((np.ones(len(source), dtype=np.int8), (source, target)), shape=(count, count))
    cluster_count, labels = connected_components(graph, directed=False)
    return int(cluster_count), labels


def _qualify_clusters(
    labels: np.ndarray, cluster_count: int, points: np.ndarray, heights: np.ndarray, config: SegmentationConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 4, per cluster: (its size, whether it is a candidate, whether it reaches beyond the crop)."""
    sizes = np.bincount(labels, minlength=cluster_count)
    order = np.argsort(labels, kind="stable")
    lowest = np.minimum.reduceat(heights[order], np.searchsorted(labels[order], np.arange(cluster_count)))
    # float64: bincount with weights sums them (numpy's stub types every bincount as intp)
    centroid_xy: np.ndarray = np.stack([np.bincount(labels, points[:, axis], cluster_count) for axis in (0, 1)], axis=1)
    centroid_xy /= np.maximum(sizes, 1)[:, None]
    inner = config.crop_margin - config.boundary_tolerance
    at_boundary = ~_in_box(points, config.workspace_x, config.workspace_y, inner) | (
        heights > config.max_height - config.boundary_tolerance
    )
    cut = np.bincount(labels, at_boundary, cluster_count) > 0
    qualified = (
        (sizes >= config.min_cluster_points)
        & (lowest <= config.support_gap)
        & ~cut
        & _in_box(centroid_xy, config.workspace_x, config.workspace_y)
    )
    return sizes, qualified, cut
