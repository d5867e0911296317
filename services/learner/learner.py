"""The learner's logic: the four rpcs as plain methods over a TrialStore (no bus here).

``Learner.append`` / ``train`` / ``predict`` / ``evaluate`` take and return the messages of
``shared/messages/learner.py`` and raise :class:`LearnerError` (a structured error) for requests they
cannot serve. ``service.py`` only binds them to their keys.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from graspling.services.learner.crossval import threshold_sweep
from graspling.services.learner.errors import LearnerError
from graspling.services.learner.models import (
    AXES,
    KernelChoice,
    OffsetModel,
    SelectionRuleSpec,
    train_model,
    training_data,
)
from graspling.services.learner.relieff import SelectionRule
from graspling.services.learner.store import TrialStore
from graspling.shared import codec
from graspling.shared.errors import BAD_REQUEST, NOT_FOUND, NOT_READY
from graspling.shared.messages.learner import (
    AxisError,
    AxisSelection,
    EvaluateReply,
    EvaluateRequest,
    PredictReply,
    PredictRequest,
    SweepPoint,
    TrainReply,
    TrainRequest,
    TrialAck,
    TrialRecord,
)
from graspling.shared.vocabulary import MODEL_FAMILIES, ModelFamily

log = logging.getLogger("graspling.learner")

SELECTIONS: tuple[SelectionRule, ...] = ("top_k", "threshold", "thesis")


@dataclass(frozen=True)
class LearnerSettings:
    """How the learner fits; the service's Config fills it (see its field comments)."""

    kernel: KernelChoice = "isotropic"
    restarts: int = 4
    seed: int = 0
    n_neighbors: int = 10
    min_train_trials: int = 5
    max_repeats: int = 5000
    max_refit_fits: int = 300  # folds x repeats x sweep points allowed with refit_per_fold


