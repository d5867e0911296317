"""Training the learner's model families and asking them for offsets, journaled like the attempts.

A training's reply is journaled as a step, so a resumed run takes it instead of training again.
"""

from __future__ import annotations

import numpy as np

from graspling.services.coordinator.experiment.attempts import learner_call
from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.trial import OffsetChoice
from graspling.shared.feature_schema import feature_names_of
from graspling.shared.messages import ObjectFeatures, PredictReply, PredictRequest, TrainReply, TrainRequest
from graspling.shared.vocabulary import GraspStyle, ModelFamily


def train(
    ctx: RunContext, style: GraspStyle, stage: ModelFamily, run_id: str | None = None, step: str | None = None
) -> TrainReply:
    """Train (or take the journaled result of training) one model family."""
    run_id = run_id or ctx.run_id
    name = step or f"{style}/train/{stage}"
    known = ctx.journal.step(name, TrainReply)
    if known is not None:
        return known
    reply = learner_call(ctx, lambda: ctx.learner.train(TrainRequest(run_id=run_id, style=style, stage=stage)))
    ctx.journal.set_step(name, reply)
    ctx.progress.note(f"{style}: trained {stage} on {reply.n_trials} trials ({reply.model_id})")
    return reply


def predict(
    ctx: RunContext, style: GraspStyle, features: ObjectFeatures, model_ids: dict[str, str], run_id: str | None = None
) -> PredictReply:
    """Every asked model's prediction for one perception."""
    request = PredictRequest(
        run_id=run_id or ctx.run_id,
        style=style,
        feature_names=list(feature_names_of(features.feature_set)),
        features=np.asarray(features.values, dtype=float),
        model_ids=dict(model_ids),
    )
    return learner_call(ctx, lambda: ctx.learner.predict(request))


def stage1_choice(
    ctx: RunContext, style: GraspStyle, features: ObjectFeatures, ids: dict[str, str], run_id: str | None = None
) -> OffsetChoice:
    """The stage-1 model's offsets for one perception (what stage 2 and the stage-1 tests reach with)."""
    prediction = predict(ctx, style, features, ids, run_id)
    if prediction.stage1 is None:
        raise RuntimeError("the learner returned no stage-1 prediction")
    return OffsetChoice(np.array(prediction.stage1), np.array(prediction.stage1), prediction)
