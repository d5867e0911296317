"""k-fold cross-validation with repeats, the thesis' protocol (3-fold x 500, Tables 7.2, 7.3, 7.5, 7.6).

Each repeat shuffles the trials and splits them into ``folds`` nearly equal parts; every part is predicted
once by a model trained on the others, so every trial gets one prediction per repeat. The error is the
absolute difference per axis; the reported mean and standard deviation are taken over all
repeats x trials predictions, in centimetres.

What is re-fitted inside every fold (on that fold's training rows only, so nothing of the test rows leaks):
  * the RReliefF weights and the feature selection;
  * the input standardisation (means, standard deviations) and the target normalisation;
  * the GP posterior (Cholesky factor and weights of the training rows).
What is held across folds (fitted once per axis on all the evaluated trials, with optimiser restarts):
  * the kernel family (isotropic / ARD, when the learner's kernel setting is ``auto``);
  * the kernel hyper-parameters: signal variance, length scale(s) and noise variance. With standardised
    inputs and normalised targets these are unit-free, so they carry over between folds; an ARD length
    scale is held per feature name and a feature the full-data model did not select gets the geometric
    mean of the others.
Holding the hyper-parameters is what makes 4,500 fits a few seconds instead of half an hour (an L-BFGS fit
with restarts costs ~0.3 s; a fold with held hyper-parameters is one batched 27x27 Cholesky solve). It lets
the test rows inform three numbers per axis; ``refit_per_fold=True`` re-fits them in every fold (with the
same restarts) to measure what that costs — use it with few repeats.

Leaving one object out (``folds_by="object"``): one fold per object, holding out every trial of that
object, so each prediction is of an object the fold's models never saw — what a robot meets. The folds
are the objects in sorted order, deterministic, so there is one repeat and no seed. The same things are
re-fitted and held as above. For stage 2 the held-out object's stage-1 offset inputs stay as recorded:
stage 1 was trained at the fixed positions on the training objects, the held-out one among them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from graspling.services.learner.gpr import AxisGP, factorize, one_blas_thread, posterior
from graspling.services.learner.models import (
    AXES,
    KernelChoice,
    OffsetModel,
    SelectionRuleSpec,
    TrainingData,
    design_matrix,
    stage1_input,
    train_model,
)
from graspling.services.learner.relieff import THESIS_NEIGHBOURS, rrelieff_weights, selection_masks
from graspling.shared.messages.learner import FoldsBy
from graspling.shared.vocabulary import ModelFamily

Evaluation = Literal[ModelFamily, "two_stage"]
_FOLDS_PER_BATCH = 512  # GPs solved per numpy batch: bounds memory at large trial counts


@dataclass(frozen=True)
class CVOutcome:
    """Absolute errors of every prediction of a cross-validation, and the feature counts behind them."""

    errors: np.ndarray  # (repeats, n, 3) m
    feature_counts: tuple[int, int, int]  # features each axis selects on all the evaluated trials
    mean_fold_feature_counts: tuple[float, float, float]  # the same, averaged over the folds
    seconds: float
    fold_of: np.ndarray  # (repeats, n) the fold that predicted each trial in each repeat
    fold_objects: tuple[str, ...] = ()  # folds by object: the object each fold held out; else empty

    @property
    def mean_cm(self) -> np.ndarray:
        return np.asarray(self.errors.reshape(-1, 3).mean(axis=0) * 100.0)

    @property
    def std_cm(self) -> np.ndarray:
        return np.asarray(self.errors.reshape(-1, 3).std(axis=0) * 100.0)

    @property
    def fold_means_cm(self) -> np.ndarray:
        """(repeats * folds, 3) mean absolute error of every fold of every repeat, repeat-major, cm.

        Two evaluations with the same seed of the same trials have the same folds, so their fold means
        pair up: the paired test of two model families (Nadeau & Bengio's corrected resampled t-test)
        works on the differences of these.
        """
        folds = int(self.fold_of.max()) + 1
        one_hot = self.fold_of[:, :, None] == np.arange(folds)[None, None, :]  # (repeats, n, folds)
        sums = np.einsum("rnf,rna->rfa", one_hot, self.errors)
        return np.asarray((sums / one_hot.sum(axis=1)[:, :, None]).reshape(-1, 3) * 100.0)


def fold_assignments(n_rows: int, folds: int, repeats: int, seed: int) -> np.ndarray:
    """(repeats, n) fold number of every row in every repeat: a seeded shuffle split into near-equal parts."""
    rng = np.random.default_rng(seed)
    assignment = np.empty((repeats, n_rows), dtype=np.int64)
    base = np.repeat(np.arange(folds), [len(p) for p in np.array_split(np.arange(n_rows), folds)])
    for r in range(repeats):
        assignment[r, rng.permutation(n_rows)] = base
    return assignment


def object_folds(objects: Sequence[str]) -> tuple[np.ndarray, tuple[str, ...]]:
    """(1, n) fold number of every row when each object is held out in turn, and the objects in fold order.

    Fold ``i`` holds out every row of the ``i``-th object in sorted order: the same rows give the same folds.
    """
    names = tuple(sorted(set(objects)))
    fold_of = {name: index for index, name in enumerate(names)}
    return np.array([[fold_of[name] for name in objects]], dtype=np.int64).reshape(1, len(objects)), names


def _assignment(
    data: TrainingData, folds_by: FoldsBy, folds: int, repeats: int, seed: int
) -> tuple[np.ndarray, int, tuple[str, ...]]:
    """The fold of every row in every repeat, the number of folds, and (folds by object) the objects."""
    if folds_by == "object":
        assignment, objects = object_folds(data.objects)
        if len(objects) < 2:
            raise ValueError(f"leaving one object out needs at least 2 objects, got {len(objects)}")
        return assignment, len(objects), objects
    if not 2 <= folds <= len(data):
        raise ValueError(f"folds must be in 2..{len(data)} (the number of trials), got {folds}")
    return fold_assignments(len(data), folds, repeats, seed), folds, ()


@dataclass(frozen=True)
class _FoldPlan:
    """The folds of an evaluation and each fold's RReliefF weights (shared by a threshold sweep)."""

    assignment: np.ndarray  # (repeats, n)
    train_masks: np.ndarray  # (s, n) with s = repeats * folds
    repeat_of: np.ndarray  # (s,)
    fold_weights: np.ndarray  # (s, 3, relief columns)


def _plan(data: TrainingData, assignment: np.ndarray, folds: int, n_neighbors: int) -> _FoldPlan:
    train_masks = (assignment[:, None, :] != np.arange(folds)[None, :, None]).reshape(-1, len(data))
    repeat_of = np.repeat(np.arange(len(assignment)), folds)
    relief_columns, _ = data.relief_inputs()
    weights = rrelieff_weights(relief_columns, data.targets, n_neighbors, subsets=train_masks)
    return _FoldPlan(assignment, train_masks, repeat_of, weights)


def cross_validate(
    data: TrainingData,
    evaluation: Evaluation,
    selection: SelectionRuleSpec,
    folds: int = 3,
    repeats: int = 500,
    seed: int = 0,
    kernel: KernelChoice = "isotropic",
    restarts: int = 4,
    refit_per_fold: bool = False,
    n_neighbors: int = THESIS_NEIGHBOURS,
    folds_by: FoldsBy = "trials",
) -> CVOutcome:
    """Cross-validate one model family on its training data (see the module docstring).

    ``evaluation`` says what is compared: ``stage1`` predicted vs given offsets; ``stage2`` predicted vs
    given corrections; ``control`` the control group's offsets vs the final offsets; ``two_stage`` the
    stored stage-1 prediction + the predicted correction vs the final offsets (the proposed system of
    Tables 7.3 / 7.6). ``data`` must be the matching family's (stage2 data for ``two_stage``).
    ``folds_by="object"`` leaves one object out instead (``folds``, ``repeats`` and ``seed`` unused).
    """
    return threshold_sweep(
        data, evaluation, [selection], folds, repeats, seed, kernel, restarts, refit_per_fold, n_neighbors, folds_by
    )[0]


def threshold_sweep(
    data: TrainingData,
    evaluation: Evaluation,
    selections: Sequence[SelectionRuleSpec],
    folds: int = 3,
    repeats: int = 500,
    seed: int = 0,
    kernel: KernelChoice = "isotropic",
    restarts: int = 4,
    refit_per_fold: bool = False,
    n_neighbors: int = THESIS_NEIGHBOURS,
    folds_by: FoldsBy = "trials",
) -> list[CVOutcome]:
    """Cross-validate under several selection rules on the same folds (Figures 7.2 / 7.3 sweep thresholds).

    The folds and each fold's RReliefF weights are computed once and shared by every rule.
    """
    expected = "stage2" if evaluation in ("stage2", "two_stage") else evaluation
    if data.stage != expected:
        raise ValueError(f"{evaluation} evaluation needs {expected} data, got {data.stage}")
    assignment, folds, objects = _assignment(data, folds_by, folds, repeats, seed)
    with one_blas_thread():
        plan = _plan(data, assignment, folds, n_neighbors)
        outcomes = [
            _outcome(data, evaluation, plan, selection, kernel, restarts, seed, refit_per_fold, n_neighbors)
            for selection in selections
        ]
    return [replace(outcome, fold_objects=objects) for outcome in outcomes]


def _outcome(
    data: TrainingData,
    evaluation: Evaluation,
    plan: _FoldPlan,
    selection: SelectionRuleSpec,
    kernel: KernelChoice,
    restarts: int,
    seed: int,
    refit_per_fold: bool,
    n_neighbors: int,
) -> CVOutcome:
    """Every fold's predictions under one selection rule, and their errors."""
    started = time.perf_counter()
    full = train_model(data, "", "", selection, kernel, restarts, seed, n_neighbors)
    n_features = len(data.feature_names)
    masks = selection_masks(
        plan.fold_weights[:, :, :n_features], selection.rule, selection.k, selection.threshold
    )  # (s, 3, d)
    predictions = np.empty((len(plan.assignment), len(data), 3))
    for a in range(len(AXES)):
        if refit_per_fold:
            _predict_refit(data, plan, masks[:, a, :], a, full, predictions)
        else:
            _predict_held(data, plan, masks[:, a, :], a, full, predictions)
    if evaluation == "two_stage":
        assert data.stage1_offsets is not None
        errors = np.abs(data.final_offsets[None] - (data.stage1_offsets[None] + predictions))
    else:
        errors = np.abs(data.targets[None] - predictions)
    # one model axis and one mask row per axis: three of each
    count_x, count_y, count_z = (
        sum(1 for name in axis.inputs if not name.startswith("stage1-offset-")) for axis in full.axes
    )
    fold_x, fold_y, fold_z = (float(c) for c in masks.sum(axis=2).mean(axis=0))
    return CVOutcome(
        errors,
        (count_x, count_y, count_z),
        (fold_x, fold_y, fold_z),
        time.perf_counter() - started,
        plan.assignment,
    )


def _design(data: TrainingData, axis: int) -> np.ndarray:
    """All feature columns (and, for stage 2, the axis' stage-1 offset last): the folds mask them."""
    if data.stage == "stage2":
        assert data.stage1_offsets is not None
        return np.hstack([data.features, data.stage1_offsets[:, axis : axis + 1]])
    return data.features


def _held_length_scales(model: OffsetModel, axis: int, n_columns: int) -> np.ndarray:
    """The full-data model's length scales of an axis, one per design column (see the module docstring)."""
    axis_model = model.axes[axis]
    params = axis_model.gp.params
    if params.kind == "isotropic":
        return np.full(n_columns, params.length_scales[0])
    names = list(model.feature_names)
    if model.stage == "stage2":
        names.append(stage1_input(AXES[axis]))
    known = dict(zip(axis_model.inputs, params.length_scales, strict=True))
    fallback = math.exp(float(np.mean(np.log(params.length_scales)))) if known else 1.0
    return np.array([known.get(name, fallback) for name in names])


def _padded_rows(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of each mask's True entries, padded to one width with row 0, and the padding mask."""
    counts = masks.sum(axis=1)
    width = int(counts.max())
    order = np.argsort(~masks, axis=1, kind="stable")[:, :width]  # True rows first, in row order
    valid = np.arange(width)[None, :] < counts[:, None]
    return np.where(valid, order, 0), valid


def _predict_held(
    data: TrainingData,
    plan: _FoldPlan,
    feature_masks: np.ndarray,
    axis: int,
    full: OffsetModel,
    predictions: np.ndarray,
) -> None:
    """Every fold's predictions of one axis with the full-data hyper-parameters, in numpy batches.

    Each fold's GP sees only its selected columns, gathered (and padded to the widest selection, the
    padding masked out), so a fold costs a 27 x 7 problem, not 27 x 127.
    """
    design = _design(data, axis)
    n_features = len(data.feature_names)
    columns, column_valid = _padded_rows(feature_masks)  # (s, w) selected feature columns per fold
    if data.stage == "stage2":  # the stage-1 offset (the design's last column) is always an input
        columns = np.hstack([columns, np.full((len(columns), 1), n_features)])
        column_valid = np.hstack([column_valid, np.ones((len(columns), 1), bool)])
    params = full.axes[axis].gp.params
    scales = _held_length_scales(full, axis, design.shape[1])
    targets = data.targets[:, axis]
    for start in range(0, len(plan.train_masks), _FOLDS_PER_BATCH):
        batch = slice(start, start + _FOLDS_PER_BATCH)
        train_rows, train_valid = _padded_rows(plan.train_masks[batch])
        test_rows, test_valid = _padded_rows(~plan.train_masks[batch])
        fold_columns = columns[batch]
        size = len(train_rows)
        factor = factorize(
            design[train_rows[:, :, None], fold_columns[:, None, :]],
            targets[train_rows],
            scales[fold_columns],
            np.full(size, params.constant),
            np.full(size, params.noise),
            train_valid,
            column_valid[batch],
        )
        mean, _ = posterior(factor, design[test_rows[:, :, None], fold_columns[:, None, :]], with_std=False)
        fold_index, slot = np.nonzero(test_valid)
        predictions[plan.repeat_of[batch][fold_index], test_rows[fold_index, slot], axis] = mean[fold_index, slot]


def _predict_refit(
    data: TrainingData,
    plan: _FoldPlan,
    feature_masks: np.ndarray,
    axis: int,
    full: OffsetModel,
    predictions: np.ndarray,
) -> None:
    """Every fold's predictions of one axis with hyper-parameters re-fitted on the fold (slow, exact)."""
    kind = full.axes[axis].gp.params.kind
    targets = data.targets[:, axis]
    for s, train in enumerate(plan.train_masks):
        selected = np.flatnonzero(feature_masks[s])
        inputs, _ = design_matrix(data, selected, axis)
        gp = AxisGP.fit(inputs[train], targets[train], kind, full.restarts, full.seed + axis)
        mean, _ = gp.predict(inputs[~train])
        predictions[plan.repeat_of[s], np.flatnonzero(~train), axis] = mean