class Learner:
    """Stores trials, trains the three model families, predicts with them and cross-validates them."""

    def __init__(self, store: TrialStore, settings: LearnerSettings | None = None) -> None:
        self.store = store
        self.settings = settings or LearnerSettings()
        self._models: dict[str, OffsetModel] = {}
        self._lock = threading.Lock()

    # ---------------------------------------------------------------------------------- trials

    def append(self, record: TrialRecord) -> TrialAck:
        """Validate and commit one trial; the ack is returned only after the commit."""
        _validate(record)
        if not record.run_id:
            raise LearnerError(BAD_REQUEST, "run_id is empty", "run_id")
        if not record.trial_key:
            raise LearnerError(BAD_REQUEST, "trial_key is empty", "trial_key")
        _check_names(record.feature_names, len(record.features))
        if record.stage == "stage2":
            for name in ("stage1_prediction", "correction"):
                if getattr(record, name) is None:
                    raise LearnerError(BAD_REQUEST, f"a stage-2 trial needs its {name}", name)
        known = self.store.feature_names(record.run_id, record.style)
        if known is not None and known != list(record.feature_names):
            raise LearnerError(
                BAD_REQUEST,
                f"run {record.run_id!r} stores {record.style} trials with {len(known)} other "
                f"feature names ({_name_difference(known, record.feature_names)})",
                "feature_names",
            )
        trial_id, duplicate = self.store.append(record)
        return TrialAck(trial_id=trial_id, duplicate=duplicate)

    # ---------------------------------------------------------------------------------- train

    def train(self, request: TrainRequest) -> TrainReply:
        """Fit one model family for a run and style from its stored trials; store it; describe it."""
        _validate(request)
        stage = _model_stage(request.stage, "stage")
        selection = _selection(request.selection, request.k, request.threshold)
        data = training_data(stage, self.store.trials(request.run_id, request.style))
        self._require_rows(len(data), stage, request.run_id, request.style)
        model = train_model(
            data,
            request.run_id,
            request.style,
            selection,
            self.settings.kernel,
            self.settings.restarts,
            self.settings.seed,
            self.settings.n_neighbors,
        )
        model_id = model.model_id
        self.store.save_model(model_id, request.run_id, request.style, stage, model.n_trials, model.to_json())
        with self._lock:
            self._models[model_id] = model
        log.info("trained %s on %d trials", model_id, model.n_trials)
        return TrainReply(
            model_id=model_id,
            style=request.style,
            stage=stage,
            n_trials=model.n_trials,
            axes=[
                AxisSelection(axis=a.axis, features=list(a.inputs), weights=[float(w) for w in a.relevance])
                for a in model.axes
            ],
        )

    # -------------------------------------------------------------------------------- predict

    def predict(self, request: PredictRequest) -> PredictReply:
        """Offsets from every available model for a style; stage 2 needs stage 1 (it takes its output)."""
        _validate(request)
        _check_names(request.feature_names, len(request.features))
        unknown = set(request.model_ids) - set(MODEL_FAMILIES)
        if unknown:
            raise LearnerError(
                BAD_REQUEST,
                f"model_ids has unknown stages {sorted(unknown)}; use {', '.join(MODEL_FAMILIES)}",
                "model_ids",
            )
        models = {stage: self._model_for(request, stage) for stage in MODEL_FAMILIES}
        available = {stage: model for stage, model in models.items() if model is not None}
        if not available:
            raise LearnerError(
                NOT_READY,
                f"no model is trained for run {request.run_id!r}, style {request.style}; call learner/train first",
            )
        values = {stage: _reorder(request, model) for stage, model in available.items()}
        fields: dict[str, np.ndarray | None] = {}
        if "stage1" in available:
            fields["stage1"], fields["stage1_std"] = available["stage1"].predict(values["stage1"])
            if "stage2" in available:
                correction, correction_std = available["stage2"].predict(values["stage2"], fields["stage1"])
                fields["correction"], fields["correction_std"] = correction, correction_std
                fields["combined"] = fields["stage1"] + correction
        if "control" in available:
            fields["control"], fields["control_std"] = available["control"].predict(values["control"])
        return PredictReply(model_ids={stage: model.model_id for stage, model in available.items()}, **fields)

    def _model_for(self, request: PredictRequest, stage: ModelFamily) -> OffsetModel | None:
        wanted = request.model_ids.get(stage)
        field = f"model_ids.{stage}"
        if wanted is None:
            wanted = self.store.latest_model_id(request.run_id, request.style, stage)
            if wanted is None:
                return None
        model = self.model(wanted)
        if model is None:
            raise LearnerError(NOT_FOUND, f"no model {wanted!r} is stored", field)
        if model.stage != stage or model.style != request.style:
            raise LearnerError(
                BAD_REQUEST,
                f"model {wanted!r} is a {model.style} {model.stage} model, not {request.style} {stage}",
                field,
            )
        return model

    def model(self, model_id: str) -> OffsetModel | None:
        """A model by id: from memory, else rebuilt from its stored JSON (then kept in memory)."""
        with self._lock:
            model = self._models.get(model_id)
        if model is not None:
            return model
        stored = self.store.model(model_id)
        if stored is None:
            return None
        model = OffsetModel.from_json(stored.spec_json)
        with self._lock:
            self._models[model_id] = model
        return model

    # ------------------------------------------------------------------------------- evaluate

    def evaluate(self, request: EvaluateRequest) -> EvaluateReply:
        """Cross-validation of a model family — k-fold x repeats, or leaving one object out — and
        optionally a threshold sweep on the same folds."""
        _validate(request)
        started = time.perf_counter()
        if request.stage not in ("stage1", "stage2", "control", "two_stage"):
            raise LearnerError(BAD_REQUEST, f"unknown stage {request.stage!r}", "stage")
        if request.folds_by not in ("trials", "object"):
            raise LearnerError(BAD_REQUEST, f"unknown folds_by {request.folds_by!r}; use trials or object", "folds_by")
        family: ModelFamily = "stage2" if request.stage == "two_stage" else request.stage
        selection = _selection(request.selection, request.k, request.threshold)
        data = training_data(family, self.store.trials(request.run_id, request.style))
        if request.folds_by == "trials":
            folds, repeats = self._check_trial_folds(request, len(data), family)
        else:
            self._require_rows(len(data), family, request.run_id, request.style)
            folds, repeats = self._check_object_folds(data.objects), 1
        for i, value in enumerate(request.sweep_thresholds):
            if not math.isfinite(value):
                raise LearnerError(BAD_REQUEST, "threshold is not finite", f"sweep_thresholds[{i}]")
        selections = [selection] + [SelectionRuleSpec("threshold", request.k, t) for t in request.sweep_thresholds]
        if request.refit_per_fold:
            fits = folds * repeats * len(selections)
            if fits > self.settings.max_refit_fits:
                raise LearnerError(
                    BAD_REQUEST,
                    f"refit_per_fold with {fits} fold fits per axis exceeds "
                    f"{self.settings.max_refit_fits}; lower repeats",
                    "repeats",
                )
        outcomes = threshold_sweep(
            data,
            request.stage,
            selections,
            request.folds,
            request.repeats,
            request.seed,
            self.settings.kernel,
            self.settings.restarts,
            request.refit_per_fold,
            self.settings.n_neighbors,
            request.folds_by,
        )
        main = outcomes[0]
        sweep = [
            SweepPoint(
                threshold=float(t),
                axes=_axis_errors(o.mean_cm, o.std_cm),
                feature_counts=[int(c) for c in o.feature_counts],
            )
            for t, o in zip(request.sweep_thresholds, outcomes[1:], strict=True)
        ]
        return EvaluateReply(
            n_trials=len(data),
            folds=folds,
            repeats=repeats,
            axes=_axis_errors(main.mean_cm, main.std_cm),
            sweep=sweep,
            seconds=time.perf_counter() - started,
            feature_counts=[int(c) for c in main.feature_counts],
            refit_per_fold=request.refit_per_fold,
            fold_mean_cm=main.fold_means_cm,
            fold_objects=list(main.fold_objects),
        )

    def _check_trial_folds(self, request: EvaluateRequest, rows: int, family: ModelFamily) -> tuple[int, int]:
        """The folds and repeats of a k-fold evaluation; bad_request / not_ready for ones it cannot run."""
        if request.folds < 2:
            raise LearnerError(BAD_REQUEST, f"folds must be at least 2, got {request.folds}", "folds")
        if request.repeats < 1 or request.repeats > self.settings.max_repeats:
            raise LearnerError(
                BAD_REQUEST, f"repeats must be in 1..{self.settings.max_repeats}, got {request.repeats}", "repeats"
            )
        self._require_rows(rows, family, request.run_id, request.style)
        if request.folds > rows:
            raise LearnerError(
                BAD_REQUEST, f"folds ({request.folds}) is larger than the {rows} usable {family} trials", "folds"
            )
        # Every training part must be large enough to train on, as a model would be.
        smallest_train = rows - math.ceil(rows / request.folds)
        if smallest_train < self.settings.min_train_trials:
            raise LearnerError(
                BAD_REQUEST,
                f"with {request.folds} folds a training part holds "
                f"{smallest_train} of {rows} trials; at least "
                f"{self.settings.min_train_trials} are needed",
                "folds",
            )
        return request.folds, request.repeats

    def _check_object_folds(self, objects: Sequence[str]) -> int:
        """The folds of leaving one object out (one per object); bad_request when there are fewer than two
        objects or holding one out leaves fewer than ``min_train_trials`` to train on."""
        counts = Counter(objects)
        if len(counts) < 2:
            raise LearnerError(
                BAD_REQUEST, f"leaving one object out needs trials of at least 2 objects, got {len(counts)}", "folds_by"
            )
        held, largest = max((count, name) for name, count in counts.items())
        if len(objects) - held < self.settings.min_train_trials:
            raise LearnerError(
                BAD_REQUEST,
                f"holding out {largest!r} leaves {len(objects) - held} of {len(objects)} trials; at least "
                f"{self.settings.min_train_trials} are needed",
                "folds_by",
            )
        return len(counts)

    def _require_rows(self, rows: int, stage: ModelFamily, run_id: str, style: str) -> None:
        if rows < self.settings.min_train_trials:
            source = "stage-1" if stage == "stage1" else "stage-2"
            raise LearnerError(
                NOT_READY,
                f"{stage} needs at least {self.settings.min_train_trials} "
                f"successful {source} {style} trials of run {run_id!r}; it has {rows}",
            )


