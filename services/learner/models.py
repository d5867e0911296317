"""The three model families of the thesis (§5.4, §6.6, §7.2.3), one GP per axis, stored as data.

* ``stage1``  — successful stage-1 trials; selected features → the offsets that grasped (§5.4.3): the
  offset tried, plus the operator's correction where a person moved the hand (§6.6.2).
* ``stage2``  — successful stage-2 trials; selected features + that axis' stage-1 prediction → the
  caregiver's correction (§5.4.4). The sum stage 1 + stage 2 is the offset the robot uses (§6.6.3).
* ``control`` — the thesis' control group: the same stage-2 trials, selected features only → the final
  offset (offset + correction), one GPR per axis without the stage-1 knowledge (§7.2.3).

Labels come from the tactile verdict (``tactile_success``), the only one a real robot has; the simulator's
ground truth (``true_success``) is stored for reports and never used here.

A model is plain data — feature names, the selection and its ReliefF weights, each axis' kernel
hyper-parameters and training rows — serialised as JSON (:meth:`OffsetModel.to_dict`). Its id is a hash of
that content, and a model rebuilt from its JSON predicts bitwise the same numbers.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from graspling.services.learner.errors import LearnerError
from graspling.services.learner.gpr import AxisGP, KernelKind, choose_kernel
from graspling.services.learner.relieff import (
    THESIS_NEIGHBOURS,
    SelectionRule,
    rrelieff_weights,
    selection_masks,
)
from graspling.shared.messages.learner import TrialRecord, stage1_label
from graspling.shared.vocabulary import ModelFamily

Axis = Literal["x", "y", "z"]
AXES: tuple[Axis, Axis, Axis] = ("x", "y", "z")
KernelChoice = Literal["isotropic", "ard", "auto"]
MODEL_FORMAT = 1  # version of the JSON layout below; bump on any change


def stage1_input(axis: str) -> str:
    """Name of the stage-2 input that carries the stage-1 prediction for ``axis`` (Table 7.1b)."""
    return f"stage1-offset-{axis}"


@dataclass(frozen=True)
class TrainingData:
    """The rows one model family trains on, in arrays: features, labels and (stage 2) stage-1 offsets."""

    stage: ModelFamily
    feature_names: tuple[str, ...]
    features: np.ndarray  # (n, d)
    targets: np.ndarray  # (n, 3) m, the label of each axis
    stage1_offsets: np.ndarray | None  # (n, 3) m, stage 2 only: what stage 1 predicted for the trial
    final_offsets: np.ndarray  # (n, 3) m, the offset that grasped: offset (+ correction in stage 2)
    trial_ids: tuple[int, ...]
    objects: tuple[str, ...]  # the object of each row: leave-one-object-out folds hold out each in turn

    def __len__(self) -> int:
        return len(self.trial_ids)

    def relief_inputs(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """The columns ReliefF ranks: the features, plus the three stage-1 offsets for stage 2."""
        if self.stage != "stage2":
            return self.features, self.feature_names
        assert self.stage1_offsets is not None
        names = self.feature_names + tuple(stage1_input(a) for a in AXES)
        return np.hstack([self.features, self.stage1_offsets]), names


def training_data(stage: ModelFamily, trials: Sequence[tuple[int, TrialRecord]]) -> TrainingData:
    """Select and shape the rows a model family trains on from stored (trial id, record) pairs.

    stage1 uses the stage-1 trials with a label (``stage1_label``: held, and not an explorer's probe);
    stage2 and control the successful stage-2 trials, in the order of their trial keys: not the order
    they were stored in, which parallel robots change from run to run, so the same trials give the same
    model and the same cross-validation folds.
    Raises LearnerError(bad_request) when the rows do not share one list of feature names.
    """
    source_stage = "stage1" if stage == "stage1" else "stage2"

    def trains(record: TrialRecord) -> bool:  # stage 1: the one label rule (a probe that held is no label)
        if source_stage == "stage1":
            return stage1_label(record) is not None
        return record.stage == "stage2" and record.tactile_success

    rows = sorted(((tid, r) for tid, r in trials if trains(r)), key=lambda row: row[1].trial_key)
    names: tuple[str, ...] = tuple(rows[0][1].feature_names) if rows else ()
    for tid, record in rows:
        if tuple(record.feature_names) != names:
            raise LearnerError(
                "bad_request", f"trial {tid} has other feature names than trial {rows[0][0]}", "feature_names"
            )
    n_features = len(names)
    features = np.array([r.features for _, r in rows], dtype=np.float64).reshape(len(rows), n_features)
    stage1_offsets = None
    if source_stage == "stage1":  # the one stage-1 label rule: an operator's push is part of the label
        final = np.array([stage1_label(r) for _, r in rows], dtype=np.float64).reshape(len(rows), 3)
        targets = final
    else:  # append refuses a stage-2 trial without its correction
        offsets = np.array([r.offset for _, r in rows], dtype=np.float64).reshape(len(rows), 3)
        corrections = np.array(
            [np.zeros(3) if r.correction is None else r.correction for _, r in rows], dtype=np.float64
        ).reshape(len(rows), 3)
        final = offsets + corrections
        stage1_offsets = np.array([r.stage1_prediction for _, r in rows], dtype=np.float64).reshape(-1, 3)
        targets = corrections if stage == "stage2" else final
    return TrainingData(
        stage,
        names,
        features,
        targets,
        stage1_offsets if stage == "stage2" else None,
        final,
        tuple(tid for tid, _ in rows),
        tuple(r.object for _, r in rows),
    )


@dataclass(frozen=True)
class SelectionRuleSpec:
    """How features are selected: the rule and its parameter (see relieff.selection_masks)."""

    rule: SelectionRule = "thesis"
    k: int = 7
    threshold: float = 0.04

    def to_dict(self) -> dict[str, Any]:
        return {"rule": self.rule, "k": self.k, "threshold": self.threshold}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SelectionRuleSpec:
        return cls(data["rule"], int(data["k"]), float(data["threshold"]))


@dataclass
class AxisModel:
    """One axis of a model: its input columns (by name), their ReliefF weights, its GP."""

    axis: Axis
    inputs: tuple[str, ...]  # selected features (best weight first), then stage1-offset-<axis> in stage 2
    relevance: tuple[float, ...]  # ReliefF weight of each input, same order
    gp: AxisGP
    kernel_choice: dict[str, float] = field(default_factory=dict)  # CV error (m) per kind when "auto"

    def to_dict(self) -> dict[str, Any]:
        return {
            "axis": self.axis,
            "inputs": list(self.inputs),
            "relevance": list(self.relevance),
            "gp": self.gp.to_dict(),
            "kernel_choice": dict(self.kernel_choice),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AxisModel:
        return cls(
            data["axis"],
            tuple(data["inputs"]),
            tuple(float(v) for v in data["relevance"]),
            AxisGP.from_dict(data["gp"]),
            {k: float(v) for k, v in data["kernel_choice"].items()},
        )


@dataclass
class OffsetModel:
    """A trained model family for one style: three AxisModels plus what they were trained from."""

    run_id: str
    style: str
    stage: ModelFamily
    feature_names: tuple[str, ...]  # the full feature list a prediction must supply
    selection: SelectionRuleSpec
    axes: list[AxisModel]
    relief_names: tuple[str, ...]  # columns ReliefF ranked
    relief_weights: np.ndarray  # (3, len(relief_names)) every ReliefF weight, for reports
    trial_ids: tuple[int, ...]
    kernel: KernelChoice = "isotropic"
    restarts: int = 4
    seed: int = 0
    _index: dict[str, int] | None = field(default=None, repr=False, compare=False)
    _id: str | None = field(default=None, repr=False, compare=False)

    @property
    def model_id(self) -> str:
        """``<stage>-<style>-<12 hex>``: a hash of the model's content, so equal models share an id."""
        if self._id is None:
            canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
            self._id = f"{self.stage}-{self.style}-{hashlib.sha256(canonical.encode()).hexdigest()[:12]}"
        return self._id

    @property
    def n_trials(self) -> int:
        return len(self.trial_ids)

    def _columns(self) -> dict[str, int]:
        if self._index is None:
            self._index = {name: i for i, name in enumerate(self.feature_names)}
        return self._index

    def predict(self, features: np.ndarray, stage1_offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (or corrections, for stage2) and their standard deviations, m, for one feature vector.

        ``features`` follows :attr:`feature_names`; stage-2 models also need the stage-1 prediction.
        """
        values = np.asarray(features, dtype=np.float64)
        if self.stage == "stage2" and stage1_offset is None:
            raise ValueError("a stage-2 model needs the stage-1 prediction")
        columns = self._columns()
        mean = np.empty(3)
        std = np.empty(3)
        for a, axis_model in enumerate(self.axes):
            row = []
            for name in axis_model.inputs:
                if name == stage1_input(axis_model.axis):
                    assert stage1_offset is not None  # only stage-2 models have this input; checked above
                    row.append(stage1_offset[a])
                else:
                    row.append(values[columns[name]])
            m, s = axis_model.gp.predict(np.array([row], dtype=np.float64).reshape(1, len(row)))
            mean[a], std[a] = m[0], s[0]
        return mean, std

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT,
            "run_id": self.run_id,
            "style": self.style,
            "stage": self.stage,
            "feature_names": list(self.feature_names),
            "selection": self.selection.to_dict(),
            "axes": [a.to_dict() for a in self.axes],
            "relief_names": list(self.relief_names),
            "relief_weights": self.relief_weights.tolist(),
            "trial_ids": list(self.trial_ids),
            "kernel": self.kernel,
            "restarts": self.restarts,
            "seed": self.seed,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OffsetModel:
        if data.get("format") != MODEL_FORMAT:
            raise ValueError(f"model format {data.get('format')} is not {MODEL_FORMAT}")
        return cls(
            data["run_id"],
            data["style"],
            data["stage"],
            tuple(data["feature_names"]),
            SelectionRuleSpec.from_dict(data["selection"]),
            [AxisModel.from_dict(a) for a in data["axes"]],
            tuple(data["relief_names"]),
            np.array(data["relief_weights"], dtype=np.float64),
            tuple(int(t) for t in data["trial_ids"]),
            data["kernel"],
            int(data["restarts"]),
            int(data["seed"]),
        )

    @classmethod
    def from_json(cls, text: str) -> OffsetModel:
        return cls.from_dict(json.loads(text))


def design_matrix(data: TrainingData, selected: np.ndarray, axis: int) -> tuple[np.ndarray, tuple[str, ...]]:
    """The GP inputs of one axis: the selected feature columns, then (stage 2) that axis' stage-1 offset."""
    columns = data.features[:, selected]
    names = tuple(data.feature_names[i] for i in selected)
    if data.stage == "stage2":
        assert data.stage1_offsets is not None
        columns = np.hstack([columns, data.stage1_offsets[:, axis : axis + 1]])
        names += (stage1_input(AXES[axis]),)
    return columns, names


def select_per_axis(weights: np.ndarray, n_features: int, selection: SelectionRuleSpec) -> list[np.ndarray]:
    """Indices of the features each axis keeps (best ReliefF weight first), from (3, >= d) weights.

    Only the first ``n_features`` columns compete: the stage-1 offsets of stage 2 are always an input.
    """
    feature_weights = weights[:, :n_features]
    masks = selection_masks(feature_weights, selection.rule, selection.k, selection.threshold)
    chosen = []
    for a in range(len(AXES)):
        indices = np.flatnonzero(masks[a])
        chosen.append(indices[np.argsort(-feature_weights[a, indices], kind="stable")])
    return chosen


def train_model(
    data: TrainingData,
    run_id: str,
    style: str,
    selection: SelectionRuleSpec,
    kernel: KernelChoice = "isotropic",
    restarts: int = 4,
    seed: int = 0,
    n_neighbors: int = THESIS_NEIGHBOURS,
) -> OffsetModel:
    """Rank the features by RReliefF, select them, and fit one GP per axis (see the module docstring)."""
    relief_columns, relief_names = data.relief_inputs()
    weights = rrelieff_weights(relief_columns, data.targets, n_neighbors)
    selected = select_per_axis(weights, len(data.feature_names), selection)
    axes = []
    for a, axis in enumerate(AXES):
        inputs, names = design_matrix(data, selected[a], a)
        relevance = tuple(float(weights[a, relief_names.index(name)]) for name in names)
        kind: KernelKind
        scores: dict[str, float] = {}
        if kernel == "auto":
            kind, scores = choose_kernel(inputs, data.targets[:, a], seed=seed + a)
        else:
            kind = kernel
        gp = AxisGP.fit(inputs, data.targets[:, a], kind, restarts, seed + a)
        axes.append(AxisModel(axis, names, relevance, gp, scores))
    return OffsetModel(
        run_id,
        style,
        data.stage,
        data.feature_names,
        selection,
        axes,
        relief_names,
        weights,
        data.trial_ids,
        kernel,
        restarts,
        seed,
    )
