"""Do the labels depend on the object, or on where it stood? A one-way ANOVA over the objects and a
linear regression on the pose, per axis, over the stage-1 labels and the stage-2 final offsets.
"""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from graspling.services.coordinator.experiment.plan import AXES
from graspling.shared.messages import TrialRecord
from graspling.shared.messages.learner import stage1_label

OBJECT_EFFECT_ALPHA = 0.05  # an ANOVA p below this: the labels depend on the object
POSITION_EFFECT_ALPHA = 0.05  # a regression p below this: the labels depend on where the object stood


def _labels(records: Sequence[TrialRecord], style: str, run_id: str) -> dict[str, list[tuple[TrialRecord, np.ndarray]]]:
    """The two sets of labels the effect tests look at, each with the record it came from.

    ``stage1``: the stage-1 offsets that grasped (what stage 1 learns, an operator's push included where a
    person moved the hand); ``stage2_final``: offset + correction over the held stage-2 attempts (what
    two-stage and control predict in CV).
    """
    rows = [r for r in records if r.style == style and r.run_id == run_id and r.tactile_success]
    return {
        "stage1": [(r, label) for r in rows if (label := stage1_label(r)) is not None],  # the learner's rule
        "stage2_final": [
            (r, np.add(r.offset, r.correction)) for r in rows if r.stage == "stage2" and r.correction is not None
        ],
    }


def object_effect(records: Sequence[TrialRecord], style: str, run_id: str) -> dict[str, Any]:
    """Whether the labels depend on the object at all, per axis: a one-way ANOVA over the objects.

    Two sets of labels (:func:`_labels`): the stage-1 offsets that grasped and the stage-2 final offsets.
    Where the final offsets do not depend on the object, neither model has anything object-specific to
    learn, and a stage-1 prediction has nothing to pass on: their CV errors then differ by noise. Per
    axis ``{"p": F-test p-value, "eta2": the between-object share of the variance}``, both None when
    the labels do not vary at all; the whole set None with fewer than two objects or no repeat.
    """
    return {
        name: _anova_by_object([(record.object, label) for record, label in labels])
        for name, labels in _labels(records, style, run_id).items()
    }


def position_effect(records: Sequence[TrialRecord], style: str, run_id: str) -> dict[str, Any]:
    """Whether the labels depend on where the object stood, per axis: a linear regression on the pose.

    The same two sets of labels as :func:`object_effect`. Position is continuous, so instead of groups the
    label is regressed on the pose's x and y (least squares, with an intercept) and the regression is
    F-tested against the mean alone; the effect size is R², the share of the labels' variance the
    position explains (η²'s counterpart, so the two tables read alike). The random stage-2 poses span a
    plane: two predictors. Stage 1's two fixed positions span a line only, so its design has rank 1
    and the same test is exactly the two-group (pooled-variance) t-test of near against far position,
    F = t² — one test for both, fitted to as many predictors as the poses span. Linear is the right
    first question here: the poses lie within a few centimetres (docs/experiment.md, "Where the robot
    can work"), where a dependence on position is a slope before it is anything else. The object is not
    a covariate: every training object stands at both stage-1 positions, and the stage-2 poses are drawn
    regardless of the object, so the object's effect does not pass for the position's.

    Per axis ``{"p": F-test p-value, "r2": R²}``, both None when the labels do not vary at all; with
    ``n`` (labels tested), ``positions`` (distinct x, y) and ``predictors`` (1 or 2). Records whose pose
    or label is not finite are left out. The whole set is None — not testable — when the poses do not
    vary (a single position) or there are too few labels to leave a residual degree of freedom.
    """
    return {name: _regression_on_position(labels) for name, labels in _labels(records, style, run_id).items()}


# poses closer than this (m) are one position: placements repeat to the micrometre, not to the bit
POSITION_RESOLUTION_M = 1e-6


def _regression_on_position(labels: Sequence[tuple[TrialRecord, np.ndarray]]) -> dict[str, Any] | None:
    rows = [
        (np.asarray(record.pose, dtype=float)[:2], np.asarray(label, dtype=float) * 100)  # m, cm
        for record, label in labels
    ]
    rows = [(xy, label) for xy, label in rows if np.all(np.isfinite(xy)) and np.all(np.isfinite(label))]
    if not rows:
        return None
    positions = np.array([xy for xy, _label in rows])  # (n, 2)
    targets = np.array([label for _xy, label in rows])  # (n, 3)
    count = len(rows)
    centred = positions - positions.mean(axis=0)
    # how many directions the poses span (0 one position, 1 a line such as stage 1's two, 2 a plane):
    # a singular value of the centred poses is ~ their spread x sqrt(n)
    predictors = int(np.linalg.matrix_rank(centred, tol=POSITION_RESOLUTION_M * math.sqrt(count)))
    residual_dof = count - predictors - 1
    if predictors == 0 or residual_dof < 1:
        return None
    from scipy import stats

    design = np.column_stack([np.ones(count), centred])
    distinct = {tuple(np.round(xy / POSITION_RESOLUTION_M).astype(int)) for xy in positions}
    out: dict[str, Any] = {"n": count, "positions": len(distinct), "predictors": predictors}
    for index, axis in enumerate(AXES):
        target = targets[:, index]
        total = float(np.sum((target - target.mean()) ** 2))
        if total <= 1e-18:  # nothing varies: no effect to test
            out[axis] = {"p": None, "r2": None}
            continue
        # lstsq: a rank-deficient design (stage 1's line) still gives the least-squares fit
        coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
        residual = float(np.sum((target - design @ coefficients) ** 2))
        r2 = min(1.0, max(0.0, 1.0 - residual / total))
        if residual <= 1e-12 * total:  # the position explains the labels exactly: F infinite, p 0
            p = 0.0
        else:
            f = ((total - residual) / predictors) / (residual / residual_dof)
            p = float(stats.f.sf(f, predictors, residual_dof))
        out[axis] = {"p": p, "r2": r2}
    return out


def _anova_by_object(labels: Sequence[tuple[str | None, np.ndarray]]) -> dict[str, Any] | None:
    groups: dict[str | None, list[np.ndarray]] = defaultdict(list)
    for name, label in labels:
        groups[name].append(label)
    if len(groups) < 2 or len(labels) <= len(groups):
        return None
    from scipy import stats

    arrays = [np.array(group) * 100 for group in groups.values()]  # cm, (n_i, 3) each
    pooled = np.vstack(arrays)
    out: dict[str, Any] = {"objects": len(arrays), "n": len(pooled)}
    for index, axis in enumerate(AXES):
        total = float(np.sum((pooled[:, index] - pooled[:, index].mean()) ** 2))
        if total <= 1e-18:  # nothing varies: no effect to test
            out[axis] = {"p": None, "eta2": None}
            continue
        between = sum(len(a) * (a[:, index].mean() - pooled[:, index].mean()) ** 2 for a in arrays)
        with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # within-object spread 0: F is infinite, p 0 — an answer
            p = float(stats.f_oneway(*[a[:, index] for a in arrays]).pvalue)
        out[axis] = {"p": p if math.isfinite(p) else 0.0, "eta2": float(between / total)}
    return out
