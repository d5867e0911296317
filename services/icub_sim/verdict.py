"""The tactile verdict of a grasp: did the hand hold the object, judged by touch alone as the robot would.

A grip is the thumb and at least one opposing fingertip touching (fingertip taxel sum at or above the
contact threshold). Over a lift the grip must hold at every sample, forgiving short dropouts, and at the
last one. The truth (did the object really rise) is kept apart in :class:`TrialTruth`, for the trials'
records only; the verdict never reads it. Tested through the lift:

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_behaviours.py
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspling.services.icub_sim.world import World
from graspling.shared.messages.icub import FINGERS


@dataclass
class LiftResult:
    held: bool  # the tactile verdict
    min_contact_fingers: int
    palm: np.ndarray
    object_rose: bool  # ground truth: the object rose with the hand (sim only)
    object_lift_m: float


@dataclass
class TrialTruth:
    """What really happened in the last grasp attempt (sim only)."""

    object_rose: bool = False
    object_lift_m: float = 0.0
    tactile_held: bool = False


def fingers_touching(finger_sums: dict[str, float], contact_threshold: float) -> set[str]:
    """The fingers whose fingertip taxel sum reaches ``contact_threshold``."""
    return {finger for finger, total in finger_sums.items() if total >= contact_threshold}


def grip_of(touching: set[str]) -> tuple[bool, int]:
    """(thumb and an opposing finger touch, number of fingertips touching)."""
    return "thumb" in touching and len(touching) >= 2, len(touching)


class GripTracker:
    """The tactile verdict over a lift: the grip must hold at every sample, forgiving dropouts of up to
    ``tolerated`` consecutive samples (a taxel reading flickers as a pad rolls on the surface), but never
    at the last sample."""

    def __init__(self, tolerated: int) -> None:
        self.tolerated = tolerated
        self.held = True
        self.min_fingers = len(FINGERS)
        self._missing = 0

    def sample(self, grip: bool, fingers: int, final: bool = False) -> None:
        """Record one reading: whether the grip holds and how many fingertips touch."""
        self._missing = 0 if grip else self._missing + 1
        if self._missing > self.tolerated or (final and not grip):
            self.held = False
        if grip or self._missing > self.tolerated or final:
            self.min_fingers = min(self.min_fingers, fingers)


def lift_truth(world: World, height_m: float, rise_fraction: float, tactile_held: bool) -> TrialTruth:
    """What really happened in a lift of ``height_m``: the object's centre rose at least ``rise_fraction``
    of it and its lowest point is more than 1 cm above the table top, read from the physics (sim only)."""
    lift = world.object_lift()
    rose = world.object_id is not None and lift >= rise_fraction * height_m and world.object_height() > 0.01
    return TrialTruth(object_rose=bool(rose), object_lift_m=lift, tactile_held=bool(tactile_held))
