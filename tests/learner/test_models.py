"""The three model families: what they train on, stored as data, and the proposed system vs control."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from graspling.services.learner.models import (
    OffsetModel,
    SelectionRuleSpec,
    stage1_input,
    train_model,
    training_data,
)

from .conftest import held_out


def test_stage1_trains_on_held_tries_and_pushed_labels_never_on_probes(numbered):
    trial_id, record = next((tid, r) for tid, r in numbered if r.stage == "stage1" and r.tactile_success)
    probe = replace(record, trial_key="probe/0", condition="probe-region", offset=np.full(3, 0.9))
    failed = replace(record, trial_key="failed/0", tactile_success=False)
    pushed = replace(record, trial_key="pushed/0", condition="explore-operator", correction=np.full(3, 0.01))
    plain = training_data("stage1", numbered)
    data = training_data("stage1", [*numbered, (990, probe), (991, failed), (992, pushed)])
    assert 990 not in data.trial_ids and 991 not in data.trial_ids and len(data) == len(plain) + 1
    np.testing.assert_allclose(data.targets[data.trial_ids.index(992)], record.offset + 0.01)


def test_each_family_trains_on_its_rows_and_labels(numbered):
    stage1 = training_data("stage1", numbered)
    stage2 = training_data("stage2", numbered)
    control = training_data("control", numbered)
    assert len(stage1) == len(stage2) == len(control) == 40
    records = dict(numbered)
    first2 = records[stage2.trial_ids[0]]
    np.testing.assert_array_equal(stage2.targets[0], first2.correction)
    np.testing.assert_array_equal(stage2.stage1_offsets[0], first2.stage1_prediction)
    np.testing.assert_array_equal(control.targets[0], first2.offset + first2.correction)
    assert control.stage1_offsets is None
    np.testing.assert_array_equal(stage1.targets[0], records[stage1.trial_ids[0]].offset)


def test_failed_trials_and_ground_truth_do_not_train(numbered):
    from dataclasses import replace

    changed = [
        (tid, replace(r, tactile_success=False) if tid % 2 else replace(r, true_success=False)) for tid, r in numbered
    ]
    data = training_data("stage1", changed)
    assert all(tid % 2 == 0 for tid in data.trial_ids) and len(data) == 20


def test_stage2_axes_take_their_stage1_offset_and_report_its_weight(numbered):
    model = train_model(training_data("stage2", numbered), "run-a", "side", SelectionRuleSpec("thesis"), restarts=0)
    for axis_model in model.axes:
        assert len(axis_model.inputs) == 8 and axis_model.inputs[-1] == stage1_input(axis_model.axis)
        assert len(axis_model.relevance) == 8
    # thesis rule: one set of 7 features for every axis
    assert len({frozenset(a.inputs[:-1]) for a in model.axes}) == 1
    # in this world the correction is the placement error: the position features must be found
    assert {"pos-x", "pos-y"} <= set(model.axes[0].inputs)


def test_a_model_reloaded_from_json_predicts_bitwise_the_same(world_trials, numbered):
    world, *_ = world_trials
    for stage in ("stage1", "stage2", "control"):
        model = train_model(
            training_data(stage, numbered), "run-a", "side", SelectionRuleSpec("top_k", 5), kernel="ard", restarts=0
        )
        again = OffsetModel.from_json(json.dumps(json.loads(model.to_json())))
        assert again.model_id == model.model_id
        for features, _ in held_out(world, 5):
            stage1 = np.array([0.01, -0.02, 0.03]) if stage == "stage2" else None
            for left, right in zip(model.predict(features, stage1), again.predict(features, stage1), strict=True):
                assert np.array_equal(left, right)


def test_two_stage_beats_the_control_group_on_held_out_placements(world_trials, numbered):
    """§7.2.3: stage 1 + stage 2 is more accurate than one GPR per axis on the stage-2 data."""
    world, _, _, stage1 = world_trials
    selection = SelectionRuleSpec("thesis")
    stage2 = train_model(training_data("stage2", numbered), "run-a", "side", selection)
    control = train_model(training_data("control", numbered), "run-a", "side", selection)
    two_stage_errors, control_errors = [], []
    for features, truth in held_out(world, 150):
        offsets = stage1.predict(features)[0]
        offsets = offsets + stage2.predict(features, offsets)[0]
        two_stage_errors.append(np.abs(offsets - truth))
        control_errors.append(np.abs(control.predict(features)[0] - truth))
    two_stage_cm = np.mean(two_stage_errors, axis=0) * 100
    control_cm = np.mean(control_errors, axis=0) * 100
    assert two_stage_cm.mean() < 0.7 * control_cm.mean(), (two_stage_cm, control_cm)
    assert np.all(two_stage_cm < control_cm), (two_stage_cm, control_cm)
