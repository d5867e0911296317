"""The learner's four operations without a bus: flows and their structured errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspling.services.learner.errors import LearnerError
from graspling.services.learner.learner import Learner, LearnerSettings
from graspling.services.learner.store import TrialStore
from graspling.shared.messages.learner import EvaluateRequest, PredictRequest, TrainRequest


@pytest.fixture
def learner(tmp_path, world_trials):
    _, stage1, stage2, _ = world_trials
    store = TrialStore(tmp_path / "trials.db")
    learner = Learner(store, LearnerSettings(restarts=0))
    for record in stage1 + stage2:
        learner.append(record)
    yield learner
    store.close()


def predict_request(world_trials, **changes):
    _, _, stage2, _ = world_trials
    record = stage2[0]
    request = PredictRequest(
        run_id="run-a", style="side", feature_names=list(record.feature_names), features=record.features
    )
    return replace(request, **changes)


def error_of(call, *args) -> LearnerError:
    with pytest.raises(LearnerError) as caught:
        call(*args)
    return caught.value


def test_train_predict_evaluate(learner, world_trials):
    replies = {
        stage: learner.train(TrainRequest(run_id="run-a", style="side", stage=stage))
        for stage in ("stage1", "stage2", "control")
    }
    assert replies["stage1"].n_trials == 40
    assert [a.axis for a in replies["stage2"].axes] == ["x", "y", "z"]
    assert replies["stage2"].axes[0].features[-1] == "stage1-offset-x"
    assert len(replies["stage1"].axes[0].features) == len(replies["stage1"].axes[0].weights) == 7

    reply = learner.predict(predict_request(world_trials))
    assert reply.model_ids == {stage: r.model_id for stage, r in replies.items()}
    np.testing.assert_allclose(reply.combined, reply.stage1 + reply.correction)
    assert np.all(reply.stage1_std > 0) and np.all(reply.control_std > 0)

    # A fresh learner on the same store (a restart) predicts the same, from the stored JSON.
    again = Learner(learner.store, learner.settings).predict(predict_request(world_trials))
    for name in ("stage1", "correction", "combined", "control", "stage1_std"):
        assert np.array_equal(getattr(reply, name), getattr(again, name))

    # Names in another order are matched by name.
    request = predict_request(world_trials)
    order = np.random.default_rng(0).permutation(len(request.feature_names))
    shuffled = replace(
        request, feature_names=[request.feature_names[i] for i in order], features=request.features[order]
    )
    assert np.array_equal(learner.predict(shuffled).combined, reply.combined)

    evaluation = learner.evaluate(
        EvaluateRequest(run_id="run-a", style="side", stage="two_stage", repeats=20, sweep_thresholds=[0.0, 0.05])
    )
    assert evaluation.n_trials == 40 and len(evaluation.axes) == 3 and evaluation.feature_counts == [7] * 3
    assert all(0 < a.mean_cm < 5 for a in evaluation.axes)
    assert [p.threshold for p in evaluation.sweep] == [0.0, 0.05]
    assert sum(evaluation.sweep[0].feature_counts) > sum(evaluation.sweep[1].feature_counts)
    # every fold of every repeat has its mean error, which average (weighted by fold size) to the axes'
    assert evaluation.fold_mean_cm is not None and evaluation.fold_mean_cm.shape == (3 * 20, 3)
    sizes = np.tile([14, 13, 13], 20)[:, None]
    np.testing.assert_allclose(
        (evaluation.fold_mean_cm * sizes).sum(axis=0) / sizes.sum(), [a.mean_cm for a in evaluation.axes], rtol=1e-9
    )


def test_predict_with_only_stage1_and_with_a_chosen_model(learner, world_trials):
    first = learner.train(TrainRequest(run_id="run-a", style="side", stage="stage1", selection="top_k", k=3))
    second = learner.train(TrainRequest(run_id="run-a", style="side", stage="stage1"))
    reply = learner.predict(predict_request(world_trials))
    assert reply.model_ids == {"stage1": second.model_id} and reply.correction is None
    assert reply.combined is None and reply.control is None
    chosen = learner.predict(predict_request(world_trials, model_ids={"stage1": first.model_id}))
    assert chosen.model_ids == {"stage1": first.model_id}
    assert not np.array_equal(chosen.stage1, reply.stage1)


def test_structured_errors(learner, world_trials):
    _, stage1, _, _ = world_trials
    # predict before any training
    assert error_of(learner.predict, predict_request(world_trials)).code == "not_ready"
    learner.train(TrainRequest(run_id="run-a", style="side", stage="stage1"))
    request = predict_request(world_trials)

    error = error_of(learner.predict, replace(request, features=request.features[:-1]))
    assert (error.code, error.field) == ("bad_request", "features")
    renamed = replace(request, feature_names=["mystery", *request.feature_names[1:]])
    error = error_of(learner.predict, renamed)
    assert (error.code, error.field) == ("bad_request", "feature_names") and "mystery" in error.message
    fewer = replace(request, feature_names=request.feature_names[:-1], features=request.features[:-1])
    assert error_of(learner.predict, fewer).field == "feature_names"
    nan = request.features.copy()
    nan[3] = np.nan
    error = error_of(learner.predict, replace(request, features=nan))
    assert (error.code, error.field) == ("bad_request", "features")
    error = error_of(learner.predict, replace(request, model_ids={"stage1": "stage1-side-000000000000"}))
    assert (error.code, error.field) == ("not_found", "model_ids.stage1")
    error = error_of(learner.predict, replace(request, model_ids={"stage9": "x"}))
    assert (error.code, error.field) == ("bad_request", "model_ids")

    # training on too few trials, an unknown rule, a wrong stage
    error = error_of(learner.train, TrainRequest(run_id="run-empty", style="side", stage="stage1"))
    assert error.code == "not_ready" and "0" in error.message
    assert (
        error_of(learner.train, TrainRequest(run_id="run-a", style="side", stage="stage1", selection="best")).field
        == "selection"
    )
    assert error_of(learner.train, TrainRequest(run_id="run-a", style="side", stage="two_stage")).field == "stage"

    # evaluate: k larger than the data, too few folds, too many repeats, training parts too small
    evaluate = EvaluateRequest(run_id="run-a", style="side", stage="stage1", repeats=2)
    error = error_of(learner.evaluate, replace(evaluate, folds=41))
    assert (error.code, error.field) == ("bad_request", "folds") and "40" in error.message
    assert error_of(learner.evaluate, replace(evaluate, folds=1)).field == "folds"
    assert error_of(learner.evaluate, replace(evaluate, repeats=10**6)).field == "repeats"
    assert error_of(learner.evaluate, replace(evaluate, refit_per_fold=True, repeats=500)).field == "repeats"
    assert error_of(learner.evaluate, replace(evaluate, run_id="run-empty")).code == "not_ready"

    # appends: names and values disagree, repeated names, a stage-2 trial without its correction,
    # other names than the run's earlier trials
    record = replace(stage1[0], trial_key="new")
    assert error_of(learner.append, replace(record, features=record.features[:5])).field == "features"
    repeated = replace(record, feature_names=[record.feature_names[0]] * len(record.feature_names))
    assert error_of(learner.append, repeated).field == "feature_names"
    error = error_of(learner.append, replace(record, stage="stage2"))
    assert error.field in ("stage1_prediction", "correction")
    other = replace(record, feature_names=[f"other-{i}" for i in range(len(record.feature_names))])
    assert error_of(learner.append, other).field == "feature_names"
    assert error_of(learner.append, replace(record, trial_key="")).field == "trial_key"
    assert learner.store.trial_count("run-a") == 80  # none of them was stored


def test_an_append_is_idempotent(learner, world_trials):
    _, stage1, _, _ = world_trials
    ack = learner.append(stage1[3])
    assert ack.duplicate and ack.trial_id == 4


def test_the_order_trials_were_stored_in_changes_no_model_and_no_cross_validation(tmp_path, learner, world_trials):
    """Parallel robots store trials in whatever order they finish: the models and the CV follow the
    trials' keys, so the same trials give the same models and the same figures."""
    _, stage1, stage2, _ = world_trials
    store = TrialStore(tmp_path / "shuffled.db")
    shuffled = Learner(store, learner.settings)
    for i in np.random.default_rng(3).permutation(len(stage1) + len(stage2)):
        shuffled.append((stage1 + stage2)[i])
    try:
        for stage in ("stage1", "stage2", "control"):
            request = TrainRequest(run_id="run-a", style="side", stage=stage)
            ours, theirs = shuffled.train(request), learner.train(request)
            assert [(a.features, a.weights) for a in ours.axes] == [(a.features, a.weights) for a in theirs.axes]
        ours, theirs = shuffled.predict(predict_request(world_trials)), learner.predict(predict_request(world_trials))
        for name in ("stage1", "correction", "combined", "control", "stage1_std"):
            assert np.array_equal(getattr(ours, name), getattr(theirs, name))
        evaluate = EvaluateRequest(run_id="run-a", style="side", stage="two_stage", repeats=5)
        ours_cv, theirs_cv = shuffled.evaluate(evaluate), learner.evaluate(evaluate)
        assert [a.mean_cm for a in ours_cv.axes] == [a.mean_cm for a in theirs_cv.axes]
    finally:
        store.close()
