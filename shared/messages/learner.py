"""The learner: trial records, training, prediction and cross-validated evaluation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from graspling.shared.codec import array_field, optional_array_field
from graspling.shared.vocabulary import PROBE_PREFIX, GraspStyle, ModelFamily, TrialPhase

Selection = Literal["top_k", "threshold", "thesis"]
# how cross-validation folds are made: seeded splits of the trials, or one fold per object (leave one out)
FoldsBy = Literal["trials", "object"]


@dataclass(frozen=True)
class TrialRecord:
    """``learner/trials``: one grasp attempt, successful or not. Acknowledged only once committed."""

    SCHEMA: ClassVar[str] = "TrialRecord"
    VERSION: ClassVar[int] = 1

    run_id: str
    trial_key: str  # the caller's idempotency key: appending the same key twice stores it once
    stage: TrialPhase
    condition: str  # what produced the offsets: explore-random, explore-guided, two-stage, control, ...
    style: GraspStyle
    object: str
    object_set: Literal["training", "novel"]
    feature_names: list[str]
    tactile_success: bool  # the verdict a real robot has
    true_success: bool | None  # ground truth (the object rose with the hand); None on hardware
    pose: np.ndarray = array_field("<f8", (3,), doc="x, y (m), yaw (rad) where the object was placed")
    features: np.ndarray = array_field("<f8", (-1,))
    offset: np.ndarray = array_field("<f8", (3,), doc="m, the offsets reached with (before correction)")
    stage1_prediction: np.ndarray | None = optional_array_field("<f8", (3,))
    correction: np.ndarray | None = optional_array_field("<f8", (3,), doc="m, the caregiver's push")
    tactile_summary: dict[str, float] = field(default_factory=dict)  # per-finger taxel sums etc.
    started_at: float = 0.0  # s, wall clock
    finished_at: float = 0.0


@dataclass(frozen=True)
class TrialAck:
    SCHEMA: ClassVar[str] = "TrialAck"
    VERSION: ClassVar[int] = 1

    trial_id: int
    duplicate: bool  # the trial_key was already stored; trial_id is the stored one


@dataclass(frozen=True)
class TrainRequest:
    """``learner/train``: fit one model family for a style from the stored trials."""

    SCHEMA: ClassVar[str] = "TrainRequest"
    VERSION: ClassVar[int] = 1

    run_id: str
    style: GraspStyle
    stage: ModelFamily
    selection: Selection = "thesis"  # thesis = 7 features from the per-axis top-20 (§5.4.3)
    k: int = 7  # features per axis for top_k
    threshold: float = 0.04  # relevancy threshold for selection = threshold


@dataclass(frozen=True)
class AxisSelection:
    SCHEMA: ClassVar[str] = "AxisSelection"
    VERSION: ClassVar[int] = 1

    axis: Literal["x", "y", "z"]
    features: list[str]
    weights: list[float]  # ReliefF weights of the selected features, same order


@dataclass(frozen=True)
class TrainReply:
    SCHEMA: ClassVar[str] = "TrainReply"
    VERSION: ClassVar[int] = 1

    model_id: str
    style: GraspStyle
    stage: ModelFamily
    n_trials: int
    axes: list[AxisSelection]


@dataclass(frozen=True)
class PredictRequest:
    """``learner/predict``: offsets for an object from its features, with every trained model."""

    SCHEMA: ClassVar[str] = "PredictRequest"
    VERSION: ClassVar[int] = 1

    run_id: str
    style: GraspStyle
    feature_names: list[str]
    features: np.ndarray = array_field("<f8", (-1,))
    # stage -> model id to use instead of the run's newest model of that stage (e.g. to replay a test)
    model_ids: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class PredictReply:
    """Absent models leave their fields None; ``combined`` = stage 1 + stage-2 correction."""

    SCHEMA: ClassVar[str] = "PredictReply"
    VERSION: ClassVar[int] = 1

    model_ids: dict[str, str]  # stage -> model id used
    stage1: np.ndarray | None = optional_array_field("<f8", (3,))
    stage1_std: np.ndarray | None = optional_array_field("<f8", (3,))
    correction: np.ndarray | None = optional_array_field("<f8", (3,))
    correction_std: np.ndarray | None = optional_array_field("<f8", (3,))
    combined: np.ndarray | None = optional_array_field("<f8", (3,))
    control: np.ndarray | None = optional_array_field("<f8", (3,))
    control_std: np.ndarray | None = optional_array_field("<f8", (3,))


@dataclass(frozen=True)
class EvaluateRequest:
    """``learner/evaluate``: k-fold cross-validation with repeats (the thesis: 3-fold x 500), or leaving one
    object out (``folds_by="object"``)."""

    SCHEMA: ClassVar[str] = "EvaluateRequest"
    VERSION: ClassVar[int] = 2

    run_id: str
    style: GraspStyle
    stage: Literal[ModelFamily, "two_stage"]  # a family, or stage-1 prediction + stage-2 correction
    folds: int = 3
    repeats: int = 500
    seed: int = 0
    selection: Selection = "thesis"
    k: int = 7
    threshold: float = 0.04
    sweep_thresholds: list[float] = field(default_factory=list)  # also sweep these thresholds
    # False: kernel hyper-parameters fitted once per axis on all the trials and held in every fold (fast,
    # the default); True: re-fitted in every fold (slow: keep folds x repeats small). See docs/learner.md.
    refit_per_fold: bool = False
    # "trials": folds x repeats seeded splits of the trials; "object": leave one object out, every trial of
    # one object held out per fold, one fold per object (folds and repeats are then not used: the reply
    # says folds = the number of objects, repeats = 1). See docs/learner.md, "Leaving one object out".
    folds_by: FoldsBy = "trials"


@dataclass(frozen=True)
class AxisError:
    SCHEMA: ClassVar[str] = "AxisError"
    VERSION: ClassVar[int] = 1

    axis: Literal["x", "y", "z"]
    mean_cm: float  # mean absolute error, cm
    std_cm: float


@dataclass(frozen=True)
class SweepPoint:
    SCHEMA: ClassVar[str] = "SweepPoint"
    VERSION: ClassVar[int] = 1

    threshold: float
    axes: list[AxisError]
    feature_counts: list[int]  # per axis x, y, z: features selected on all the evaluated trials


@dataclass(frozen=True)
class EvaluateReply:
    SCHEMA: ClassVar[str] = "EvaluateReply"
    VERSION: ClassVar[int] = 1

    n_trials: int
    folds: int
    repeats: int
    axes: list[AxisError]
    sweep: list[SweepPoint]
    seconds: float  # wall time the evaluation took
    feature_counts: list[int] = field(default_factory=list)  # per axis, selected on all the trials
    refit_per_fold: bool = False  # whether kernel hyper-parameters were re-fitted in every fold
    # cm, the mean absolute error of every fold of every repeat (repeats x folds rows, repeat-major; x, y,
    # z). Evaluations of the same trials with the same seed share their folds, so two families' rows pair
    # up for a paired test (docs/learner.md, "Comparing two families").
    fold_mean_cm: np.ndarray | None = optional_array_field("<f8", (-1, 3), doc="cm, per (repeat, fold)")
    # folds_by "object": the object each fold held out, in the order of fold_mean_cm's rows; else empty
    fold_objects: list[str] = field(default_factory=list)


def stage1_label(record: TrialRecord) -> np.ndarray | None:
    """The offset a stage-1 trial teaches stage 1 (m): the offset reached with, plus the correction where
    someone moved the hand (an operator's push); None unless the trial is a stage-1 one whose tactile
    verdict held.

    The one rule for a stage-1 label: the learner trains stage 1 on these (docs/learner.md, "Which trials
    train what") and the coordinator's analysis scores them against the caregiver's measured regions.
    """
    if record.stage != "stage1" or not record.tactile_success or record.condition.startswith(PROBE_PREFIX):
        return None  # a probe (region's bounding tries) teaches nothing: its pair's label reach does
    correction = np.zeros(3) if record.correction is None else np.asarray(record.correction, dtype=np.float64)
    return np.asarray(record.offset, dtype=np.float64) + correction
