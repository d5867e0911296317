"""The simulated caregiver of stage 2: a person who moves the held hand to where a grasp holds.

What the person knows: where the object really is and how big it is (``world/truth``, the sim-only key
a person's eyes stand in for) and, for each object they have handled, where its grasps hold: the centre
of its success region at several table positions, measured by a scan (``knowledge.json``, made by
``graspling knowledge``; :mod:`graspling.shared.caregiver_knowledge`), so
they guide the hand to where *this* object grasps, as the thesis' person did. For an object they have
no scan of they fall back on a grasp rule per style — one spot relative to the object's face, fitted by
``graspling/tools/calibrate_caregiver.py`` and stored in ``calibration.yaml`` — and say so.
What the person does: look at the hand, push it toward where it should be, look again, and push again
(at most ``max_pushes`` times, until it is within ``tolerance_m``). Each push is an
``icub/right_arm/reach`` from where the controller believes the palm is by the error the person sees
— the same motion a push on a compliant arm would cause. The person is not exact: the spot they aim at
carries Gaussian eye–hand noise on all three axes (σ = ``noise_m`` each), drawn anew for every
correction. There is no dead band: the person always goes for the spot of this object (plus their
noise), wherever stage 1 left the hand; what stage 2 learns, the correction, is that spot minus where
stage 1 put the hand.

A person does not correct a hand that knocked the object away: if the object stands more than
``knocked_m`` (2 cm) from where it was put, the features the robot saw no longer describe where it is,
and a correction there would teach the robot a palm position relative to an object that is elsewhere.
The person refuses (``failed``); the coordinator gives the pose up and places the object elsewhere.

The person pushes on the caller's behalf, under the caller's lease on the arm: a push refused ``busy``
(another owner commands the arm) ends the correction with that error, not with a correction of zero.

The correction is the palm's displacement as the robot measures it (the controller's palm estimate
after minus before), so the learner can add it to the offsets the robot reached with: reaching with
offset + correction puts the palm where the person put it.

Nothing here knows of a bus: the person acts through an :class:`Arm` (truth, reach, palm estimate).
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graspling.services.caregiver_sim.rules import GraspRule, true_surface_centre
from graspling.shared.caregiver_knowledge import Knowledge
from graspling.shared.errors import BUSY, FAILED, NOT_READY, RpcError
from graspling.shared.messages import CorrectReply, ReachReply, WorldTruth
from graspling.shared.vocabulary import GraspStyle

log = logging.getLogger("graspling.caregiver")


class Arm(Protocol):
    """What the caregiver needs of the robot and the world."""

    def truth(self) -> WorldTruth:
        """Where the object and the palm really are."""
        ...

    def palm_estimate(self) -> np.ndarray:
        """Where the controller believes the palm is (m, robot frame)."""
        ...

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> ReachReply:
        """Move the palm to ``target`` in the controller's frame; RpcError if refused."""
        ...


@dataclass
class CaregiverSettings:
    noise_m: float = 0.003  # m, std per axis of where the person aims (human imprecision)
    max_pushes: int = 3  # pushes per correction: push, look, push again
    tolerance_m: float = 0.0015  # m, close enough: the person stops pushing
    push_duration_s: float = 0.5  # s of simulated motion per push (a nudge of a few mm)
    seed: int = 0  # seeds the person's imprecision
    knocked_m: float = 0.02  # m on the table from where the object was put: farther, it was knocked away


@dataclass
class CorrectionLog:
    """What one correction did, for logs and tests."""

    aimed_at: np.ndarray  # m, the true palm position the person aimed at (rule + noise)
    pushes: int
    final_error_m: float  # m, true palm to the aimed-at spot after the last push
    refused: str | None = None  # the reach's refusal, if a push was refused
    true_palm_after: np.ndarray = field(default_factory=lambda: np.zeros(3))


def situation_key(truth: WorldTruth, style: str) -> int:
    """A 32-bit digest of the object, where it stands (to 0.1 mm) and the style."""
    where = np.round(np.asarray(truth.object_position, dtype=float) * 1e4).astype(np.int64)
    return zlib.crc32(f"{truth.object}|{style}|{where.tolist()}".encode())


