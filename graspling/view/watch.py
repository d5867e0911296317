"""The view's side of the bus: the newest of every key the page draws, for each robot namespace.

    from graspling.view.watch import Watch
    with Bus.open(BusConfig()) as bus:
        watch = Watch(bus)            # the bus's namespace and every <ns>/<robot> with an icub-sim
        watch.refresh()               # look for robots (the app does it every few seconds)
        robot = watch.robots()["graspling"]

It only reads: publications by subscription, and the rpcs that move nothing (``world/geometry``,
``tf/kinect/robot``) — never one whose key ``acts`` (tests/view holds it to that).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.errors import CallFailed, RpcError
from graspling.shared.latest import Latest
from graspling.view import scene

log = logging.getLogger("graspling.view")

READ_KEYS = (  # what a robot's card shows
    keys.KINECT_DEPTH,
    keys.WORLD_STATE,
    keys.ARM_STATE,
    keys.TORSO_STATE,
    keys.SKIN,
    keys.FEATURES_STREAM,
    keys.COORDINATOR_STATUS,
)
CALLED_KEYS = (keys.WORLD_GEOMETRY, keys.KINECT_TF)  # rpcs that move nothing, asked for now and then
RETRY_S = 2.0  # between tries of an rpc that failed (no simulator, say)
FRESH_S = 2.0  # a message older than this is shown as stale


class RobotWatch:
    """The newest messages of one namespace, and the geometry and camera pose fetched when needed."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.namespace = bus.namespace
        self.latest: dict[str, Latest[Any]] = {}
        for key in READ_KEYS:
            holder, _subscription = bus.latest(key)
            self.latest[key.path] = holder
        self.geometry: dict[str, Any] | None = None
        self.camera_to_robot: np.ndarray | None = None
        self._asked: dict[str, float] = {}
        self._lock = threading.Lock()

    def newest(self, key: keys.AnyKey, max_age_s: float | None = None) -> Any:
        """The newest message of ``key`` (None if none, or none younger than ``max_age_s``)."""
        return self.latest[key.path].get(max_age_s)

    def _due(self, what: str) -> bool:
        now = time.monotonic()
        with self._lock:
            if now - self._asked.get(what, -RETRY_S) < RETRY_S:
                return False
            self._asked[what] = now
            return True

    def camera(self) -> np.ndarray | None:
        """The camera-to-robot calibration (``tf/kinect/robot``), asked once it answers."""
        if self.camera_to_robot is None and self._due("tf"):
            try:
                self.camera_to_robot = np.asarray(self.bus.call(keys.KINECT_TF, m.Empty(), timeout=2.0).matrix)
            except (CallFailed, RpcError) as error:
                log.debug("%s: tf/kinect/robot: %s", self.namespace, error)
        return self.camera_to_robot

    def scene_geometry(self) -> dict[str, Any] | None:
        """The shapes of every body, asked again when world/state names a body the last answer lacked."""
        state: m.WorldState | None = self.newest(keys.WORLD_STATE)
        known = self.geometry
        missing = known is None or (
            state is not None and not set(state.names) <= {body["name"] for body in known["bodies"]}
        )
        if missing and self._due("geometry"):
            try:
                self.geometry = scene.geometry_json(self.bus.call(keys.WORLD_GEOMETRY, m.Empty(), timeout=5.0))
            except (CallFailed, RpcError) as error:
                log.debug("%s: world/geometry: %s", self.namespace, error)
        return self.geometry

    def state(self) -> dict[str, Any]:
        """The JSON the page polls: the world's poses, the arm, the skin, the box and the status."""
        world: m.WorldState | None = self.newest(keys.WORLD_STATE, FRESH_S)
        arm: m.ArmState | None = self.newest(keys.ARM_STATE, FRESH_S)
        torso: m.TorsoState | None = self.newest(keys.TORSO_STATE, FRESH_S)
        skin: m.SkinFrame | None = self.newest(keys.SKIN, FRESH_S)
        features: m.ObjectFeatures | None = self.newest(keys.FEATURES_STREAM)
        status: m.CoordinatorStatus | None = self.newest(keys.COORDINATOR_STATUS, 5.0)
        depth: m.DepthFrame | None = self.newest(keys.KINECT_DEPTH, FRESH_S)
        return {
            "namespace": self.namespace,
            "depth_seq": None if depth is None else depth.seq,
            "world": None if world is None else scene.world_json(world),
            "arm": None if arm is None else scene.arm_json(arm, torso),
            "taxels": None if skin is None else skin.taxels.tolist(),
            "box": None if features is None else scene.box_json(features),
            "status": None if status is None else scene.status_json(status),
        }

    def depth_png(self) -> bytes | None:
        depth: m.DepthFrame | None = self.newest(keys.KINECT_DEPTH, FRESH_S)
        return None if depth is None else scene.depth_png(depth.depth_mm)

    def cloud(self) -> bytes | None:
        """The decimated cloud in the robot frame, the points in the featurizer's box apart."""
        depth: m.DepthFrame | None = self.newest(keys.KINECT_DEPTH, FRESH_S)
        camera = self.camera()
        if depth is None or camera is None:
            return None
        points = scene.cloud_in_robot(depth, camera)
        features: m.ObjectFeatures | None = self.newest(keys.FEATURES_STREAM, FRESH_S)
        if features is None:
            inside = np.zeros(len(points), dtype=bool)
        else:
            inside = scene.inside_box(points, features.bbox_center, features.bbox_size)
        return scene.cloud_bytes(points, inside)


class Watch:
    """Every robot namespace on the bus: the bus's own and each ``<ns>/<name>`` where an icub-sim is alive."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._robots: dict[str, RobotWatch] = {bus.namespace: RobotWatch(bus)}
        self._lock = threading.Lock()

    def refresh(self, timeout_s: float = 1.0) -> None:
        """Look for robots in namespaces below the bus's (a second simulated robot's ``graspling/sim2``)."""
        pattern = f"@{self.bus.namespace}/*/alive/icub-sim/**"
        found = set()
        for reply in self.bus.session.liveliness().get(pattern, timeout=timeout_s):
            if reply.ok is not None:
                key = str(reply.ok.key_expr)
                found.add(key[1 : key.index("/alive/")])
        with self._lock:
            for namespace in sorted(found - set(self._robots)):
                log.info("watching the robot of %s", namespace)
                self._robots[namespace] = RobotWatch(self.bus.view(namespace))

    def robots(self) -> dict[str, RobotWatch]:
        with self._lock:
            return dict(self._robots)
