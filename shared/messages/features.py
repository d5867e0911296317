"""The featurizer's answer: the 127 features of the object of interest (thesis §5.1), robot frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from graspling.shared.codec import array_field
from graspling.shared.feature_schema import FEATURE_COUNT

# Which box the first seven features describe (docs/featurizer.md): "visible", the thesis' min/max of the
# points the camera sees (§5.1), or "completed", that box completed behind them
BoxKind = Literal["visible", "completed"]


@dataclass(frozen=True)
class FeaturesRequest:
    """``featurizer/features``: featurize a frame that shows scene ``min_scene_seq`` or later."""

    SCHEMA: ClassVar[str] = "FeaturesRequest"
    VERSION: ClassVar[int] = 1

    min_scene_seq: int = 0
    timeout_s: float = 3.0


@dataclass(frozen=True)
class ObjectFeatures:
    """``featurizer/features`` reply and ``featurizer/object`` samples (docs/featurizer.md).

    ``values`` follow the names of the feature set ``feature_set`` names (see
    :func:`graspling.shared.feature_schema.feature_names_of`); the first seven are ``bbox_size`` (x, y, z),
    ``bbox_center`` (x, y, z) and ``bbox_yaw``, repeated below as fields for callers that only want the box.
    """

    SCHEMA: ClassVar[str] = "ObjectFeatures"
    VERSION: ClassVar[int] = 3  # 2: bbox_kind; 3: feature_set (the id of the names) instead of the 127 names

    stamp: float  # s, the featurized frame's stamp (its capture time), not when it was featurized
    frame_seq: int  # the kinect frame featurized
    scene_seq: int  # the scene it shows
    feature_set: str  # the id of the ordered FEATURE_COUNT names (graspling.shared.feature_schema.FEATURE_SET)
    point_count: int  # points of the object of interest
    candidates: int  # objects found standing on the table in the workspace (the object of interest,
    #                  the one with the most points, is one of them)
    bbox_yaw: float  # rad in [-pi/2, pi/2): the footprint's longer edge from robot x; 0 for round objects
    bbox_kind: BoxKind  # the box the first seven values describe: the visible points' or the completed one
    values: np.ndarray = array_field("<f8", (FEATURE_COUNT,))
    bbox_center: np.ndarray = array_field("<f8", (3,), doc="m, robot frame")
    bbox_size: np.ndarray = array_field("<f8", (3,), doc="m, axis-aligned extents in the robot frame")
