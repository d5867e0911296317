"""Small hand-built worlds for the kinect-sim tests: geometry and poses as icub-sim would send them."""

from __future__ import annotations

import numpy as np

from graspling.services.kinect_sim.geometry import look_at, pose_matrix
from graspling.shared import messages as m

IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])


def shape(kind: str, size, position=(0.0, 0.0, 0.0), orientation=IDENTITY_QUATERNION, **mesh) -> m.Shape:
    return m.Shape(
        kind=kind,
        size=np.asarray(size, float),
        local_position=np.asarray(position, float),
        local_orientation=np.asarray(orientation, float),
        **mesh,
    )


def geometry(bodies: dict[str, list[m.Shape]], scene_seq: int = 1) -> m.SceneGeometry:
    return m.SceneGeometry(
        scene_seq=scene_seq, bodies=[m.BodyGeometry(name=name, shapes=shapes) for name, shapes in bodies.items()]
    )


def world_state(poses: dict[str, tuple], scene_seq: int = 1, seq: int = 1) -> m.WorldState:
    names = list(poses)
    positions = np.array([poses[n][0] for n in names], float).reshape(-1, 3)
    orientations = np.array([poses[n][1] if len(poses[n]) > 1 else IDENTITY_QUATERNION for n in names], float).reshape(
        -1, 4
    )
    return m.WorldState(
        stamp=0.0, seq=seq, scene_seq=scene_seq, names=names, positions=positions, orientations=orientations
    )


def matrix(position, orientation=IDENTITY_QUATERNION) -> np.ndarray:
    return pose_matrix(np.asarray(position, float), np.asarray(orientation, float))


# A camera at the origin of its own "world": the camera frame is the world frame.
CAMERA_AT_ORIGIN = np.eye(4)

# The table-top scene of the project, as icub-sim builds it: a table and one object in front of the robot,
# the camera across the table (the default placement), robot frame.
TABLE_TOP = -0.05
TABLE_SIZE = (0.48, 0.80, 0.04)  # x from -0.14 to -0.62, y from -0.35 to 0.45
TABLE_POSITION = (-0.38, 0.05, TABLE_TOP - TABLE_SIZE[2] / 2)


def table_top_scene(object_xy=(-0.35, 0.15), object_size=(0.06, 0.06, 0.15), kind="box", scene_seq=1):
    """(geometry, world state) of the table with one object standing on it."""
    geo = geometry({"table": [shape("box", TABLE_SIZE)], "object": [shape(kind, object_size)]}, scene_seq)
    state = world_state(
        {"table": (TABLE_POSITION,), "object": ((object_xy[0], object_xy[1], TABLE_TOP + object_size[2] / 2),)},
        scene_seq,
    )
    return geo, state


def box_surface_distance(points_world: np.ndarray, box_pose: np.ndarray, extents) -> np.ndarray:
    """Unsigned distance of world points to the surface of a box (pose 4x4, full extents)."""
    local = (points_world - box_pose[:3, 3]) @ box_pose[:3, :3]
    q = np.abs(local) - np.asarray(extents) / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return np.abs(outside + inside)


__all__ = ["look_at"]
