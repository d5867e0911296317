"""The evaluations of chapter 7, asked of the learner and journaled as steps: cross-validation of stage 1,
two-stage and control (Tables 7.2, 7.3, 7.5, 7.6), the relevancy-threshold sweep (Figures 7.2, 7.3), and
the same three families with one object left out per fold (``loo_*``: what a new object costs).
"""

from __future__ import annotations

from functools import partial
from typing import Literal

from graspling.services.coordinator.experiment.attempts import learner_call
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.lab import RpcError
from graspling.shared.messages import EvaluateReply, EvaluateRequest
from graspling.shared.vocabulary import GraspStyle

Family = Literal["stage1", "two_stage", "control"]
LOO_FAMILIES: tuple[Family, ...] = ("stage1", "two_stage", "control")  # evaluated leaving one object out


def evaluation_requests(ctx: RunContext, style: GraspStyle) -> dict[str, EvaluateRequest]:
    """The evaluations of a style, by name: three k-fold cross-validations on the run's seed, the sweep,
    and the three leaving one object out (``loo_<family>``; deterministic, one fold per training object)."""
    c = ctx.config

    def cross_validation(stage: Family) -> EvaluateRequest:
        return EvaluateRequest(
            run_id=ctx.run_id, style=style, stage=stage, folds=c.cv_folds, repeats=c.cv_repeats, seed=c.seed
        )

    def leave_one_object_out(stage: Family) -> EvaluateRequest:
        return EvaluateRequest(run_id=ctx.run_id, style=style, stage=stage, repeats=1, seed=c.seed, folds_by="object")

    return {
        "stage1": cross_validation("stage1"),
        "two_stage": cross_validation("two_stage"),
        "control": cross_validation("control"),
        "sweep": EvaluateRequest(
            run_id=ctx.run_id,
            style=style,
            stage="two_stage",
            folds=c.cv_folds,
            repeats=max(1, c.cv_repeats // 5),
            seed=c.seed,
            selection="threshold",
            sweep_thresholds=list(c.sweep_thresholds),
        ),
        **{f"loo_{family}": leave_one_object_out(family) for family in LOO_FAMILIES},
    }


def run_evaluations(ctx: RunContext, style: GraspStyle) -> dict[str, EvaluateReply | None]:
    """Cross-validation (Tables 7.2, 7.3, 7.5, 7.6) and the relevancy-threshold sweep (Figures 7.2, 7.3)."""
    results: dict[str, EvaluateReply | None] = {}
    for name, request in evaluation_requests(ctx, style).items():
        step = f"{style}/evaluate/{name}"
        known = ctx.journal.step(step, EvaluateReply)
        if known is not None:
            results[name] = known
            ctx.progress.evaluated(style, name, known)
            continue
        try:
            reply = learner_call(ctx, partial(ctx.learner.evaluate, request))
        except RpcError as error:  # too few trials for k folds, say: the report says so
            ctx.progress.note(f"{style}: evaluation {name} refused: {error}")
            results[name] = None
            continue
        ctx.journal.set_step(step, reply)
        results[name] = reply
        ctx.progress.evaluated(style, name, reply)
    return results
