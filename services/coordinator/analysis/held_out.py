"""metrics.json's figures of what a new object costs: the cross-validation that leaves one object out
(``loo_cv_cm``) and how far the stage-1 labels sit from the success regions the caregiver measured
(``stage1_label_error_cm``).

Pure functions of the learner's replies, the journaled records and the caregiver's knowledge: no bus.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from graspling.services.coordinator.analysis.statistics import paired_cv_difference
from graspling.services.coordinator.experiment.plan import AXES
from graspling.shared.caregiver_knowledge import Knowledge
from graspling.shared.messages import EvaluateReply, TrialRecord
from graspling.shared.messages.learner import stage1_label
from graspling.shared.vocabulary import LABEL_PREFIX, PROBE_PREFIX

LOO_FAMILIES = ("stage1", "two_stage", "control")  # the evaluations' names are loo_<family>


def strategy_conditions(strategy: str) -> tuple[str, str, str]:
    """The conditions of a stage-1 strategy's attempts: its tries (``explore-``; ``probe-`` for an explorer
    whose label is an estimate) and the reach at such an estimate (``label-``)."""
    return f"explore-{strategy}", f"{PROBE_PREFIX}{strategy}", f"{LABEL_PREFIX}{strategy}"


def _object_means(reply: EvaluateReply | None) -> dict[str, Any] | None:
    """Each held-out object's mean absolute error per axis (cm), and their mean: every object counts once."""
    if reply is None or reply.fold_mean_cm is None or len(reply.fold_objects) != len(reply.fold_mean_cm):
        return None
    rows = np.asarray(reply.fold_mean_cm)
    return {
        "mean": {axis: float(rows[:, i].mean()) for i, axis in enumerate(AXES)},
        "per_object": {
            name: {axis: float(row[i]) for i, axis in enumerate(AXES)}
            for name, row in zip(reply.fold_objects, rows, strict=True)
        },
    }


def loo_cv(evaluations: Mapping[str, EvaluateReply | None]) -> dict[str, Any] | None:
    """``loo_cv_cm``: the errors of leaving one object out, and two-stage minus control over the objects.

    ``{family: {x, y, z} | None}`` for stage1, two_stage and control — the mean over the held-out objects
    of each object's mean absolute error (cm), so an object counts once however many trials it has;
    ``per_object``: ``{family: {object: {x, y, z}} | None}``; ``difference``: two-stage minus control per
    axis, ``{"mean", "ci95": [lo, hi], "p"}`` in cm, paired over the held-out objects with the corrected
    resampled t-test of :func:`paired_cv_difference` (the objects' training parts overlap as k-fold's do),
    None unless both held out the same objects. None when no evaluation left an object out (a run from
    before, or every one refused).
    """
    replies = {family: evaluations.get(f"loo_{family}") for family in LOO_FAMILIES}
    summaries = {family: _object_means(reply) for family, reply in replies.items()}
    if not any(summaries.values()):
        return None
    return {
        **{family: None if summary is None else summary["mean"] for family, summary in summaries.items()},
        "per_object": {family: None if s is None else s["per_object"] for family, s in summaries.items()},
        "difference": paired_cv_difference(replies["two_stage"], replies["control"]),
    }


def stage1_label_error(
    records: Sequence[TrialRecord], style: str, strategies: Sequence[str], knowledge: Knowledge | None
) -> dict[str, Any] | None:
    """``stage1_label_error_cm``: per stage-1 strategy, how far its labels sit from the measured centre.

    A label is :func:`stage1_label` of one of a strategy's stage-1 records (:func:`strategy_conditions`): a
    try or a label reach whose tactile verdict held, its offset plus the operator's push where there was
    one — what stage 1 learns (a probe is none). Its truth is the centre of the success region the
    caregiver's scan measured for that object at that fixed position, in the label's frame
    (:meth:`Knowledge.label_centre`). Per strategy ``{x, y, z}`` the mean absolute distance (cm), ``mean``
    the mean of the three, ``n_labels`` and ``n_without_centre`` (labels of an object or position the
    knowledge has no perceived centre for; left out of the means, which are None when no label was
    scored). None without knowledge.
    """
    if knowledge is None:
        return None
    out: dict[str, Any] = {}
    for strategy in strategies:
        conditions = strategy_conditions(strategy)
        rows = [r for r in records if r.style == style and r.condition in conditions]
        distances, missing, labels = [], 0, 0
        for record in rows:
            label = stage1_label(record)
            if label is None:
                continue
            labels += 1
            centre = knowledge.label_centre(style, record.object, float(record.pose[0]), float(record.pose[1]))
            if centre is None:
                missing += 1
                continue
            distances.append(np.abs(label - centre) * 100)
        mean = np.mean(distances, axis=0) if distances else None
        out[strategy] = {
            **{axis: None if mean is None else float(mean[i]) for i, axis in enumerate(AXES)},
            "mean": None if mean is None else float(mean.mean()),
            "n_labels": labels,
            "n_without_centre": missing,
        }
    return out
