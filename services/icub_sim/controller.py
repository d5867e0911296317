"""The iCub's behaviours on the simulated body: reach, grasp, lift, open, home, and the grasp verdict.

The controller sees the robot as a real one would: encoders, skin, and its own kinematic model (the
iCub DH chain without the body's joint offsets). It never reads the true pose of anything; the
``truth`` the trials record comes from the world and is kept apart.

Every behaviour steps the physics itself (as fast as the CPU allows, not real time) and calls
``on_tick`` after each control tick so the service can publish state and skin while the arm moves.
The behaviours stand on ``controller_core.py`` (the model, the IK, the hand's targets, the tick); what
they refuse before moving is checked in ``safety.py``, and the lift's tactile verdict is ``verdict.py``'s.

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_behaviours.py
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim import safety
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.controller_core import (
    CONTROL_STEPS,
    STYLE_ROTATIONS,
    ControllerCore,
    HandState,
    min_jerk,
)
from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.verdict import GripTracker, LiftResult, TrialTruth, lift_truth
from graspling.services.icub_sim.world import TIME_STEP, World
from graspling.shared.messages.icub import FINGERS


@dataclass
class ReachResult:
    reached: bool
    error_m: float
    palm: np.ndarray  # 4x4, controller's estimate


StopReason = Literal["threshold", "limit", "timeout"]  # why a finger stopped closing


@dataclass
class FingerResult:
    finger: str
    contact: bool
    taxel_sum: float
    stopped_by: StopReason


class Controller(ControllerCore):
    """Reach, grasp, lift, open and home on one world, with the controller's own kinematic model."""

    def __init__(
        self, world: World, config: ControllerConfig | None = None, on_tick: Callable[[], None] | None = None
    ) -> None:
        super().__init__(world, config, on_tick)
        # the last motion was a completed home: the arm went home, even if something it knocked off the table
        # holds it short of there (the world may then set it home, as a person would free it)
        self.sent_home = True
        self.truth = TrialTruth()
        self._reach_radius_m = safety.reach_radius(self.kinematics)
        # the open hand's points (model) in each style's pre-shape, the hand as it is during the approach (the
        # thumb opposes only when the grasp starts): what a path must keep clear of the object and the table
        self._open_hand_points = {style: self._preshaped_hand_points(style) for style in STYLE_ROTATIONS}
        world.reset_robot(self.home_joints, self.open_hand)
        world.command_hand(self.open_hand, self._hand_forces())
        world.step(24)

    def reset(self) -> None:
        """Clear the table and teleport the robot home with the hand open (between trials of a map)."""
        self.world.remove_object()
        self.hand = HandState()
        self.world.reset_robot(self.home_joints, self.open_hand)
        self.world.command_hand(self.open_hand, self._hand_forces())
        self.world.step(12)

    def _preshaped_hand_points(self, style: str) -> np.ndarray:
        """The open hand in the pre-shape of ``style``: the palm's corners and every phalanx end (palm frame)."""
        preshape = self.hand_targets(dict.fromkeys(FINGERS, 0.0), self.style_preshape(style))
        return np.concatenate([model.palm_corners(), model.finger_points(preshape)])

    # ----------------------------------------------------------------------------------------- reach

    def plan_reach(
        self, target: np.ndarray, style: str, approach: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Check a reach before any motion: (goal joints, approach point, goal rotation, approach joints),
        or Refused. The approach joints lie on the goal's IK branch. ``approach=False`` (a nudge, which
        goes straight): no approach is planned; the target and the goal joints stand in for it."""
        cfg = self.config
        target = safety.require_reach_request(target, style, STYLE_ROTATIONS)
        rotation = STYLE_ROTATIONS[style]
        safety.require_within_radius(target, self._reach_radius_m)
        goal, position_error, orientation_error = self.solve(target, rotation)
        twist = model.twist_angle(self.kinematics.palm(goal)[:3, :3], rotation)
        tolerances = (cfg.ik_position_tolerance_m, cfg.ik_orientation_tolerance_rad, cfg.ik_twist_tolerance_rad)
        safety.require_solution(style, position_error, orientation_error, twist, tolerances)
        safety.require_above_table(
            self.kinematics.palm(goal),
            self._preshaped_hand_points(style),
            self.world.config.table_top_z,
            cfg.table_clearance_m,
        )
        if not approach:
            return goal, target, rotation, goal
        # the approach point backs off along the palm normal; nearer ones are tried when it is out of reach
        # the approach posture is found by walking back from the goal along the palm normal in 1 cm steps,
        # so it lies on the goal's IK branch and the straight-in path can be tracked all the way
        normal = rotation[:, 2]
        for distance in (cfg.approach_distance_m, 0.66 * cfg.approach_distance_m, 0.33 * cfg.approach_distance_m):
            approach_point = target - distance * normal
            approach_joints = goal
            steps = max(1, math.ceil(distance / 0.01))
            for step in range(1, steps + 1):
                approach_joints, errors, _ = self.kinematics.solve_many(
                    target - distance * step / steps * normal,
                    rotation,
                    approach_joints[None],
                    iterations=8,
                    orientation_weight=cfg.orientation_weight,
                    twist_weight=cfg.twist_weight,
                )
                approach_joints = approach_joints[0]
            if float(errors[0]) <= 3 * cfg.ik_position_tolerance_m:
                return goal, approach_point, rotation, approach_joints
        raise Refused("unreachable", "the approach to the target is out of reach", "target")

    def reach(self, target: np.ndarray, style: str, duration_s: float = 2.0) -> ReachResult:
        """Minimum-jerk Cartesian path to ``target`` through an approach point, palm oriented by style
        (straight there when the palm is already within ``direct_reach_m`` of it, turned for the style)."""
        self.sent_home = False
        cfg = self.config
        safety.require_in_range("duration_s", duration_s, 0.2, 20.0, "duration_s must lie in 0.2 .. 20 s")
        start_q = self.world.chain_encoders()
        start = self.kinematics.palm(start_q)
        nudge = self._is_nudge(start, target, style)
        goal, approach_point, rotation, approach_q = self.plan_reach(target, style, approach=not nudge)
        target = np.asarray(target, dtype=float)
        deadline = self._deadline()
        self.moving = True
        if not any(self.hand.closure.values()):
            # an open hand takes the style's pre-shape on the way (a closed one keeps its grip)
            self.hand.thumb_preshape = self.style_preshape(style)
            self.hand.style = style
            self.world.command_hand(self.hand_targets(self.hand.closure, self.hand.thumb_preshape), self._hand_forces())
        try:
            if nudge:
                q = self._cartesian_path(start[:3, 3], target, start[:3, :3], rotation, duration_s, start_q, deadline)
            else:
                first = duration_s * cfg.approach_fraction
                # to the approach point in joint space, onto the goal's IK branch (a Cartesian line from
                # home can end on another branch, from which the straight-in part cannot reach the
                # target); then straight in along the palm normal, minimum-jerk in Cartesian space
                waypoints = self._transport(start_q, approach_q, target, rotation[:, 2], self._open_hand_points[style])
                for a, b in zip([start_q, *waypoints[:-1]], waypoints, strict=True):
                    self._joint_path(a, b, first / len(waypoints), deadline)
                q = self._cartesian_path(
                    approach_point, target, rotation, rotation, duration_s - first, approach_q, deadline
                )
            # finish on the tracked branch: jumping to the planned ``goal`` (another IK branch for the same
            # pose) would swing the hand through postures that dip into the object
            q, _, _ = self.kinematics.solve_many(
                target,
                rotation,
                q[None],
                iterations=20,
                orientation_weight=cfg.orientation_weight,
                twist_weight=cfg.twist_weight,
            )
            self.world.command_chain(q[0])
            self._settle(deadline)
        finally:
            self.moving = False
        palm = self.palm_estimate()
        error = float(np.linalg.norm(palm[:3, 3] - target))
        return ReachResult(error <= cfg.position_tolerance_m, error, palm)

    def _is_nudge(self, palm: np.ndarray, target: np.ndarray, style: str) -> bool:
        """Whether a reach from ``palm`` (4x4) is a nudge: the target near, the palm turned for the style.
        False for any target or style plan_reach would refuse as malformed (it says why)."""
        cfg = self.config
        if not safety.is_well_formed(target, style, STYLE_ROTATIONS):
            return False
        target = np.asarray(target, dtype=float)
        tilt = float(np.linalg.norm(model.rotation_error(palm[:3, :3], STYLE_ROTATIONS[style])))
        return float(np.linalg.norm(palm[:3, 3] - target)) <= cfg.direct_reach_m and tilt <= cfg.direct_reach_tilt_rad

    def _transport(
        self, start_q: np.ndarray, approach_q: np.ndarray, target: np.ndarray, normal: np.ndarray, points: np.ndarray
    ) -> list[np.ndarray]:
        """Joint postures to pass on the way to the approach posture (the last one): directly when the
        joint-space path keeps the hand (``points``, palm frame) out of the region in front of the palm's goal
        (where the object stands), else through a posture higher up."""
        # the hand may come no deeper toward the object than it stands at the approach posture
        palm = self.kinematics.palm(approach_q)
        limit = float(((points @ palm[:3, :3].T + palm[:3, 3] - target) @ normal).max()) + 0.005

        def clear(waypoints: list[np.ndarray]) -> bool:
            return all(
                self._path_clear(a, b, target, normal, limit, points)
                for a, b in zip([start_q, *waypoints[:-1]], waypoints, strict=True)
            )

        if clear([approach_q]):
            return [approach_q]
        # the detours, tried in order and solved only when the ones before are blocked (each costs a few
        # vectorised IK solves)
        middle = (start_q + approach_q) / 2
        approach_palm = self.kinematics.palm(approach_q)[:3, 3]
        start_palm = self.kinematics.palm(start_q)[:3, 3]
        rotation = self.kinematics.palm(approach_q)[:3, :3]
        start_rotation = self.kinematics.palm(start_q)[:3, :3]
        for height in (0.06, 0.10, 0.14):
            # the via postures keep the hand turned as at the approach (or as at the start), so the open
            # fingers do not swing down into the object on the way
            vias, errors, _ = self.kinematics.solve_many(
                approach_palm + np.array([0.0, 0.0, height]),
                rotation,
                np.vstack([approach_q, middle, start_q]),
                iterations=60,
                orientation_weight=0.02,
                twist_weight=0.02,
            )
            best = int(np.argmin(errors))
            if errors[best] >= 0.02:
                continue
            via = vias[best]
            if clear([via, approach_q]):
                return [via, approach_q]
            # from a low start (home beside the table), rise first
            ups, up_errors, _ = self.kinematics.solve_many(
                np.array([*start_palm[:2], max(start_palm[2], approach_palm[2] + height)]),
                start_rotation,
                np.vstack([start_q, via]),
                iterations=60,
                orientation_weight=0.02,
                twist_weight=0.02,
            )
            rise = [ups[int(np.argmin(up_errors))], via, approach_q]
            if up_errors.min() < 0.02 and clear(rise):
                return rise
        return [approach_q]

    def _path_clear(
        self, a: np.ndarray, b: np.ndarray, target: np.ndarray, normal: np.ndarray, limit: float, points: np.ndarray
    ) -> bool:
        """Whether the joint-space min-jerk path from ``a`` to ``b`` keeps the open hand clear of the table
        and of the object in front of the goal (:func:`safety.path_clear`)."""

        def palm_along(s: float) -> np.ndarray:
            return self.kinematics.palm(a + min_jerk(s) * (b - a))

        return safety.path_clear(palm_along, target, normal, limit, points, self.world.config.table_top_z)

    # ----------------------------------------------------------------------------------------- grasp

    def grasp(self, taxel_threshold: float = 0.0, duration_s: float = 1.5) -> list[FingerResult]:
        """Close each finger until its fingertip taxel sum passes the threshold or it reaches its limit."""
        self.sent_home = False
        cfg = self.config
        safety.require_in_range(
            "taxel_threshold", taxel_threshold, 0.0, 12 * 255, "taxel_threshold must lie in 0 .. 3060 (0 = default)"
        )
        safety.require_in_range("duration_s", duration_s, 0.1, 20.0, "duration_s must lie in 0.1 .. 20 s")
        threshold = taxel_threshold or cfg.taxel_threshold
        deadline = self._deadline()
        rate = CONTROL_STEPS * TIME_STEP / cfg.close_time_s
        closure = dict(self.hand.closure)
        stopped: dict[str, StopReason] = {}
        self.moving = True
        try:
            if self.hand.style == "side" and cfg.thumb_side_swing_first and not any(closure.values()):
                self._oppose_thumb(deadline)
            ticks = max(1, round(duration_s / (CONTROL_STEPS * TIME_STEP)))
            for _ in range(ticks):
                frame = self.skin_frame()
                sums = self.skin.finger_sums(frame)
                # the fingers close first, the thumb swings into opposition and waits until a finger
                # holds the far side: a thumb that arrives first only pushes the object away
                fingers_set = any(stopped.get(f) == "threshold" for f in FINGERS if f != "thumb") or all(
                    f in stopped for f in FINGERS if f != "thumb"
                )
                for finger in FINGERS:
                    if finger in stopped:
                        continue
                    thumb_waits = finger == "thumb" and not fingers_set and cfg.thumb_waits
                    if sums[finger] >= threshold and not thumb_waits:
                        stopped[finger] = "threshold"
                    elif closure[finger] >= 1.0:
                        stopped[finger] = "limit"
                    elif thumb_waits and closure[finger] >= cfg.thumb_swing_share:
                        continue
                    else:
                        closure[finger] = min(1.0, closure[finger] + rate)
                self.world.command_hand(self.hand_targets(closure, self.hand.thumb_preshape), self._hand_forces())
                self._tick(deadline)
                if len(stopped) == len(FINGERS):
                    break
            # every finger that touched now squeezes at once, so no finger pushes the object alone
            for finger, reason in stopped.items():
                if reason == "threshold":
                    closure[finger] = min(1.0, closure[finger] + cfg.squeeze)
            self.world.command_hand(self.hand_targets(closure, self.hand.thumb_preshape), self._hand_forces())
            for _ in range(round(0.2 / (CONTROL_STEPS * TIME_STEP))):
                self._tick(deadline)
        finally:
            self.moving = False
            self.hand.closure = closure
        frame = self.skin_frame()
        sums = self.skin.finger_sums(frame)
        return [
            FingerResult(finger, sums[finger] >= cfg.contact_threshold, sums[finger], stopped.get(finger, "timeout"))
            for finger in FINGERS
        ]

    def _oppose_thumb(self, deadline: float) -> None:
        """Swing the open hand's thumb from its pre-shape into opposition (min-jerk), the fingers still open."""
        cfg = self.config
        start = cfg.thumb_open_rad if self.hand.thumb_preshape is None else self.hand.thumb_preshape
        ticks = max(1, round(cfg.thumb_swing_s / (CONTROL_STEPS * TIME_STEP)))
        for tick in range(1, ticks + 1):
            thumb = start + min_jerk(tick / ticks) * (cfg.thumb_oppose_rad - start)
            self.world.command_hand(self.hand_targets(self.hand.closure, thumb), self._hand_forces())
            self._tick(deadline)
        self.hand.thumb_preshape = cfg.thumb_oppose_rad

    # ------------------------------------------------------------------------------------------ lift

    def plan_lift(self, start_q: np.ndarray, height_m: float) -> tuple[np.ndarray, float]:
        """The lift's path from ``start_q`` (chain joints): the postures of a walk straight up by ``height_m``
        in 1 cm steps, and how far (m) its last posture ends short of the top. Walking up from the current
        posture keeps one IK branch; the palm may tilt a little on the way (the orientation weighs less than
        in a reach), since near the edge of the workspace iCub's wrist cannot keep a palm-down hand level
        for 10 cm."""
        cfg = self.config
        start = self.kinematics.palm(start_q)
        steps = max(1, math.ceil(height_m / 0.01))
        path = [np.asarray(start_q, dtype=float)]
        short = 0.0
        for step in range(1, steps + 1):
            point = start[:3, 3] + np.array([0.0, 0.0, height_m * step / steps])
            q, errors, _ = self.kinematics.solve_many(
                point,
                start[:3, :3],
                path[-1][None],
                iterations=8,
                orientation_weight=cfg.lift_orientation_weight,
                twist_weight=cfg.twist_weight,
            )
            path.append(q[0])
            short = float(errors[0])
        return np.array(path), short

    def lift(self, height_m: float = 0.10, hold_s: float = 1.0, duration_s: float = 1.5) -> LiftResult:
        """Raise the palm straight up, hold, and judge the grasp by skin and encoders (and record the truth)."""
        self.sent_home = False
        cfg = self.config
        safety.require_in_range("height_m", height_m, 0.0, 0.25)
        safety.require_in_range("hold_s", hold_s, 0.0, 10.0)
        safety.require_in_range("duration_s", duration_s, 0.2, 20.0)
        start_q = self.world.chain_encoders()
        waypoints, short = self.plan_lift(start_q, height_m)
        if short > 3 * cfg.ik_position_tolerance_m:
            raise Refused("unreachable", "the arm cannot lift that high from here", "height_m")
        steps = len(waypoints) - 1
        deadline = self._deadline()
        tracker = GripTracker(round(cfg.contact_dropout_s / (5 * CONTROL_STEPS * TIME_STEP)))
        self.moving = True
        try:
            ticks = max(1, round(duration_s / (CONTROL_STEPS * TIME_STEP)))
            for tick in range(1, ticks + 1):
                # min-jerk timing along the planned postures, linear between them
                where = min_jerk(tick / ticks) * steps
                index = min(int(where), steps - 1)
                fraction = where - index
                self.world.command_chain(waypoints[index] + fraction * (waypoints[index + 1] - waypoints[index]))
                self._tick(deadline)
                if tick % 5 == 0:
                    tracker.sample(*self.grasp_check(self.skin_frame()))
            for tick in range(max(1, round(hold_s / (CONTROL_STEPS * TIME_STEP)))):
                self._tick(deadline)
                if tick % 5 == 0:
                    tracker.sample(*self.grasp_check(self.skin_frame()))
            tracker.sample(*self.grasp_check(self.skin_frame()), final=True)
        finally:
            self.moving = False
        held, min_fingers = tracker.held, tracker.min_fingers
        self.truth = lift_truth(self.world, height_m, cfg.lift_rise_fraction, held)
        truth = self.truth
        return LiftResult(bool(held), int(min_fingers), self.palm_estimate(), truth.object_rose, truth.object_lift_m)

    # ------------------------------------------------------------------------------------- open, home

    def open(self) -> np.ndarray:
        """Open the hand (release); returns the palm estimate."""
        self.sent_home = False
        deadline = self._deadline()
        self.moving = True
        try:
            start = dict(self.hand.closure)
            cfg = self.config
            thumb_from = cfg.thumb_open_rad if self.hand.thumb_preshape is None else self.hand.thumb_preshape
            ticks = max(1, round(cfg.open_duration_s / (CONTROL_STEPS * TIME_STEP)))
            for tick in range(1, ticks + 1):
                s = min_jerk(tick / ticks)
                closure = {finger: (1 - s) * start[finger] for finger in FINGERS}
                # the thumb's pre-shape goes back to the open hand's opposition as the fingers open
                thumb = thumb_from + s * (cfg.thumb_open_rad - thumb_from)
                self.world.command_hand(self.hand_targets(closure, thumb), self._hand_forces())
                self._tick(deadline)
            self.hand.closure = dict.fromkeys(FINGERS, 0.0)
            self.hand.thumb_preshape = None
            self.hand.style = None
        finally:
            self.moving = False
        return self.palm_estimate()

    def home(self) -> np.ndarray:
        """Open the hand, then move the arm back to the home posture along a joint-space min-jerk path."""
        if any(value > 0 for value in self.hand.closure.values()):
            self.open()
        deadline = self._deadline()
        self.moving = True
        try:
            start = self.world.chain_encoders()
            # rise first if the hand is low, so the way home does not sweep the table
            palm = self.kinematics.palm(start)
            if palm[2, 3] < self.kinematics.palm(self.home_joints)[2, 3] - 0.05:
                up = palm[:3, 3] + np.array([0.0, 0.0, 0.06])
                q, error, _ = self.solve(up, palm[:3, :3], seed=start)
                if error < 0.01:
                    self._joint_path(start, q, 0.25, deadline)
                    start = q
            self._joint_path(start, self.home_joints, self.config.home_duration_s, deadline)
            for _ in range(round(0.1 / (CONTROL_STEPS * TIME_STEP))):
                self._tick(deadline)
            self.sent_home = True
        finally:
            self.moving = False
        return self.palm_estimate()
