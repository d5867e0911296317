"""The experiment side: the simulated caregiver's correction and the coordinator's status."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from graspling.shared.codec import array_field, optional_array_field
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
class CoordinatorStatus:
    """``coordinator/status``: what the experiment is doing."""

    SCHEMA: ClassVar[str] = "CoordinatorStatus"
    VERSION: ClassVar[int] = 1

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
