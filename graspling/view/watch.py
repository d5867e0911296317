"""The view's side of the bus: the newest of what the page draws, for each robot namespace.

    from graspling.view.watch import Watch
    with Bus.open(BusConfig()) as bus:
        watch = Watch(bus)            # the bus's namespace and every <ns>/<robot> with an icub-sim
        watch.refresh()               # look for robots (the command does it every few seconds)
        state = watch.robots()["graspling"].state()

It costs the stack nothing while no page looks: a robot's subscriptions are declared when a page first
asks for it and undeclared after :data:`IDLE_S` without a request. It never switches a stream on for
itself: the camera's frames come from ``kinect/snapshot`` (the first frame of the scene world/state
names, the one the experiment gets too, at most one per :data:`FRAME_EVERY_S`), not from a subscription
that would have kinect-sim render 30 frames a second, and the featurizer's box from one
``featurizer/features`` call each time the object moves, not from ``featurizer/object``, which would
have the featurizer featurize every frame.

It only reads: publications by subscription, and the rpcs that move nothing (:data:`CALLED_KEYS`, none of
which ``acts`` in the key table; tests/view holds the code to that).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Subscription
from graspling.shared.errors import CallFailed, RpcError
from graspling.shared.latest import Latest
from graspling.view import scene

log = logging.getLogger("graspling.view")

READ_KEYS = (keys.WORLD_STATE, keys.ARM_STATE, keys.TORSO_STATE, keys.SKIN, keys.COORDINATOR_STATUS)
CALLED_KEYS = (keys.KINECT_SNAPSHOT, keys.KINECT_TF, keys.FEATURES, keys.WORLD_GEOMETRY)
IDLE_S = 10.0  # a robot no page asked about for this long is no longer subscribed to
FRAME_EVERY_S = 0.5  # at most two camera frames a second
RETRY_S = 2.0  # between tries of an rpc that failed, or between boxes of a changing scene
BOX_EVERY_S = 5.0  # without world/state (hardware): a box asked this often
FRESH_S = 2.0  # a publication older than this is not shown
GEOMETRY_RETRY_S = 1.0  # between asks for the shapes while world/state names a body they lack


class RobotWatch:
    """The newest messages of one namespace while a page looks, and what the rpcs answered."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.namespace = bus.namespace
        self.latest: dict[str, Latest[Any]] = {key.path: Latest() for key in READ_KEYS}
        self._subscriptions: list[Subscription[Any]] = []
        self._asked_at = 0.0  # when a page last asked (monotonic)
        self._lock = threading.Lock()
        self._frame: m.PointCloudFrame | None = None
        self._frame_at = -FRAME_EVERY_S
        self._frame_lock = threading.Lock()
        self._features: m.ObjectFeatures | None = None
        self._features_key: tuple[Any, ...] | None = None  # what the last box was asked for (_box_key)
        self._geometry: tuple[int, bytes, set[str]] | None = None  # scene_seq, JSON, body names
        self._camera: np.ndarray | None = None
        self._tried: dict[str, float] = {}

    # ---------------------------------------------------------------------------- subscriptions

    def touch(self) -> None:
        """A page asks: subscribe if not yet."""
        with self._lock:
            self._asked_at = time.monotonic()
            if not self._subscriptions:
                log.info("%s: a page looks; subscribing", self.namespace)
                self._subscriptions = [self.bus.subscribe(key, self.latest[key.path]) for key in READ_KEYS]

    def release_if_idle(self, idle_s: float = IDLE_S) -> bool:
        """Undeclare the subscriptions when no page asked for ``idle_s``; True if it did."""
        with self._lock:
            if not self._subscriptions or time.monotonic() - self._asked_at < idle_s:
                return False
            subscriptions, self._subscriptions = self._subscriptions, []
        for subscription in subscriptions:
            subscription.close()
        log.info("%s: no page for %.0f s; unsubscribed", self.namespace, idle_s)
        return True

    @property
    def subscribed(self) -> bool:
        with self._lock:
            return bool(self._subscriptions)

    def newest(self, key: keys.AnyKey, max_age_s: float | None = FRESH_S) -> Any:
        """The newest message of ``key`` (None if none, or none younger than ``max_age_s``)."""
        return self.latest[key.path].get(max_age_s)

    # ---------------------------------------------------------------------------- rpcs

    def _due(self, what: str, every_s: float = RETRY_S) -> bool:
        now = time.monotonic()
        with self._lock:
            if now - self._tried.get(what, -every_s) < every_s:
                return False
            self._tried[what] = now
            return True

    def _ask(self, key: keys.AnyKey, request: Any, timeout: float) -> Any:
        try:
            return self.bus.call(key, request, timeout=timeout)
        except (CallFailed, RpcError) as error:
            log.debug("%s: %s: %s", self.namespace, key.path, error)
            return None

    def _scene_seq(self) -> int:
        world: m.WorldState | None = self.newest(keys.WORLD_STATE)
        return 0 if world is None else int(world.scene_seq)

    def camera(self) -> np.ndarray | None:
        """The camera-to-robot calibration (``tf/kinect/robot``), asked until it answers."""
        if self._camera is None and self._due("tf"):
            transform: m.Transform | None = self._ask(keys.KINECT_TF, m.Empty(), 2.0)
            self._camera = None if transform is None else np.asarray(transform.matrix)
        return self._camera

    def frame(self) -> m.PointCloudFrame | None:
        """The newest camera frame of the current scene, asked for at most every FRAME_EVERY_S."""
        with self._frame_lock:
            if time.monotonic() - self._frame_at >= FRAME_EVERY_S:
                self._frame_at = time.monotonic()
                request = m.SnapshotRequest(min_scene_seq=self._scene_seq(), timeout_s=1.0)
                self._frame = self._ask(keys.KINECT_SNAPSHOT, request, 3.0) or self._frame
            return self._frame

    def _box_key(self) -> tuple[Any, ...]:
        """What the box depends on: the object and where it stands (to 5 mm) when world/state says so, else
        a slot of :data:`BOX_EVERY_S` (hardware, no world/state). A motion that leaves the object where it
        was asks the featurizer nothing."""
        world: m.WorldState | None = self.newest(keys.WORLD_STATE)
        if world is None:
            return ("every", int(time.monotonic() // BOX_EVERY_S))
        objects = [i for i, name in enumerate(world.names) if name.startswith("object/")]
        return tuple((world.names[i], *np.round(np.asarray(world.positions[i]) / 0.005).astype(int)) for i in objects)

    def features(self) -> m.ObjectFeatures | None:
        """The featurizer's box of the object in view, asked when the object moved (at most every RETRY_S)
        on a thread of its own, so a state poll never waits for a featurization."""
        key = self._box_key()
        if key != self._features_key and self._due("features"):
            self._features_key = key
            threading.Thread(target=self._featurize, args=(self._scene_seq(),), daemon=True).start()
        return self._features

    def _featurize(self, scene_seq: int) -> None:
        answer = self._ask(keys.FEATURES, m.FeaturesRequest(min_scene_seq=scene_seq, timeout_s=2.0), 5.0)
        self._features = answer  # None when nothing is in view: no box then

    def geometry(self) -> bytes | None:
        """The shapes of every body as JSON, asked again when world/state names a body it lacks."""
        world: m.WorldState | None = self.newest(keys.WORLD_STATE)
        known = self._geometry
        lacking = known is None or (world is not None and not set(world.names) <= known[2])
        if lacking and self._due("geometry", GEOMETRY_RETRY_S):
            answer: m.SceneGeometry | None = self._ask(keys.WORLD_GEOMETRY, m.Empty(), 5.0)
            if answer is not None:
                drawn = scene.geometry_json(answer)
                encoded = scene.json_bytes(drawn)
                self._geometry = known = (answer.scene_seq, encoded, {b["name"] for b in drawn["bodies"]})
        return None if known is None else known[1]

    # ---------------------------------------------------------------------------- what the page polls

    def state(self) -> dict[str, Any]:
        """The world's poses, the arm, the skin, the box and the status."""
        world: m.WorldState | None = self.newest(keys.WORLD_STATE)
        arm: m.ArmState | None = self.newest(keys.ARM_STATE)
        torso: m.TorsoState | None = self.newest(keys.TORSO_STATE)
        skin: m.SkinFrame | None = self.newest(keys.SKIN)
        status: m.CoordinatorStatus | None = self.newest(keys.COORDINATOR_STATUS, 5.0)
        features = self.features()
        frame = self._frame
        return {
            "namespace": self.namespace,
            "frame_seq": None if frame is None else frame.seq,
            "world": None if world is None else scene.world_json(world),
            "arm": None if arm is None else scene.arm_json(arm, torso),
            "taxels": None if skin is None else skin.taxels.tolist(),
            "box": None if features is None else scene.box_json(features),
            "status": None if status is None else scene.status_json(status),
        }

    def depth_png(self, after_seq: int | None = None) -> tuple[int, bytes] | None:
        """The newest frame's seq and depth image; None if there is none, or none newer than ``after_seq``."""
        frame = self.frame()
        if frame is None or (after_seq is not None and frame.seq <= after_seq):
            return None
        return frame.seq, scene.depth_png(scene.depth_mm(frame.points))

    def cloud(self, after_seq: int | None = None) -> tuple[int, bytes] | None:
        """The newest frame's seq and decimated cloud in the robot frame, the points in the featurizer's box
        apart (None as for :meth:`depth_png`)."""
        frame, camera = self.frame(), self.camera()
        if frame is None or camera is None or (after_seq is not None and frame.seq <= after_seq):
            return None
        points = scene.cloud_in_robot(frame.points, camera)
        features = self._features
        if features is None:
            inside = np.zeros(len(points), dtype=bool)
        else:
            inside = scene.inside_box(points, features.bbox_center, features.bbox_size)
        return frame.seq, scene.cloud_bytes(points, inside)


class Watch:
    """Every robot namespace on the bus: the bus's own and each ``<ns>/<name>`` where an icub-sim is alive."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._robots: dict[str, RobotWatch] = {bus.namespace: RobotWatch(bus)}
        self._lock = threading.Lock()

    def refresh(self, timeout_s: float = 1.0) -> None:
        """Look for robots in namespaces below the bus's (a second simulated robot's ``graspling/sim2``), and
        unsubscribe from those no page looked at lately."""
        pattern = f"@{self.bus.namespace}/*/alive/icub-sim/**"
        found = set()
        for reply in self.bus.session.liveliness().get(pattern, timeout=timeout_s):
            if reply.ok is not None:
                key = str(reply.ok.key_expr)
                found.add(key[1 : key.index("/alive/")])
        with self._lock:
            for namespace in sorted(found - set(self._robots)):
                log.info("a robot in %s", namespace)
                self._robots[namespace] = RobotWatch(self.bus.view(namespace))
            robots = list(self._robots.values())
        for robot in robots:
            robot.release_if_idle()

    def robots(self) -> dict[str, RobotWatch]:
        with self._lock:
            return dict(self._robots)
