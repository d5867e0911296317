"""The featurizer's answer: the 127 features of the object of interest (thesis §5.1), robot frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from graspling.shared.codec import array_field

FEATURE_COUNT = 127


@dataclass(frozen=True)
class FeaturesRequest:
    """``featurizer/features``: featurize a frame that shows scene ``min_scene_seq`` or later."""

    SCHEMA: ClassVar[str] = "FeaturesRequest"
    VERSION: ClassVar[int] = 1

    min_scene_seq: int = 0
    timeout_s: float = 3.0


@dataclass(frozen=True)
class ObjectFeatures:
    """``featurizer/features`` reply and ``featurizer/object`` samples."""

    SCHEMA: ClassVar[str] = "ObjectFeatures"
    VERSION: ClassVar[int] = 1

    stamp: float
    frame_seq: int  # the kinect frame featurized
    scene_seq: int  # the scene it shows
    names: list[str]  # FEATURE_COUNT names, in the documented stable order
    point_count: int  # points of the object of interest
    candidates: int  # object clusters found on the table (the object of interest is one of them)
    bbox_yaw: float  # rad, yaw of the yaw-only box on the table plane
    values: np.ndarray = array_field("<f8", (FEATURE_COUNT,))
    bbox_center: np.ndarray = array_field("<f8", (3,), doc="m, robot frame")
    bbox_size: np.ndarray = array_field("<f8", (3,), doc="m, axis-aligned extents in the robot frame")
