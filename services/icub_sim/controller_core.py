"""The core under the iCub's behaviours: its own kinematic model, the hand's joint targets, the control tick.

The controller sees the robot as a real one would: encoders, skin, and its own kinematic model (the
iCub DH chain without the body's joint offsets). It never reads the true pose of anything. This core
solves the IK, turns per-finger closures into hand joint targets and torque caps, steps the physics one
control tick at a time (calling ``on_tick`` after each, so the service can publish state and skin while
the arm moves) and follows joint-space and Cartesian min-jerk paths. The behaviours built on it are in
``controller.py``, the checks that refuse a motion in ``safety.py``, the tactile verdict in ``verdict.py``.

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_model_and_catalog.py
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.safety import MotionTimeout
from graspling.services.icub_sim.skin import Skin
from graspling.services.icub_sim.verdict import HandReading, fingers_touching, holding
from graspling.services.icub_sim.world import TIME_STEP, World
from graspling.shared.messages.icub import FINGERS

STYLE_ROTATIONS = {
    # columns: palm x (toward the fingers), y (toward the little finger), z (palm normal) in the robot frame
    "top": np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]),  # palm down
    "side": np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]),  # palm faces -y
}
CONTROL_STEPS = 2  # physics steps per control tick (120 Hz control)
TRACK_EVERY = 5  # control ticks between Cartesian IK updates along a path (24 Hz, a min-jerk path is smooth)


@dataclass
class HandState:
    """The closing state of the hand: one closure value per finger, in 0..1 of the safe range."""

    closure: dict[str, float] = field(default_factory=lambda: dict.fromkeys(FINGERS, 0.0))
    thumb_preshape: float | None = None  # rad, the thumb's opposition at closure 0 (None: the open hand's)
    style: str | None = None  # the grasp style the open hand was pre-shaped for by the last reach


class ControllerCore:
    """The controller's model of its body and its control tick on one world; the behaviours build on it."""

    def __init__(
        self, world: World, config: ControllerConfig | None = None, on_tick: Callable[[], None] | None = None
    ) -> None:
        self.world = world
        self.config = config or ControllerConfig()
        self.kinematics = model.ArmKinematics()  # the model: no joint offsets
        self.skin = Skin(world.link_index)
        self.on_tick = on_tick or (lambda: None)
        self.moving = False
        self._skin_link_ids = self.skin.skin_links
        self._hand_limits = self._hand_joint_limits()
        # each finger's hand joints (model order), for the grasp check's shortfall per finger
        self._finger_joints: dict[str, list[int]] = {finger: [] for finger in FINGERS}
        for index, name in enumerate(model.HAND_JOINT_NAMES):
            self._finger_joints[name.split("_")[1]].append(index)
        self._seeds = self._ik_seeds()
        self.home_joints = self._solve_home()
        self.hand = HandState()
        self.open_hand = self.hand_targets(dict.fromkeys(FINGERS, 0.0))

    # ------------------------------------------------------------------------------------ kinematics

    def _hand_joint_limits(self) -> dict[str, tuple[float, float]]:
        return {link.joint: (link.low, link.high) for link in self.world.links if link.joint}

    def _ik_seeds(self) -> np.ndarray:
        """Chain postures the IK starts from: typical grasp postures of the arm with the torso leaning over
        the table, straight or turned, and a seeded spread over the ranges."""
        arm = np.array(
            [
                [-0.40, 0.80, 0.50, 1.40, 0.0, -0.2, 0.0],
                [-0.40, 0.80, 0.40, 1.00, -0.7, 0.0, -0.4],
                [-0.70, 0.40, 0.80, 1.20, 0.5, -0.3, 0.2],
                [-0.20, 1.20, 0.20, 1.60, -0.3, -0.5, 0.0],
            ]
        )
        torso = np.radians([[30.0, 0.0, 0.0], [15.0, 0.0, 25.0], [15.0, 0.0, -25.0]])
        typical = np.array([[*t, *a] for t in torso for a in arm])
        rng = np.random.default_rng(12345)
        spread = rng.uniform(model.CHAIN_LOWER, model.CHAIN_UPPER, (12, model.CHAIN_DOF))
        return np.vstack([typical, spread])

    def _solve_home(self) -> np.ndarray:
        home = np.radians([*self.config.home_torso_deg, *self.config.home_arm_deg])
        if home.shape != (model.CHAIN_DOF,):
            raise ValueError("home_torso_deg needs 3 angles and home_arm_deg 7")
        return np.clip(home, model.CHAIN_LOWER, model.CHAIN_UPPER)

    def solve(
        self, position: np.ndarray, rotation: np.ndarray, seed: np.ndarray | None = None
    ) -> tuple[np.ndarray, float, float]:
        """IK to a palm pose: (joints, position error, orientation error), best over many seeds.

        The seeds (a fixed, seeded set spread over the joint ranges, plus ``seed``) run in one
        vectorised batch, so a target the arm can reach is found whatever the starting posture.
        """
        cfg = self.config
        if seed is not None:
            # a nearby posture usually converges alone: try it before the whole batch
            near, position_errors, orientation_errors = self.kinematics.solve_many(
                position,
                rotation,
                np.asarray(seed)[None],
                orientation_weight=cfg.orientation_weight,
                twist_weight=cfg.twist_weight,
                iterations=cfg.ik_iterations,
            )
            if (
                position_errors[0] < cfg.ik_position_tolerance_m / 3
                and orientation_errors[0] < cfg.ik_orientation_tolerance_rad
            ):
                return near[0], float(position_errors[0]), float(orientation_errors[0])
        seeds = self._seeds if seed is None else np.vstack([seed, self._seeds])
        q, position_errors, orientation_errors = self.kinematics.solve_many(
            position,
            rotation,
            seeds,
            orientation_weight=cfg.orientation_weight,
            twist_weight=cfg.twist_weight,
            iterations=cfg.ik_iterations,
        )
        # first preference: within tolerance, then the least position error; prefer the given seed's
        # branch when it is good, so a motion does not flip elbow or wrist
        ok = (position_errors < cfg.ik_position_tolerance_m / 3) & (
            orientation_errors < cfg.ik_orientation_tolerance_rad
        )
        if ok.any():
            index = (
                int(np.flatnonzero(ok)[0])
                if seed is not None and ok[0]
                else int(np.argmin(np.where(ok, orientation_errors, np.inf)))
            )
        else:
            index = int(np.argmin(position_errors + 0.02 * orientation_errors))
        # polish the winner
        polished, position_error, orientation_error = self.kinematics.solve_many(
            position,
            rotation,
            q[index : index + 1],
            orientation_weight=cfg.orientation_weight,
            twist_weight=cfg.twist_weight,
            iterations=30,
        )
        return polished[0], float(position_error[0]), float(orientation_error[0])

    def _track(self, position: np.ndarray, rotation: np.ndarray, q: np.ndarray) -> np.ndarray:
        """A few IK iterations from the current command: follows a path point by point."""
        cfg = self.config
        tracked, _, _ = self.kinematics.solve_many(
            position,
            rotation,
            q[None],
            iterations=5,
            orientation_weight=cfg.orientation_weight,
            twist_weight=cfg.twist_weight,
        )
        return np.asarray(tracked[0])

    def palm_estimate(self) -> np.ndarray:
        """The palm pose the controller believes in: its model evaluated at the encoders."""
        return self.kinematics.palm(self.world.chain_encoders())

    def hand_targets(self, closure: dict[str, float], thumb_preshape: float | None = None) -> np.ndarray:
        """Hand joint targets (model order) for per-finger closures in 0..1 (iCub's motor couplings).

        ``thumb_preshape``: the thumb's opposition (rad) at closure 0; the open hand's by default.
        """
        cfg = self.config
        thumb_start = cfg.thumb_open_rad if thumb_preshape is None else thumb_preshape
        targets = []
        for finger in model.FINGERS:
            amount = closure[finger.name]
            for joint in finger.joint_names:
                low, high = self._hand_limits[joint]
                if joint == "r_thumb_oppose":
                    # the thumb swings in front of the palm first (iCub's opposition motor), then flexes
                    swing = min(1.0, amount / cfg.thumb_swing_share)
                    opposition = thumb_start + swing * (cfg.thumb_oppose_rad - thumb_start)
                    targets.append(min(max(opposition, low), high))
                    continue
                bend = amount
                if finger.name == "thumb":
                    bend = max(0.0, (amount - cfg.thumb_flex_start) / (1.0 - cfg.thumb_flex_start))
                if not joint.endswith("_proximal"):
                    # iCub's distal motor drives the middle and distal phalanges together, and the
                    # grasp controller runs it slower than the proximal one: the pad meets the object
                    bend *= cfg.thumb_curl_ratio if finger.name == "thumb" else cfg.curl_ratio
                flex = cfg.preshape_rad + bend * (high * cfg.safe_limit - cfg.preshape_rad)
                targets.append(min(max(flex, low), high))
        return np.array(targets)

    def _hand_forces(self) -> np.ndarray:
        """Torque caps (N m, model order): the grip force each finger can bring."""
        cfg = self.config
        caps = []
        for name in model.HAND_JOINT_NAMES:
            if name == "r_thumb_oppose":
                caps.append(cfg.thumb_oppose_torque_nm)
            elif name.startswith("r_thumb"):
                caps.append(cfg.thumb_torque_nm)
            elif name.startswith(("r_ring", "r_little")):
                # iCub drives ring and little with one motor: they share its torque
                caps.append(cfg.finger_torque_nm * cfg.ring_little_share)
            else:
                caps.append(cfg.finger_torque_nm)
        return np.array(caps)

    # --------------------------------------------------------------------------------------- stepping

    def _tick(self, deadline: float) -> None:
        self.world.step(CONTROL_STEPS)
        self.on_tick()
        if time.monotonic() > deadline:
            self.hold()
            raise MotionTimeout("the motion overran its time budget and stopped; the arm holds")

    def hold(self) -> None:
        """Stop: command the arm to stay where it is now: the encoders' reading plus the position loop's
        shortfall under gravity (which the encoders see), the command that holds it there; the reading alone
        would let the arm sink by that shortfall at every hold."""
        self.world.command_chain(self.world.chain_encoders() + self.world.loop_error)

    def _deadline(self) -> float:
        return time.monotonic() + self.config.wall_timeout_s

    # ------------------------------------------------------------------------------------------ skin

    def skin_frame(self) -> np.ndarray:
        """The 192-value skin frame now."""
        contacts = self.world.contacts()
        if len(contacts.links) == 0:
            return self.skin.frame(np.zeros(len(self.skin.link_ids)))
        poses = {link: self.world.link_pose(link) for link in self._skin_link_ids if np.any(contacts.links == link)}
        felt = self.skin.forces(poses, contacts.links, contacts.positions, contacts.normal_forces)
        return self.skin.frame(felt)

    def fingers_in_contact(self, frame: np.ndarray) -> set[str]:
        """The fingers whose fingertip taxel sum in ``frame`` reaches the contact threshold."""
        return fingers_touching(self.skin.finger_sums(frame), self.config.contact_threshold)

    def hand_reading(self, frame: np.ndarray) -> HandReading:
        """The skin ``frame`` and the hand's encoders now, as the grasp verdict reads them.

        A finger's shortfall is measured against the commanded targets: the empty hand reaches them (measured
        on both styles' palm orientations, closures 0..1, thumb open and opposed: every joint within 0.015 rad
        of its target, the fingers' sag under gravity), so the targets are the empty hand's closure and no
        empty closing need be measured apart.
        """
        shortfall = self.hand_targets(self.hand.closure, self.hand.thumb_preshape) - self.world.hand_angles()
        joints = self._finger_joints
        return HandReading(
            self.skin.finger_sums(frame),
            float(frame[self.skin.palm_slots].sum()),
            {finger: float(shortfall[indices].max()) for finger, indices in joints.items()},
        )

    def grasp_check(self, frame: np.ndarray) -> tuple[bool, int]:
        """(the hand holds something, number of fingertips touching): :func:`verdict.holding` now."""
        cfg = self.config
        return holding(self.hand_reading(frame), cfg.contact_threshold, cfg.blocked_finger_rad)

    # ------------------------------------------------------------------------------------------ paths

    def _joint_path(self, start: np.ndarray, end: np.ndarray, duration: float, deadline: float) -> None:
        ticks = max(1, round(duration / (CONTROL_STEPS * TIME_STEP)))
        for tick in range(1, ticks + 1):
            self.world.command_chain(start + min_jerk(tick / ticks) * (end - start))
            self._tick(deadline)

    def _cartesian_path(
        self,
        start: np.ndarray,
        end: np.ndarray,
        start_rotation: np.ndarray,
        end_rotation: np.ndarray,
        duration: float,
        q: np.ndarray,
        deadline: float,
    ) -> np.ndarray:
        ticks = max(1, round(duration / (CONTROL_STEPS * TIME_STEP)))
        relative = model.rotation_error(start_rotation, end_rotation)
        angle = float(np.linalg.norm(relative))
        axis = relative / angle if angle > 1e-9 else np.zeros(3)
        solve_every = TRACK_EVERY  # ticks between IK solutions; the position motors smooth in between
        for tick in range(1, ticks + 1):
            if tick % solve_every == 0 or tick == ticks:
                s = min_jerk(tick / ticks)
                position = start + s * (end - start)
                rotation = _axis_angle(axis, s * angle) @ start_rotation
                q = self._track(position, rotation, q)
                self.world.command_chain(q)
            self._tick(deadline)
        return q

    def _settle(self, deadline: float) -> None:
        for _ in range(max(1, round(self.config.settle_s / (CONTROL_STEPS * TIME_STEP)))):
            self._tick(deadline)

    # ----------------------------------------------------------------------------------------- grasp

    def style_preshape(self, style: str) -> float | None:
        """The thumb's opposition (rad) the hand takes while reaching for a grasp of ``style``."""
        cfg = self.config
        return cfg.thumb_side_preshape_rad if style == "side" else cfg.thumb_top_preshape_rad


def min_jerk(s: float) -> float:
    """The minimum-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 on 0..1."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    if angle == 0.0 or not axis.any():
        return np.eye(3)
    x, y, z = axis
    c, s, t = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )
