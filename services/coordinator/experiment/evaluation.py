"""The evaluations of chapter 7, asked of the learner and journaled as steps: cross-validation of stage 1,
two-stage and control (Tables 7.2, 7.3, 7.5, 7.6) and the relevancy-threshold sweep (Figures 7.2, 7.3).
"""

from __future__ import annotations

from functools import partial
from typing import Literal

from graspling.services.coordinator.experiment.attempts import learner_call
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.lab import RpcError
from graspling.shared.messages import EvaluateReply, EvaluateRequest
from graspling.shared.vocabulary import GraspStyle


def evaluation_requests(ctx: RunContext, style: GraspStyle) -> dict[str, EvaluateRequest]:
    """The four evaluations of a style, by name: three cross-validations on the run's seed and the sweep."""
    c = ctx.config

    def cross_validation(stage: Literal["stage1", "two_stage", "control"]) -> EvaluateRequest:
        return EvaluateRequest(
            run_id=ctx.run_id, style=style, stage=stage, folds=c.cv_folds, repeats=c.cv_repeats, seed=c.seed
        )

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