class Caregiver:
    """Corrects the held hand: to the measured centre of this object's success region where the person
    knows the object (``knowledge``), else by the grasp rule of the style (the fallback, with a warning)."""

    def __init__(
        self,
        rules: dict[str, GraspRule],
        settings: CaregiverSettings | None = None,
        knowledge: Knowledge | None = None,
        warn: Callable[[str], None] = log.warning,
    ) -> None:
        self.rules = rules
        self.settings = settings or CaregiverSettings()
        self.knowledge = knowledge
        self.warn = warn
        self.round_objects: dict[str, bool] = {}  # object -> its footprint is round (yaw changes nothing)
        self.last: CorrectionLog | None = None
        self._warned: set[tuple[str, str]] = set()  # (style, object) the rule stood in for, said once each

    def spot(self, style: str, truth: WorldTruth) -> tuple[np.ndarray, str]:
        """Where the person wants the true palm, before their noise, and what they went by: ``knowledge``
        (this object's measured success region here, interpolated between the scanned positions) or
        ``rule`` (the style's grasp rule: an object the person has no scan of)."""
        name = truth.object or ""
        round_footprint = self.round_objects.get(name, False)
        if self.knowledge is not None:
            x, y = (float(v) for v in truth.object_position[:2])
            offset = self.knowledge.palm_offset(style, name, x, y, truth.object_size)
            if offset is not None:
                return np.asarray(true_surface_centre(truth, style, round_footprint) + offset), "knowledge"
        if style not in self.rules:
            raise RpcError("bad_request", f"no grasp rule for style {style!r}; known: {', '.join(self.rules)}", "style")
        if (style, name) not in self._warned:
            self._warned.add((style, name))
            size = np.round(100 * np.asarray(truth.object_size, dtype=float), 1).tolist()
            self.warn(
                f"no measured success region of {name!r} ({size} cm) for {style}: the person goes by the "
                "style's grasp rule (graspling knowledge --scan makes it)"
            )
        return self.rules[style].palm_target(truth, style, round_footprint), "rule"

    def aim(self, style: str, truth: WorldTruth, rng: np.random.Generator) -> np.ndarray:
        """Where the person aims the true palm: :meth:`spot` plus their eye–hand noise on every axis."""
        spot, _source = self.spot(style, truth)
        return np.asarray(spot + rng.normal(0.0, self.settings.noise_m, 3))

    def correct(
        self, arm: Arm, style: GraspStyle, attempt: int = 0, placed_position: np.ndarray | None = None
    ) -> CorrectReply:
        """Move the held hand to where a grasp of the object holds; the palm's displacement.

        ``placed_position`` (m, robot frame), where the object was put: if the reach knocked it farther
        than ``knocked_m`` on the table, RpcError ``failed`` and the hand is not touched.
        """
        truth = arm.truth()
        if truth.object is None:
            raise RpcError(NOT_READY, "there is no object on the table to grasp")
        moved = None
        if placed_position is not None:
            moved = float(np.linalg.norm(np.asarray(truth.object_position[:2]) - np.asarray(placed_position[:2])))
            if moved > self.settings.knocked_m:
                raise RpcError(
                    FAILED,
                    f"the {truth.object} was knocked {100 * moved:.1f} cm from where it was put: place it again",
                    "placed_position",
                )
        # The person's imprecision for this object where it stands, at this try: the same trial corrected
        # again (a retry, another run, another robot) is corrected the same way.
        rng = np.random.default_rng(np.random.SeedSequence([self.settings.seed, situation_key(truth, style), attempt]))
        true_palm = np.asarray(truth.palm_position, dtype=float)
        aimed = self.aim(style, truth, rng)
        before = np.asarray(arm.palm_estimate(), dtype=float)
        believed = before.copy()  # where the controller thinks the palm is, after each push
        pushes = 0
        refused = None
        for _ in range(self.settings.max_pushes):
            error = aimed - true_palm
            if float(np.linalg.norm(error)) <= self.settings.tolerance_m:
                break
            try:
                reply = arm.reach(believed + error, style, self.settings.push_duration_s)
            except RpcError as refusal:
                if refusal.code == BUSY:  # another owner commands the arm: not the caller's to correct
                    raise
                refused = f"{refusal.code}: {refusal.message}"  # it will not go there: the person stops
                break
            pushes += 1
            believed = np.asarray(reply.palm_position, dtype=float)
            true_palm = np.asarray(arm.truth().palm_position, dtype=float)
        self.last = CorrectionLog(aimed, pushes, float(np.linalg.norm(aimed - true_palm)), refused, true_palm)
        return CorrectReply(correction=believed - before, palm_before=before, palm_after=believed, object_moved_m=moved)


__all__ = ["Arm", "Caregiver", "CaregiverSettings", "CorrectionLog", "true_surface_centre"]
