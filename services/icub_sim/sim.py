"""The whole simulated iCub as plain logic: world + controller + catalog, answering in bus messages.

:class:`IcubSim` is what ``service.py`` wires to the bus, and what the tests drive directly: every
public method takes and returns the message dataclasses of ``shared/messages`` (no zenoh here).
Motions hold the world lock; a snapshot of state, skin and world poses is refreshed from inside the
stepping loop at most every ``snapshot_period_s`` of wall time, so publishers keep a fresh view while an
rpc moves the arm. Errors are raised as :class:`Refused` with a structured error code.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim.catalog import DEFAULT_CATALOG, scaled_mesh
from graspling.services.icub_sim.controller import Controller, ReachResult
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.safety import MotionTimeout, Refused
from graspling.services.icub_sim.world import World, WorldConfig
from graspling.shared import messages as m
from graspling.shared.catalog import ObjectSpec, load_catalog

log = logging.getLogger("graspling.icub_sim")
HOME_TOLERANCE_M = 0.05  # m: place() wants the palm this close to home, so the hand is out of the way
T = TypeVar("T")  # what a motion returns


@dataclass
class Snapshot:
    """The newest view of the robot and the world, for the publishers."""

    arm_joints: np.ndarray
    torso_joints: np.ndarray  # chain order: pitch, roll, yaw
    hand_joints: np.ndarray
    palm_position: np.ndarray
    palm_orientation: np.ndarray
    moving: bool
    taxels: np.ndarray
    scene_seq: int
    names: list[str]
    positions: np.ndarray
    orientations: np.ndarray
    taken: float = field(default_factory=time.monotonic)


class IcubSim:
    """The simulated robot, its table and objects; thread-safe (one motion at a time)."""

    def __init__(
        self,
        world_config: WorldConfig | None = None,
        controller_config: ControllerConfig | None = None,
        catalog_path: Path | str | None = None,
        snapshot_period_s: float = 0.01,
    ) -> None:
        self.catalog = load_catalog(catalog_path or DEFAULT_CATALOG)
        self.world = World(world_config)
        self.lock = threading.RLock()
        self.snapshot_period_s = snapshot_period_s
        self._snapshot_lock = threading.Lock()
        self._last_snapshot = 0.0
        self.snapshots_taken = 0
        self.reach_goal: np.ndarray | None = None  # ArmState.reach_goal: the target of the reach under way
        self.controller = Controller(self.world, controller_config, on_tick=self._on_tick)
        self._snapshot = self._take_snapshot()

    def close(self) -> None:
        with self.lock:
            self.world.close()

    # -------------------------------------------------------------------------------------- snapshot

    def _on_tick(self) -> None:
        now = time.monotonic()
        if now - self._last_snapshot >= self.snapshot_period_s:
            self._last_snapshot = now
            snapshot = self._take_snapshot()
            with self._snapshot_lock:
                self._snapshot = snapshot

    def _take_snapshot(self) -> Snapshot:
        world, controller = self.world, self.controller
        encoders = world.chain_encoders()
        palm = controller.kinematics.palm(encoders)
        names, positions, orientations = [], [], []
        for name, position, orientation in world.body_poses():
            names.append(name)
            positions.append(position)
            orientations.append(orientation)
        self.snapshots_taken += 1
        return Snapshot(
            encoders[model.N_TORSO :].copy(),
            encoders[: model.N_TORSO].copy(),
            world.hand_angles(),
            palm[:3, 3].copy(),
            model.quaternion_from_matrix(palm[:3, :3]),
            controller.moving,
            controller.skin_frame(),
            world.scene_seq,
            names,
            np.array(positions, dtype=float),
            np.array(orientations, dtype=float),
        )

    def snapshot(self, max_age_s: float = 0.02) -> Snapshot:
        """The newest snapshot; refreshed here when it is older than ``max_age_s`` and no motion runs."""
        with self._snapshot_lock:
            snapshot = self._snapshot
        if time.monotonic() - snapshot.taken > max_age_s and self.lock.acquire(blocking=False):
            try:
                snapshot = self._take_snapshot()
                with self._snapshot_lock:
                    self._snapshot = snapshot
            finally:
                self.lock.release()
        return snapshot

    def arm_state(self, snapshot: Snapshot, seq: int) -> m.ArmState:
        return m.ArmState(
            stamp=time.time(),
            seq=seq,
            arm_joints=snapshot.arm_joints,
            hand_joints=snapshot.hand_joints,
            palm_position=snapshot.palm_position,
            palm_orientation=snapshot.palm_orientation,
            moving=snapshot.moving,
            reach_goal=self.reach_goal,
        )

    def torso_state(self, snapshot: Snapshot, seq: int) -> m.TorsoState:
        return m.TorsoState(
            stamp=time.time(),
            seq=seq,
            joints=snapshot.torso_joints[list(model.TORSO_PORT_ORDER)],
            moving=snapshot.moving,
        )

    def skin_frame(self, snapshot: Snapshot, seq: int) -> m.SkinFrame:
        return m.SkinFrame(stamp=time.time(), seq=seq, taxels=snapshot.taxels)

    def world_state(self, snapshot: Snapshot, seq: int) -> m.WorldState:
        return m.WorldState(
            stamp=time.time(),
            seq=seq,
            scene_seq=snapshot.scene_seq,
            names=list(snapshot.names),
            positions=snapshot.positions,
            orientations=snapshot.orientations,
        )

    def _refresh(self) -> None:
        snapshot = self._take_snapshot()
        with self._snapshot_lock:
            self._snapshot = snapshot

    def _scene_changed(self) -> None:
        self.world.scene_seq += 1
        self._refresh()

    # ------------------------------------------------------------------------------------------ robot

    def _palm_reply(self) -> tuple[np.ndarray, np.ndarray]:
        palm = self.controller.palm_estimate()
        return palm[:3, 3].copy(), model.quaternion_from_matrix(palm[:3, :3])

    def _motion(self, run: Callable[[], T]) -> T:
        with self.lock:
            try:
                result = run()
            except MotionTimeout as timeout:
                self._scene_changed()
                raise Refused("timeout", str(timeout)) from None
            except Refused:
                raise
            self._scene_changed()
            return result

    def reach(self, request: m.ReachRequest) -> m.ReachReply:
        """``icub/right_arm/reach``."""
        result = self._motion(lambda: self._reach_to(np.asarray(request.target), request.style, request.duration_s))
        return m.ReachReply(
            reached=result.reached,
            error_m=result.error_m,
            palm_position=result.palm[:3, 3].copy(),
            palm_orientation=model.quaternion_from_matrix(result.palm[:3, :3]),
        )

    def _reach_to(self, target: np.ndarray, style: str, duration_s: float) -> ReachResult:
        """The controller's reach, its target published as ArmState.reach_goal while it runs and after."""
        self.reach_goal = target.copy()
        try:
            return self.controller.reach(target, style, duration_s)
        except BaseException:
            self.reach_goal = None  # refused (or cut short): no goal the arm is going to
            raise

    def grasp(self, request: m.GraspRequest) -> m.GraspReply:
        """``icub/right_hand/grasp``."""
        fingers = self._motion(lambda: self.controller.grasp(request.taxel_threshold, request.duration_s))
        contacts = [m.FingerContact(f.finger, f.contact, f.taxel_sum, f.stopped_by) for f in fingers]
        touching = {f.finger for f in fingers if f.contact}
        return m.GraspReply(fingers=contacts, contact="thumb" in touching and len(touching) >= 2)

    def lift(self, request: m.LiftRequest) -> m.LiftReply:
        """``icub/right_arm/lift``."""
        result = self._motion(lambda: self.controller.lift(request.height_m, request.hold_s, request.duration_s))
        return m.LiftReply(
            held=result.held,
            min_contact_fingers=result.min_contact_fingers,
            palm_position=result.palm[:3, 3].copy(),
            palm_orientation=model.quaternion_from_matrix(result.palm[:3, :3]),
        )

    def open(self) -> m.MotionReply:
        """``icub/right_hand/open``."""
        self._motion(self.controller.open)
        position, orientation = self._palm_reply()
        return m.MotionReply(done=True, palm_position=position, palm_orientation=orientation)

    def home(self) -> m.MotionReply:
        """``icub/right_arm/home``."""
        self._motion(self.controller.home)
        self.reach_goal = None
        position, orientation = self._palm_reply()
        return m.MotionReply(done=True, palm_position=position, palm_orientation=orientation)

    # ------------------------------------------------------------------------------------------ world

    def objects(self) -> m.ObjectCatalog:
        """``world/objects``."""
        return m.ObjectCatalog(objects=[spec.to_message() for spec in self.catalog.values()])

    def place(self, request: m.PlaceRequest) -> m.PlaceReply:
        """``world/place``: the arm must be home (the hand out of the way)."""
        spec = self.catalog.get(request.object)
        if spec is None:
            raise Refused(
                "not_found", f"no object {request.object!r} in the catalog; world/objects lists them", "object"
            )
        for name in ("x", "y", "yaw"):
            if not math.isfinite(getattr(request, name)):
                raise Refused("bad_request", f"{name} must be a finite number", name)
        with self.lock:
            home = self.controller.kinematics.palm(self.controller.home_joints)[:3, 3]
            away = float(np.linalg.norm(self.controller.palm_estimate()[:3, 3] - home))
            if (away > HOME_TOLERANCE_M and not self.controller.sent_home) or any(
                v > 0 for v in self.controller.hand.closure.values()
            ):
                raise Refused("not_ready", "the arm is not home with the hand open; call icub/right_arm/home first")
            if away > HOME_TOLERANCE_M:
                # sent home, but held short of it (an object it flung lies against the hand or the arm)
                log.warning("the arm was sent home but stands %.1f cm from it; it is set home", 100 * away)
            problem = self.world.placement_problem(spec, request.x, request.y)
            if problem is not None:
                raise Refused("bad_request", problem, "x")
            # The arm is home within HOME_TOLERANCE_M; teleport it there exactly (the world is sim-only, so
            # this is no robot's motion) so that a trial depends only on what is asked of it, not on the
            # trials before: the same seed gives the same run, whichever robot of several runs a trial.
            self.controller.reset()
            position, orientation = self.world.place(spec, request.x, request.y, request.yaw)
            self._refresh()
            return m.PlaceReply(scene_seq=self.world.scene_seq, position=position, orientation=orientation)

    def geometry(self) -> m.SceneGeometry:
        """``world/geometry``: every body's shapes, named as in ``world/state``."""
        with self.lock:
            bodies = [
                m.BodyGeometry(
                    "table",
                    [
                        m.Shape(
                            "box", self.world.table_extents.astype(float), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
                        )
                    ],
                )
            ]
            if self.world.object_spec is not None:
                spec = self.world.object_spec
                bodies.append(m.BodyGeometry(f"object/{spec.name}", [object_shape(spec)]))
            for link in self.world.links:
                shapes = [
                    m.Shape(
                        shape.kind,
                        np.array(shape.size, dtype=float),
                        shape.local[:3, 3].copy(),
                        model.quaternion_from_matrix(shape.local[:3, :3]),
                    )
                    for shape in link.shapes
                ]
                bodies.append(m.BodyGeometry(f"robot/{link.name}", shapes))
            return m.SceneGeometry(scene_seq=self.world.scene_seq, bodies=bodies)

    def truth(self) -> m.WorldTruth:
        """``world/truth``: what really is, for evaluation and the simulated caregiver only."""
        with self.lock:
            spec = self.world.object_spec
            position, orientation = self.world.object_pose()
            return m.WorldTruth(
                scene_seq=self.world.scene_seq,
                object=spec.name if spec else None,
                object_height_m=self.world.object_height(),
                joint_offsets=self.world.joint_offsets[model.N_TORSO :].copy(),
                object_position=position,
                object_orientation=orientation,
                object_size=np.array(spec.size if spec else (0.0, 0.0, 0.0)),
                palm_position=self.world.true_palm()[:3, 3].copy(),
                torso_offsets=self.world.joint_offsets[: model.N_TORSO][list(model.TORSO_PORT_ORDER)],
            )


def object_shape(spec: ObjectSpec) -> m.Shape:
    """The ``world/geometry`` shape of a catalog object (meshes carry their scaled triangles)."""
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    size = np.array(spec.size, dtype=float)
    if spec.shape == "mesh":
        vertices, triangles = scaled_mesh(spec)
        return m.Shape(
            "mesh",
            size,
            np.zeros(3),
            identity,
            vertices=vertices.astype(np.float32),
            triangles=triangles.astype(np.int32),
        )
    return m.Shape(spec.shape, size, np.zeros(3), identity)
