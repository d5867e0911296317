"""The (simulated) Kinect: point clouds, depth, snapshots and the camera-to-robot calibration."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from graspling.shared.codec import array_field

HEIGHT, WIDTH = 480, 640


@dataclass(frozen=True)
class PointCloudFrame:
    """``kinect/points`` and the ``kinect/snapshot`` reply: an organized cloud in the kinect frame."""

    SCHEMA: ClassVar[str] = "PointCloudFrame"
    VERSION: ClassVar[int] = 1

    stamp: float  # s since the epoch: the frame's capture tick on the camera's frame clock
    seq: int  # frames counted from 1 without gaps; kinect/depth carries the same seq for the same reading
    scene_seq: int  # the world scene this frame shows
    points: np.ndarray = array_field(
        "<f4", (HEIGHT, WIDTH, 3), allow_nan=True, doc="m, kinect frame (x right, y down, z forward); NaN = no return"
    )


@dataclass(frozen=True)
class DepthFrame:
    """``kinect/depth``: depth in millimetres (0 = no return) and the pinhole intrinsics."""

    SCHEMA: ClassVar[str] = "DepthFrame"
    VERSION: ClassVar[int] = 1

    stamp: float  # s since the epoch, as the PointCloudFrame of the same seq
    seq: int
    scene_seq: int
    fx: float  # px
    fy: float  # px
    cx: float  # px
    cy: float  # px
    depth_mm: np.ndarray = array_field("<u2", (HEIGHT, WIDTH))


@dataclass(frozen=True)
class SnapshotRequest:
    """``kinect/snapshot``: the newest frame that shows scene ``min_scene_seq`` or later."""

    SCHEMA: ClassVar[str] = "SnapshotRequest"
    VERSION: ClassVar[int] = 1

    min_scene_seq: int = 0
    timeout_s: float = 2.0  # s to wait for such a frame before answering a timeout error


@dataclass(frozen=True)
class Transform:
    """``tf/kinect/robot``: 4x4 homogeneous transform taking kinect-frame points to the robot frame."""

    SCHEMA: ClassVar[str] = "Transform"
    VERSION: ClassVar[int] = 1

    source_frame: str  # "kinect"
    target_frame: str  # "robot"
    stated_error_m: float  # the calibration's stated accuracy, m
    stated_error_deg: float  # the calibration's stated accuracy, degrees
    matrix: np.ndarray = array_field("<f8", (4, 4))
