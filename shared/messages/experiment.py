"""The experiment side: the simulated caregiver's correction and the coordinator's status."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from graspling.shared.codec import array_field, optional_array_field
from graspling.shared.messages.learner import AxisError
from graspling.shared.vocabulary import GraspStyle


@dataclass(frozen=True)
class CorrectRequest:
    """``caregiver/correct``: the hand is held before the grasp; move it to where a grasp would hold."""

    SCHEMA: ClassVar[str] = "CorrectRequest"
    VERSION: ClassVar[int] = 3  # 3: owner

    style: GraspStyle
    attempt: int = 0  # 0 for the first correction, 1.. after a failed grasp
    placed_position: np.ndarray | None = optional_array_field(
        "<f8", (3,), doc="m, robot frame: where the object was put; a person refuses to correct if it was knocked away"
    )
    # the caller's arm-owner id: the caregiver moves the arm on the caller's behalf, under the caller's lease
    # (icub/right_arm/lease), so a correction is no second commander; "" is refused
    owner: str = ""


@dataclass(frozen=True)
class CorrectReply:
    SCHEMA: ClassVar[str] = "CorrectReply"
    VERSION: ClassVar[int] = 2

    correction: np.ndarray = array_field("<f8", (3,), doc="m, palm displacement, robot frame")
    palm_before: np.ndarray = array_field("<f8", (3,))
    palm_after: np.ndarray = array_field("<f8", (3,))
    object_moved_m: float | None = None  # m on the table from placed_position when corrected; None: not known


@dataclass(frozen=True)
class Tally:
    """Attempts and tactile successes of one condition so far (CoordinatorStatus.tallies)."""

    SCHEMA: ClassVar[str] = "Tally"
    VERSION: ClassVar[int] = 1

    style: str
    stage: str  # stage1, stage2, test
    condition: str  # explore-random, caregiver, two-stage, control, hand-coded, ...
    run: str  # "" the run's own attempts; "curve-20": the learning-curve point trained on 20 stage-2 trials
    attempts: int
    successes: int


@dataclass(frozen=True)
class CrossValidation:
    """One cross-validation table's row as it came back from ``learner/evaluate`` (Tables 7.2-7.6)."""

    SCHEMA: ClassVar[str] = "CrossValidation"
    VERSION: ClassVar[int] = 1

    style: str
    model: str  # stage1, two_stage, control
    n_trials: int
    axes: list[AxisError]


@dataclass(frozen=True)
class CoordinatorStatus:
    """``coordinator/status``: what the experiment is doing, and its results so far."""

    SCHEMA: ClassVar[str] = "CoordinatorStatus"
    VERSION: ClassVar[int] = 2  # 2: tallies, cross_validation

    stamp: float
    seq: int
    run_id: str
    mode: str  # stage1, stage2, testing, analysis, done
    phase: str  # place, perceive, predict, reach, correct, grasp, lift, store
    style: str
    object: str
    trials: int
    successes: int
    planned: int
    progress: float  # 0..1
    tallies: list[Tally] = field(default_factory=list)  # per style, stage, condition and learning-curve run
    cross_validation: list[CrossValidation] = field(default_factory=list)  # as each evaluation comes back
