"""What the live view draws, from bus messages: bus-free, so each piece is tested alone.

    from graspling.view import scene
    png = scene.depth_png(scene.depth_mm(frame.points))       # the Kinect's depth, coloured, half size
    points = scene.cloud_in_robot(frame.points, camera_to_robot)   # a decimated cloud in the robot frame
    inside = scene.inside_box(points, features.bbox_center, features.bbox_size)

Everything returned is JSON-ready (lists, floats rounded to what a browser can show) or bytes.
"""

from __future__ import annotations

import io
import json
from collections import defaultdict
from collections.abc import Iterable
from typing import Any

import numpy as np
from matplotlib import colormaps
from PIL import Image

from graspling.services.icub_sim.robot_model import TORSO_PORT_ORDER, ArmKinematics
from graspling.shared import codec
from graspling.shared import messages as m
from graspling.shared.messages.icub import FINGERS, FINGERTIP_TAXELS, PALM_FIRST_SLOT, PALM_TAXELS, SKIN_SLOTS

DEPTH_NEAR_MM = 400  # the colour scale of the depth image: the Kinect's near limit ...
DEPTH_FAR_MM = 2000  # ... to past the far edge of the table
CLOUD_STRIDE = 4  # every 4th pixel in each direction: 160 x 120 = 19,200 points at most
BOX_MARGIN_M = 0.01  # the object's points: those within 1 cm of its box
_TURBO = (colormaps["turbo"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def depth_png(depth_mm: np.ndarray, scale: int = 2) -> bytes:
    """The depth image as a PNG, every ``scale``-th pixel, coloured near (blue) to far (red), no return black."""
    depth = np.asarray(depth_mm)[::scale, ::scale].astype(np.float32)
    level = np.clip((depth - DEPTH_NEAR_MM) / (DEPTH_FAR_MM - DEPTH_NEAR_MM), 0.0, 1.0)
    rgb = _TURBO[(level * 255).astype(np.uint8)]
    rgb[depth <= 0] = 0
    buffer = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(buffer, "PNG", compress_level=1)
    return buffer.getvalue()


def depth_mm(points: np.ndarray) -> np.ndarray:
    """The depth image of an organized cloud (H x W x 3, kinect frame, NaN where no return): z in mm, 0 none."""
    z = np.asarray(points)[..., 2]
    return np.where(np.isfinite(z), np.round(z * 1000.0), 0.0).astype(np.uint16)


def cloud_in_robot(points: np.ndarray, camera_to_robot: np.ndarray, stride: int = CLOUD_STRIDE) -> np.ndarray:
    """An organized cloud's points (every ``stride``-th pixel, returns only) in the robot frame, (N, 3) f4, m."""
    camera = np.asarray(points)[::stride, ::stride].reshape(-1, 3).astype(np.float64)
    camera = camera[np.isfinite(camera).all(axis=1)]
    robot = camera @ np.asarray(camera_to_robot)[:3, :3].T + np.asarray(camera_to_robot)[:3, 3]
    return np.asarray(robot, dtype=np.float32)


def inside_box(points: np.ndarray, center: np.ndarray, size: np.ndarray, margin_m: float = BOX_MARGIN_M) -> np.ndarray:
    """Which points lie in the featurizer's box (axis-aligned in the robot frame) grown by ``margin_m``."""
    half = np.asarray(size) / 2.0 + margin_m
    return np.asarray(np.all(np.abs(points - np.asarray(center)) <= half, axis=1))


def cloud_bytes(points: np.ndarray, object_mask: np.ndarray) -> bytes:
    """The page's cloud: uint32 counts (scene, object), then float32 xyz of the scene and of the object."""
    scene_points = np.ascontiguousarray(points[~object_mask], dtype="<f4")
    object_points = np.ascontiguousarray(points[object_mask], dtype="<f4")
    counts = np.array([len(scene_points), len(object_points)], dtype="<u4")
    return counts.tobytes() + scene_points.tobytes() + object_points.tobytes()


def _rounded(values: Any, digits: int = 4) -> list[Any]:
    return np.round(np.asarray(values, dtype=float), digits).tolist()  # type: ignore[no-any-return]


def geometry_json(geometry: m.SceneGeometry) -> dict[str, Any]:
    """The shapes of every body for three.js: kind, size and local pose, and mesh vertices and triangles."""
    bodies = []
    for body in geometry.bodies:
        shapes = []
        for shape in body.shapes:
            entry: dict[str, Any] = {
                "kind": shape.kind,
                "size": _rounded(shape.size),
                "position": _rounded(shape.local_position),
                "orientation": _rounded(shape.local_orientation, 5),
            }
            if shape.kind == "mesh" and shape.vertices is not None and shape.triangles is not None:
                entry["vertices"] = _rounded(np.asarray(shape.vertices).reshape(-1))
                entry["triangles"] = np.asarray(shape.triangles, dtype=int).reshape(-1).tolist()
            shapes.append(entry)
        bodies.append({"name": body.name, "shapes": shapes})
    return {"scene_seq": geometry.scene_seq, "bodies": bodies}


def json_bytes(document: Any) -> bytes:
    """``document`` as compact JSON (a large one, the geometry, is encoded once and served as it is)."""
    return json.dumps(document, separators=(",", ":")).encode()


def world_json(state: m.WorldState) -> dict[str, Any]:
    """Every body's pose (names as in world/geometry)."""
    return {
        "scene_seq": state.scene_seq,
        "names": list(state.names),
        "positions": _rounded(state.positions),
        "orientations": _rounded(state.orientations, 5),
    }


_MODEL = ArmKinematics()  # iKin's iCubArm chain, torso included, with no joint offsets: the controller's model


def arm_skeleton(arm: m.ArmState, torso: m.TorsoState) -> list[list[float]]:
    """The arm as its joint readings and iKin's chain put it: the origin of each of the 10 joints (torso
    pitch, roll, yaw, then the arm's seven) and the palm, robot frame, m. On a robot without world/state
    (hardware) it is the arm the view draws; beside a simulated body it shows the controller's model."""
    torso_chain = np.asarray(torso.joints)[list(TORSO_PORT_ORDER)]  # the port's yaw, roll, pitch reversed
    frames = _MODEL.frames(np.concatenate([torso_chain, np.asarray(arm.arm_joints)]))
    return _rounded([frame[:3, 3] for frame in frames])


def arm_json(arm: m.ArmState, torso: m.TorsoState | None) -> dict[str, Any]:
    """The palm, the reach's goal, the joints and the kinematic skeleton: what a robot without world/state
    still shows."""
    return {
        "palm_position": _rounded(arm.palm_position),
        "palm_orientation": _rounded(arm.palm_orientation, 5),
        "reach_goal": None if arm.reach_goal is None else _rounded(arm.reach_goal),
        "moving": bool(arm.moving),
        "arm_joints_deg": _rounded(np.degrees(arm.arm_joints), 1),
        "torso_joints_deg": None if torso is None else _rounded(np.degrees(torso.joints), 1),
        "skeleton": None if torso is None else arm_skeleton(arm, torso),
    }


def box_json(features: m.ObjectFeatures) -> dict[str, Any]:
    """The featurizer's box of the object of interest."""
    return {
        "center": _rounded(features.bbox_center),
        "size": _rounded(features.bbox_size),
        "yaw": round(float(features.bbox_yaw), 4),
        "kind": features.bbox_kind,
        "points": int(features.point_count),
        "scene_seq": int(features.scene_seq),
    }


def hand_map() -> list[dict[str, Any]]:
    """Where each of the 108 taxels is drawn on a flat right hand seen from the palm side (units: the page's).

    The palm's 48 taxels as an 8 x 6 grid, each fingertip's 12 as 3 rows of 4 above it (index to little
    left to right, as a right palm facing the viewer shows them), the thumb's to the right of the palm.
    The slots are right_hand_comp's: fingertips 12 each from 0 in FINGERS order, the palm from 96.
    """
    taxels: list[dict[str, Any]] = []
    for row in range(8):
        for column in range(6):
            slot = PALM_FIRST_SLOT + row * 6 + column
            taxels.append({"slot": slot, "part": "palm", "x": 30 + column * 14, "y": 130 + row * 14})
    tips = {"index": (30, 20), "middle": (58, 4), "ring": (86, 12), "little": (112, 36), "thumb": (150, 150)}
    for finger_index, finger in enumerate(FINGERS):
        x0, y0 = tips[finger]
        for index in range(FINGERTIP_TAXELS):
            row, column = divmod(index, 4)
            slot = finger_index * FINGERTIP_TAXELS + index
            taxels.append({"slot": slot, "part": finger, "x": x0 + column * 6, "y": y0 + row * 7})
    assert len(taxels) == len(FINGERS) * FINGERTIP_TAXELS + PALM_TAXELS
    assert max(t["slot"] for t in taxels) < SKIN_SLOTS
    return taxels


def status_json(status: m.CoordinatorStatus) -> dict[str, Any]:
    """The coordinator's status with its tallies per condition and the learning curve they make."""
    return {
        "run_id": status.run_id,
        "mode": status.mode,
        "phase": status.phase,
        "style": status.style,
        "object": status.object,
        "trials": status.trials,
        "successes": status.successes,
        "planned": status.planned,
        "progress": round(status.progress, 4),
        "tallies": [codec.to_builtins(tally) for tally in status.tallies],
        "learning_curve": learning_curve(status.tallies),
        "cross_validation": [
            {
                "style": cv.style,
                "model": cv.model,
                "n_trials": cv.n_trials,
                "axes": {a.axis: [round(a.mean_cm, 3), round(a.std_cm, 3)] for a in cv.axes},
            }
            for cv in status.cross_validation
        ],
    }


def learning_curve(tallies: Iterable[m.Tally]) -> dict[str, dict[str, list[list[float]]]]:
    """Per style and test condition, ``[n stage-2 trials trained on, success rate, attempts]`` so far.

    A learning-curve point's tests run under ``curve-N`` (trained on the first N stage-2 trials); the
    run's own tests are the full-data point, trained on every stage-2 trial of the style.
    """
    stage2: dict[str, int] = defaultdict(int)
    tests: dict[tuple[str, str], list[tuple[int | None, int, int]]] = defaultdict(list)
    for tally in tallies:
        if tally.stage == "stage2" and not tally.run:
            stage2[tally.style] += tally.attempts
        elif tally.stage == "test":
            size = int(tally.run.removeprefix("curve-")) if tally.run.startswith("curve-") else None
            tests[(tally.style, tally.condition)].append((size, tally.attempts, tally.successes))
    curve: dict[str, dict[str, list[list[float]]]] = defaultdict(dict)
    for (style, condition), points in sorted(tests.items()):
        rows = [
            [float(stage2[style] if size is None else size), round(successes / attempts, 4), float(attempts)]
            for size, attempts, successes in points
            if attempts
        ]
        curve[style][condition] = sorted(rows)
    return dict(curve)
