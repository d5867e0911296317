"""The grasp verdict: did the hand hold the object, judged as the real iCub's grasp check judges it.

iCub's check reads the skin and the fingers' encoders: a hand whose torque-capped fingers stopped short of
where the same command puts an empty hand holds something. So a sample reads "holding" when the thumb and
an opposing fingertip touch (fingertip taxel sum at or above the contact threshold), or when some finger is
blocked (its joints short of the empty hand's closure) while the skin feels something (a fingertip or the
palm): an object held on the thumb's phalanges or against the palm, with no lasting fingertip contact.
A dropped object frees the fingers, which reach the empty hand's closure, and nothing touches. Over a lift
the reading must hold at every sample, forgiving short dropouts, and at the last one. The truth (did the
object really rise) is kept apart in :class:`TrialTruth`, for the trials' records only; the verdict never
reads it (no object pose). Tested on readings and through the lift:

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_verdict.py
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspling.services.icub_sim.world import World
from graspling.shared.messages.icub import FINGERS


@dataclass
class LiftResult:
    held: bool  # the grasp verdict (skin and encoders)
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


@dataclass(frozen=True)
class HandReading:
    """What the hand senses at one instant: skin and encoders, nothing of the world."""

    finger_sums: dict[str, float]  # each fingertip's taxel sum (0..3060)
    palm_sum: float  # the palm's 48 taxels' sum (0..12240)
    # rad, per finger: how far its joints stand short of the empty hand's closure at the same command (the
    # largest over its joints, positive toward open): a finger the object blocks stands short by 0.5-2.6 rad
    shortfall_rad: dict[str, float]


def holding(reading: HandReading, contact_threshold: float, blocked_rad: float) -> tuple[bool, int]:
    """(the hand holds something, number of fingertips touching) at one reading: a fingertip grip, or a
    finger blocked more than ``blocked_rad`` short of the empty hand's closure while a fingertip or the palm
    feels at least ``contact_threshold``. A blocked finger alone is not enough: a finger still moving toward
    its target (just after a drop) reads short for a few ticks with nothing in the hand."""
    touching = fingers_touching(reading.finger_sums, contact_threshold)
    grip, fingertips = grip_of(touching)
    blocked = any(shortfall > blocked_rad for shortfall in reading.shortfall_rad.values())
    felt = bool(touching) or reading.palm_sum >= contact_threshold
    return grip or (blocked and felt), fingertips


class GripTracker:
    """The verdict over a lift: the hand must hold (:func:`holding`) at every sample, forgiving dropouts of up to
    ``tolerated`` consecutive samples (a taxel reading flickers as a pad rolls on the surface), but never
    at the last sample."""

    def __init__(self, tolerated: int) -> None:
        self.tolerated = tolerated
        self.held = True
        self.min_fingers = len(FINGERS)
        self._missing = 0

    def sample(self, grip: bool, fingers: int, final: bool = False) -> None:
        """Record one reading: whether the hand holds and how many fingertips touch."""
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
