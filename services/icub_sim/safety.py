"""What the controller refuses before it moves, and how a motion stops: the iCub's safety checks.

Every check here runs on the controller's own model (no truth) and either passes or raises
:class:`Refused` with a structured error code (``bad_request``: a malformed request; ``unreachable``: the
arm cannot do it). A motion that overruns its wall-clock budget raises :class:`MotionTimeout` after the
arm was told to hold. The checks import nothing of the physics (they take the model's numbers):

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_behaviours.py -k "refused or bad_requests"
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from graspling.services.icub_sim import robot_model as model

ARM_LENGTH_M = 0.42  # m, shoulder to palm with the arm stretched (iKin's link lengths, rounded up)


class Refused(Exception):
    """A request the controller will not execute; ``code`` is the structured error code."""

    def __init__(self, code: str, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.field = field

    def __reduce__(self) -> tuple[type[Refused], tuple[str, str, str | None]]:
        return (Refused, (self.code, str(self), self.field))


class MotionTimeout(Exception):
    """A motion overran its wall-clock budget; the arm now holds where it is."""


def require_in_range(name: str, value: float, low: float, high: float, message: str | None = None) -> None:
    """Refuse (``bad_request`` on ``name``) a value that is not finite or lies outside ``low .. high``."""
    if not math.isfinite(value) or not low <= value <= high:
        raise Refused("bad_request", message or f"{name} must lie in {low} .. {high}", name)


def is_well_formed(target: np.ndarray, style: str, styles: dict[str, np.ndarray]) -> bool:
    """Whether ``style`` is one of ``styles`` and ``target`` is 3 finite numbers."""
    target = np.asarray(target, dtype=float)
    return style in styles and target.shape == (3,) and bool(np.isfinite(target).all())


def require_reach_request(target: np.ndarray, style: str, styles: dict[str, np.ndarray]) -> np.ndarray:
    """The target as a float array, or ``bad_request`` for an unknown style or a malformed target."""
    if style not in styles:
        raise Refused("bad_request", f"unknown grasp style {style!r}; use side or top", "style")
    target = np.asarray(target, dtype=float)
    if target.shape != (3,) or not np.isfinite(target).all():
        raise Refused("bad_request", "target must be 3 finite numbers (m)", "target")
    return target


def reach_radius(kinematics: model.ArmKinematics) -> float:
    """A bound on how far from the waist the palm can be: the farthest the shoulder gets from it over
    the torso's range, plus the arm's length (0.42 m from the shoulder). Only a quick refusal of
    targets far out of reach; the IK decides the rest."""
    corners = [
        [pitch, 0.0, yaw, *np.zeros(7)]
        for pitch in (model.CHAIN_LOWER[0], model.CHAIN_UPPER[0])
        for yaw in (model.CHAIN_LOWER[2], 0.0, model.CHAIN_UPPER[2])
    ]
    return max(float(np.linalg.norm(kinematics.shoulder(np.array(q)))) for q in corners) + ARM_LENGTH_M


def require_within_radius(target: np.ndarray, radius_m: float) -> None:
    """Refuse (``unreachable``) a target beyond :func:`reach_radius` of the waist."""
    if np.linalg.norm(target) > radius_m:
        raise Refused("unreachable", "target is beyond the arm's length from the shoulder", "target")


def require_solution(
    style: str,
    position_error: float,
    orientation_error: float,
    twist: float,
    tolerances: tuple[float, float, float],
) -> None:
    """Refuse (``unreachable``) an IK goal off by more than the (position m, tilt rad, twist rad) tolerances.

    The IK clamps every joint to its range, so a target past the joint limits shows up here as a position
    or orientation error the arm cannot close.
    """
    position_tolerance, orientation_tolerance, twist_tolerance = tolerances
    if position_error > position_tolerance or orientation_error > orientation_tolerance or twist > twist_tolerance:
        raise Refused(
            "unreachable",
            f"no arm posture puts the palm there with a {style} grasp "
            f"(best {position_error * 100:.1f} cm off, palm tilted {math.degrees(orientation_error):.0f}"
            f" deg, turned {math.degrees(twist):.0f} deg)",
            "target",
        )


def require_above_table(palm: np.ndarray, hand_points: np.ndarray, table_top_z: float, clearance_m: float) -> None:
    """Refuse (``unreachable``) a palm pose (4x4) that puts the hand (``hand_points``, palm frame, the
    phalanges' axes, so a finger's radius is added) lower than ``clearance_m`` above the table top."""
    world_points = hand_points @ palm[:3, :3].T + palm[:3, 3]
    lowest = float(world_points[:, 2].min()) - model.FINGER_RADIUS
    if lowest < table_top_z + clearance_m:
        raise Refused(
            "unreachable",
            f"the hand would go {100 * (table_top_z - lowest):.1f} cm into the table",
            "target",
        )


def path_clear(
    palm_along: Callable[[float], np.ndarray],
    target: np.ndarray,
    normal: np.ndarray,
    limit: float,
    points: np.ndarray,
    table_top_z: float,
) -> bool:
    """Whether a path keeps the open hand (``points``, model, palm frame) above the table and, within
    10 cm of the goal, no deeper along the palm normal than ``limit`` (m from the goal) and within 6 cm
    not past the goal's palm plane, in 12 steps. ``palm_along(s)`` is the palm (4x4) at ``s`` in 0..1."""
    for s in np.linspace(0.0, 1.0, 13)[1:-1]:
        palm = palm_along(float(s))
        world_points = points @ palm[:3, :3].T + palm[:3, 3]
        relative = world_points - target
        depth = relative @ normal
        lateral = np.linalg.norm(relative - depth[:, None] * normal, axis=1)
        # never deeper than at the approach near the goal, and never past the goal's palm plane over
        # the object itself (within 6 cm of the goal: the catalog's objects are at most 8 cm across)
        if (
            np.any(((depth > limit) & (lateral < 0.10)) | ((depth > -0.005) & (lateral < 0.06)))
            or world_points[:, 2].min() < table_top_z
        ):
            return False
    return True