# ------------------------------------------------------------------------------------- helpers


def _validate(message: object) -> None:
    """The codec's checks (shapes, NaN) for messages that did not come through the decoder."""
    try:
        codec.validate(message)
    except codec.DecodeError as error:
        raise LearnerError(BAD_REQUEST, error.reason, _strip_root(error.field)) from None


def _strip_root(field: str | None) -> str | None:
    return field[2:] if field is not None and field.startswith("$.") else field


def _check_names(names: Sequence[str], n_values: int) -> None:
    if len(names) != n_values:
        raise LearnerError(BAD_REQUEST, f"{len(names)} feature names for {n_values} feature values", "features")
    if len(set(names)) != len(names):
        repeated = sorted({n for n in names if list(names).count(n) > 1})
        raise LearnerError(BAD_REQUEST, f"feature names repeat: {repeated[:5]}", "feature_names")


def _name_difference(expected: Sequence[str], given: Sequence[str]) -> str:
    missing = [n for n in expected if n not in set(given)]
    extra = [n for n in given if n not in set(expected)]
    if not missing and not extra:
        return "same names in another order"
    return f"missing {missing[:5]}, unknown {extra[:5]}"


def _reorder(request: PredictRequest, model: OffsetModel) -> np.ndarray:
    """The request's values in the order of the model's feature names; bad_request if the names differ."""
    if list(request.feature_names) == list(model.feature_names):
        return np.asarray(request.features, dtype=np.float64)
    if len(request.feature_names) != len(model.feature_names) or set(request.feature_names) != set(model.feature_names):
        raise LearnerError(
            BAD_REQUEST,
            f"model {model.model_id} takes {len(model.feature_names)} "
            f"features; {_name_difference(model.feature_names, request.feature_names)}",
            "feature_names",
        )
    position = {name: i for i, name in enumerate(request.feature_names)}
    return np.asarray(request.features, dtype=np.float64)[[position[n] for n in model.feature_names]]


def _model_stage(stage: str, field: str) -> ModelFamily:
    if stage not in MODEL_FAMILIES:
        raise LearnerError(BAD_REQUEST, f"unknown stage {stage!r}; use {', '.join(MODEL_FAMILIES)}", field)
    return stage


def _selection(rule: str, k: int, threshold: float) -> SelectionRuleSpec:
    if rule not in SELECTIONS:
        raise LearnerError(BAD_REQUEST, f"unknown selection {rule!r}; use {', '.join(SELECTIONS)}", "selection")
    if rule in ("top_k", "thesis") and k < 1:
        raise LearnerError(BAD_REQUEST, f"k must be at least 1, got {k}", "k")
    return SelectionRuleSpec(rule, k, threshold)


def _axis_errors(mean_cm: np.ndarray, std_cm: np.ndarray) -> list[AxisError]:
    return [
        AxisError(axis=axis, mean_cm=float(m), std_cm=float(s))
        for axis, m, s in zip(AXES, mean_cm, std_cm, strict=True)
    ]
