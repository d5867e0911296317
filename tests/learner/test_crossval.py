"""Cross-validation: the batched folds equal a plain loop over them, and the protocol's bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.learner.crossval import cross_validate, fold_assignments, threshold_sweep
from graspling.services.learner.gpr import AxisGP
from graspling.services.learner.models import (
    SelectionRuleSpec,
    design_matrix,
    select_per_axis,
    train_model,
    training_data,
)
from graspling.services.learner.relieff import rrelieff_weights


def test_fold_assignments_split_every_repeat_into_near_equal_parts():
    assignment = fold_assignments(40, 3, 7, seed=2)
    assert assignment.shape == (7, 40)
    for row in assignment:
        assert sorted(np.bincount(row).tolist()) == [13, 13, 14]
    assert not np.array_equal(assignment[0], assignment[1])
    assert np.array_equal(assignment, fold_assignments(40, 3, 7, seed=2))


@pytest.mark.parametrize("stage", ["stage1", "stage2"])
def test_batched_folds_equal_a_plain_loop_over_the_folds(numbered, stage):
    data = training_data(stage, numbered)
    selection = SelectionRuleSpec("top_k", 6)
    outcome = cross_validate(data, stage, selection, folds=3, repeats=2, seed=4, restarts=0)
    held = train_model(data, "", "", selection, restarts=0, seed=4)
    assignment = fold_assignments(len(data), 3, 2, seed=4)
    relief_columns, _ = data.relief_inputs()
    expected = np.empty((2, len(data), 3))
    for repeat in range(2):
        for fold in range(3):
            train = assignment[repeat] != fold
            weights = rrelieff_weights(relief_columns[train], data.targets[train])
            chosen = select_per_axis(weights, len(data.feature_names), selection)
            for axis in range(3):
                inputs, _ = design_matrix(data, chosen[axis], axis)
                gp = AxisGP(held.axes[axis].gp.params, inputs[train], data.targets[train, axis])
                expected[repeat, ~train, axis] = gp.predict(inputs[~train])[0]
    np.testing.assert_allclose(outcome.errors, np.abs(data.targets[None] - expected), rtol=1e-7, atol=1e-12)
    # the fold means, repeat-major, are each fold's own mean error (the rows a paired test pairs up)
    errors_cm = np.abs(data.targets[None] - expected) * 100
    by_fold = [errors_cm[r, assignment[r] == f].mean(axis=0) for r in range(2) for f in range(3)]
    np.testing.assert_allclose(outcome.fold_means_cm, np.array(by_fold), rtol=1e-7)


def test_two_stage_is_the_stage2_error_when_the_robot_reached_with_the_stage1_prediction(numbered):
    data = training_data("stage2", numbered)
    # the premise: offset (final - correction) is the stored stage-1 prediction
    np.testing.assert_allclose(data.final_offsets - data.targets, data.stage1_offsets, atol=1e-15)
    selection = SelectionRuleSpec("thesis")
    two_stage = cross_validate(data, "two_stage", selection, repeats=5, restarts=0)
    corrections = cross_validate(data, "stage2", selection, repeats=5, restarts=0)
    # offset == stage1_prediction in the synthetic stage 2, so both compare the same numbers
    np.testing.assert_allclose(two_stage.errors, corrections.errors, atol=1e-12)
    with pytest.raises(ValueError):
        cross_validate(training_data("control", numbered), "two_stage", selection, repeats=1)


def test_threshold_sweep_counts_features_and_survives_selecting_none(numbered):
    data = training_data("control", numbered)
    thresholds = [0.0, 0.05, 0.1, 5.0]
    outcomes = threshold_sweep(
        data, "control", [SelectionRuleSpec("threshold", 7, t) for t in thresholds], repeats=3, restarts=0
    )
    counts = [sum(o.feature_counts) for o in outcomes]
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1] == 0
    assert all(np.isfinite(o.errors).all() for o in outcomes)
    # with no feature a GP predicts the training mean: worse than with the relevant features
    assert outcomes[-1].mean_cm.mean() > outcomes[1].mean_cm.mean()


def test_refitting_in_every_fold_gives_errors_of_the_same_size(numbered):
    data = training_data("stage1", numbered)
    selection = SelectionRuleSpec("thesis")
    held = cross_validate(data, "stage1", selection, repeats=1, seed=3, restarts=0)
    refit = cross_validate(data, "stage1", selection, repeats=1, seed=3, restarts=0, refit_per_fold=True)
    assert not np.array_equal(held.errors, refit.errors)
    ratio = refit.mean_cm.mean() / held.mean_cm.mean()
    assert 0.5 < ratio < 2.0, (held.mean_cm, refit.mean_cm)
