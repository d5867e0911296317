"""Leaving one object out: every trial of one object held out per fold, on toy sets with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.learner.crossval import cross_validate, object_folds
from graspling.services.learner.errors import LearnerError
from graspling.services.learner.gpr import AxisGP
from graspling.services.learner.learner import Learner, LearnerSettings
from graspling.services.learner.models import (
    SelectionRuleSpec,
    design_matrix,
    select_per_axis,
    train_model,
    training_data,
)
from graspling.services.learner.relieff import rrelieff_weights
from graspling.services.learner.store import TrialStore
from graspling.shared import codec
from graspling.shared.messages.learner import EvaluateRequest, TrialRecord

NAMES = ["size", "noise_a", "noise_b"]


def _record(index: int, obj: str, features, label, stage: str = "stage1") -> TrialRecord:
    """A held trial of ``obj``; stage 1 takes ``label`` as its offset, stage 2 as offset 0 + correction."""
    label = np.asarray(label, dtype=float)
    stage2 = stage == "stage2"
    return TrialRecord(
        run_id="toy",
        trial_key=f"{obj}/{index:03d}",
        stage=stage,
        condition="toy",
        style="side",
        object=obj,
        object_set="training",
        feature_names=list(NAMES),
        tactile_success=True,
        true_success=True,
        pose=np.zeros(3),
        features=np.asarray(features, dtype=float),
        offset=np.zeros(3) if stage2 else label,
        stage1_prediction=np.zeros(3) if stage2 else None,
        correction=label if stage2 else None,
    )


def _line_of_objects(sizes, outlier=None, per_object=4, seed=0, stage="stage1"):
    """Objects whose label is 1 cm per unit of their size (all axes), a few trials each with small noise;
    ``outlier`` names an object whose labels sit 5 cm off the line."""
    rng = np.random.default_rng(seed)
    records = []
    for number, size in enumerate(sizes):
        obj = f"object-{number}"
        for _trial in range(per_object):
            label = np.full(3, 0.01 * size) + rng.normal(0, 0.0005, 3) + (0.05 if obj == outlier else 0.0)
            features = [size + rng.normal(0, 0.01), rng.normal(), rng.normal()]
            records.append(_record(len(records), obj, features, label, stage))
    return list(enumerate(records, start=1))


def test_object_folds_hold_out_every_row_of_one_object_in_sorted_order():
    assignment, objects = object_folds(["b", "a", "c", "a", "b"])
    assert objects == ("a", "b", "c")
    assert assignment.tolist() == [[1, 0, 2, 0, 1]]


def test_without_a_feature_each_held_out_object_is_predicted_by_the_other_objects_mean():
    data = training_data("stage1", _line_of_objects([1, 2, 3, 5], per_object=3))
    nothing = SelectionRuleSpec("threshold", 7, 5.0)  # above every weight: no input, the GP predicts the mean
    outcome = cross_validate(data, "stage1", nothing, restarts=0, folds_by="object")
    objects = np.array(data.objects)
    expected = np.empty((len(data), 3))
    for obj in set(data.objects):
        held = objects == obj
        expected[held] = np.abs(data.targets[held] - data.targets[~held].mean(axis=0))
    np.testing.assert_allclose(outcome.errors[0], expected, rtol=1e-6, atol=1e-12)
    assert outcome.fold_objects == ("object-0", "object-1", "object-2", "object-3")
    by_object = [expected[objects == obj].mean(axis=0) * 100 for obj in outcome.fold_objects]
    np.testing.assert_allclose(outcome.fold_means_cm, np.array(by_object), rtol=1e-6)


@pytest.mark.parametrize("stage", ["stage1", "stage2"])
def test_each_fold_is_a_direct_fit_on_the_other_objects(stage):
    data = training_data(stage, _line_of_objects([1, 2, 3, 4, 5, 6], stage=stage))
    selection = SelectionRuleSpec("top_k", 1)
    outcome = cross_validate(data, stage, selection, restarts=0, seed=2, folds_by="object")
    held = train_model(data, "", "", selection, restarts=0, seed=2)
    relief_columns, _ = data.relief_inputs()
    predictions = np.empty((len(data), 3))
    for obj in outcome.fold_objects:
        test = np.array(data.objects) == obj
        weights = rrelieff_weights(relief_columns[~test], data.targets[~test])
        chosen = select_per_axis(weights, len(NAMES), selection)
        for axis in range(3):
            inputs, _ = design_matrix(data, chosen[axis], axis)
            gp = AxisGP(held.axes[axis].gp.params, inputs[~test], data.targets[~test, axis])
            predictions[test, axis] = gp.predict(inputs[test])[0]
    np.testing.assert_allclose(outcome.errors[0], np.abs(data.targets - predictions), rtol=1e-7, atol=1e-12)
    # the label follows the size, so an unseen object between the others is predicted well
    inner = [i for i, obj in enumerate(outcome.fold_objects) if obj not in ("object-0", "object-5")]
    assert outcome.fold_means_cm[inner].max() < 0.5


def test_an_outlier_object_shows_a_large_error_in_its_own_fold():
    data = training_data("stage1", _line_of_objects([1, 2, 3, 4, 5, 6, 7, 8], outlier="object-4"))
    selection = SelectionRuleSpec("top_k", 1)
    outcome = cross_validate(data, "stage1", selection, restarts=0, folds_by="object")
    means = dict(zip(outcome.fold_objects, outcome.fold_means_cm.mean(axis=1), strict=True))
    assert max(means, key=means.__getitem__) == "object-4"
    assert 4.0 < means["object-4"] < 6.0  # 5 cm off the line the others draw
    # k-fold CV trains on the outlier's other trials, so it hides what a new object of its kind costs
    k_fold = cross_validate(data, "stage1", selection, folds=3, repeats=5, restarts=0)
    assert k_fold.errors[:, np.array(data.objects) == "object-4"].mean() * 100 < 0.5


def test_trial_folds_see_the_held_out_object_and_object_folds_do_not():
    # each object's label is its own (not a function of its size), and a feature names the object:
    # k-fold CV predicts an object it has trials of; leaving the object out, it cannot
    rng = np.random.default_rng(3)
    records = []
    for number in range(6):
        own = rng.uniform(-0.03, 0.03, 3)
        for _trial in range(5):
            features = [float(number), rng.normal(), rng.normal()]
            records.append(_record(len(records), f"object-{number}", features, own + rng.normal(0, 0.0005, 3)))
    data = training_data("stage1", list(enumerate(records, start=1)))
    selection = SelectionRuleSpec("top_k", 1)
    trials = cross_validate(data, "stage1", selection, folds=3, repeats=5, restarts=1)
    objects = cross_validate(data, "stage1", selection, restarts=1, folds_by="object")
    assert objects.mean_cm.mean() > 3 * trials.mean_cm.mean()


@pytest.fixture
def toy_learner(tmp_path):
    store = TrialStore(tmp_path / "trials.db")
    learner = Learner(store, LearnerSettings(restarts=0))
    for _, record in _line_of_objects([1, 2, 3, 4, 5], stage="stage2"):
        learner.append(record)
    yield learner
    store.close()


def test_the_learner_answers_one_fold_per_object_and_two_stage_pairs_with_control(toy_learner):
    request = EvaluateRequest(run_id="toy", style="side", stage="two_stage", folds_by="object", repeats=500)
    two_stage = toy_learner.evaluate(request)
    control = toy_learner.evaluate(EvaluateRequest(run_id="toy", style="side", stage="control", folds_by="object"))
    for reply in (two_stage, control):
        assert (reply.n_trials, reply.folds, reply.repeats) == (20, 5, 1)
        assert reply.fold_objects == [f"object-{i}" for i in range(5)]
        assert reply.fold_mean_cm is not None and reply.fold_mean_cm.shape == (5, 3)
        # four trials per object: the mean over all predictions is the mean of the objects' means
        np.testing.assert_allclose([a.mean_cm for a in reply.axes], reply.fold_mean_cm.mean(axis=0))
    k_fold = toy_learner.evaluate(EvaluateRequest(run_id="toy", style="side", stage="control", repeats=2))
    assert (k_fold.folds, k_fold.repeats, k_fold.fold_objects) == (3, 2, [])


def test_leaving_one_object_out_refuses_too_few_objects_or_trials(toy_learner, tmp_path):
    single = Learner(TrialStore(tmp_path / "one.db"), LearnerSettings(restarts=0))
    for _, record in _line_of_objects([1], per_object=8):
        single.append(record)
    with pytest.raises(LearnerError) as caught:
        single.evaluate(EvaluateRequest(run_id="toy", style="side", stage="stage1", folds_by="object"))
    assert (caught.value.code, caught.value.field) == ("bad_request", "folds_by")
    single.store.close()
    strict = Learner(toy_learner.store, LearnerSettings(restarts=0, min_train_trials=17))
    with pytest.raises(LearnerError) as caught:  # holding out 4 of 20 leaves 16
        strict.evaluate(EvaluateRequest(run_id="toy", style="side", stage="control", folds_by="object"))
    assert caught.value.field == "folds_by" and "leaves 16 of 20" in caught.value.message


def test_an_evaluate_request_of_version_1_is_refused_and_folds_by_defaults_to_trials():
    request = EvaluateRequest(run_id="r", style="side", stage="stage1")
    plain = {**codec.to_builtins(request), "_schema": "EvaluateRequest"}
    del plain["folds_by"]
    decoded = codec.decode(codec.pack({**plain, "_v": 2}), EvaluateRequest)
    assert decoded.folds_by == "trials" and decoded.stage == "stage1"
    with pytest.raises(codec.DecodeError, match="EvaluateRequest@2"):
        codec.decode(codec.pack({**plain, "_v": 1}), EvaluateRequest)
