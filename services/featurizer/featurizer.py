"""The featurizer's logic: one organized Kinect frame and the camera's calibration in, the object of
interest's 127 features out (thesis §5.1). Plain numpy; nothing here knows about the bus.

    from graspling.services.featurizer.featurizer import Featurizer
    result = Featurizer().featurize(points_kinect, kinect_to_robot)   # FeaturizerError if it cannot
    dict(zip(result.names, result.values))

Steps: table-top segmentation (:mod:`segmentation`), depth smoothing along the rays and per-point surface
estimates (:mod:`surface`), the box of the visible points or the completed one (:mod:`box`), the feature
vector (:mod:`features`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspling.services.featurizer.box import BoxConfig, ObjectBox, fit_box
from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.features import feature_vector
from graspling.services.featurizer.geometry import transform_points
from graspling.services.featurizer.segmentation import Segmentation, SegmentationConfig, segment
from graspling.services.featurizer.surface import SurfaceConfig, SurfaceEstimates, estimate_surface, smooth_depth
from graspling.shared.feature_schema import FEATURE_NAMES
from graspling.shared.messages.features import BoxKind


@dataclass(frozen=True)
class FeaturizerConfig:
    """Every parameter of the pipeline, grouped by step."""

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    box: BoxConfig = field(default_factory=BoxConfig)
    # which box the first seven features describe: "visible", the thesis' min/max of the points the camera
    # sees (§5.1), or "completed", that box completed behind them (box.py); every feature of the box follows
    bbox_kind: BoxKind = "visible"
    smoothing_half_window: int = 2  # px: depth is re-fitted over a 5x5 window of the object's pixels
    min_surface_samples: int = 30  # fewer surface estimates and the histograms mean nothing
    seed: int = 0  # RANSAC's sampling; re-seeded per frame, so the same frame gives the same features


@dataclass(frozen=True)
class FeatureResult:
    """The features of one frame's object of interest and what they were computed from."""

    names: tuple[str, ...]  # FEATURE_NAMES
    values: np.ndarray  # (127,) float64, finite
    box: ObjectBox
    segmentation: Segmentation
    points: np.ndarray  # (N, 3) float32, robot frame: the object's depth-smoothed points
    surface: SurfaceEstimates
    camera_position: np.ndarray  # (3,) the camera's origin in the robot frame

    def as_dict(self) -> dict[str, float]:
        """Name -> value."""
        return {name: float(value) for name, value in zip(self.names, self.values, strict=True)}


class Featurizer:
    """Turns frames into features; stateless between frames apart from its configuration."""

    def __init__(self, config: FeaturizerConfig | None = None) -> None:
        self.config = config or FeaturizerConfig()

    def featurize(self, points_kinect: np.ndarray, kinect_to_robot: np.ndarray) -> FeatureResult:
        """The object of interest's features in one organized kinect-frame cloud (H, W, 3), NaN = no
        return, with the 4x4 kinect->robot transform. Raises :class:`FeaturizerError` (never anything
        else for bad input): ``bad_request`` for a malformed cloud or transform, ``failed`` for an empty
        frame or no table, ``not_found`` when no object stands on the table in the workspace."""
        config = self.config
        transform = np.asarray(kinect_to_robot, dtype=np.float64)
        segmentation = segment(points_kinect, transform, config.segmentation, np.random.default_rng(config.seed))
        smoothed = smooth_depth(points_kinect, segmentation.rows, segmentation.cols, config.smoothing_half_window)
        points = transform_points(smoothed, transform)
        camera_position = transform[:3, 3].copy()
        surface = estimate_surface(points, segmentation.rows, segmentation.cols, camera_position, config.surface)
        if len(surface.indices) < config.min_surface_samples:
            raise FeaturizerError(
                "failed",
                f"the object shows too little surface: {len(surface.indices)} of its "
                f"{len(points)} points have enough neighbours, {config.min_surface_samples} needed",
            )
        box = fit_box(points, surface.denoised, surface.normals, segmentation.table, config.box, config.bbox_kind)
        values = feature_vector(box, surface)
        if not np.isfinite(values).all():
            bad = [FEATURE_NAMES[i] for i in np.flatnonzero(~np.isfinite(values))]
            raise FeaturizerError(
                "failed", f"non-finite features {bad[:5]}: the object's surface is degenerate", "points"
            )
        return FeatureResult(
            names=FEATURE_NAMES,
            values=values,
            box=box,
            segmentation=segmentation,
            points=points,
            surface=surface,
            camera_position=camera_position,
        )
