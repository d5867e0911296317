"""Foxglove's well-known schemas for graspling's frames and joints, so a recording opens in Foxglove as is.

    graspling record kinect/points kinect/depth icub/right_arm/state --out r.mcap --seconds 5
    # then open r.mcap in Foxglove: foxglove/kinect/points is a 3D panel, foxglove/kinect/depth an image

Only mirrors: a replay reads the graspling channels and ignores these (see :mod:`.mcap_format`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from foxglove.messages import (
    JointState,
    JointStates,
    PackedElementField,
    PackedElementFieldNumericType,
    PointCloud,
    RawImage,
    Timestamp,
)

from graspling.services.icub_sim.robot_model import ARM_JOINT_NAMES  # iCub's URDF names, ArmState's order
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.keys import AnyKey

CAMERA_FRAME = "kinect"
_XYZ_FIELDS = [
    PackedElementField(name=name, offset=4 * index, type=PackedElementFieldNumericType.Float32)
    for index, name in enumerate("xyz")
]

# which keys are mirrored, and under which topic (after the "foxglove/" prefix): the frames under their
# own key's path, the arm's joints as "<the arm key's first part>/joints", Foxglove's name for the panel
MIRRORED_TOPICS = {
    keys.KINECT_POINTS.path: keys.KINECT_POINTS.path,
    keys.KINECT_DEPTH.path: keys.KINECT_DEPTH.path,
    keys.ARM_STATE.path: keys.ARM_STATE.path.partition("/")[0] + "/joints",
}


def _timestamp(stamp_s: float) -> Timestamp:
    return Timestamp.from_epoch_secs(stamp_s)


def point_cloud(frame: m.PointCloudFrame) -> PointCloud:
    """The organized cloud as Foxglove's PointCloud: x, y, z float32 packed, NaN where no return."""
    points = np.ascontiguousarray(frame.points, dtype="<f4")
    return PointCloud(
        timestamp=_timestamp(frame.stamp),
        frame_id=CAMERA_FRAME,
        point_stride=12,
        fields=_XYZ_FIELDS,
        data=points.tobytes(),
    )


def depth_image(frame: m.DepthFrame) -> RawImage:
    """The depth in millimetres as a 16UC1 image (0 = no return)."""
    depth = np.ascontiguousarray(frame.depth_mm, dtype="<u2")
    height, width = depth.shape
    return RawImage(
        timestamp=_timestamp(frame.stamp),
        frame_id=CAMERA_FRAME,
        width=width,
        height=height,
        encoding="16UC1",
        step=2 * width,
        data=depth.tobytes(),
    )


def joint_states(state: m.ArmState) -> JointStates:
    """The arm's and the hand's joint angles, named (the hand's joints by their index)."""
    arm = zip(ARM_JOINT_NAMES, state.arm_joints, strict=True)
    joints = [JointState(name=name, position=float(v)) for name, v in arm]
    joints += [JointState(name=f"r_hand_{index}", position=float(v)) for index, v in enumerate(state.hand_joints)]
    return JointStates(timestamp=_timestamp(state.stamp), joints=joints)


_CONVERTERS: dict[str, Callable[[Any], Any]] = {
    keys.KINECT_POINTS.path: point_cloud,
    keys.KINECT_DEPTH.path: depth_image,
    keys.ARM_STATE.path: joint_states,
}


def mirror(key: AnyKey, message: Any) -> tuple[str, Any, bytes] | None:
    """(topic without the prefix, schema, encoded bytes) of the mirror of ``message``, or None if its key
    has no Foxglove counterpart."""
    convert = _CONVERTERS.get(key.path)
    if convert is None:
        return None
    converted = convert(message)
    return MIRRORED_TOPICS[key.path], type(converted).get_schema(), converted.encode()
