"""The experiment manager end to end on the toy lab: every mode, resume, and services lost mid-trial."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from graspling.services.coordinator.analysis import compare, thesis
from graspling.services.coordinator.analysis.report import write_report
from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.experiment.journal import Journal
from graspling.services.coordinator.experiment.manager import ExperimentManager
from graspling.services.coordinator.service import build_metrics
from graspling.services.learner.models import training_data
from tests.coordinator.toylab import TOY_CONFIG, ToyLearner, ToyRobot, toy_catalog

SMALL = TOY_CONFIG.with_overrides(
    exploration=("operator", "region"),  # the thesis' protocol trains stage 1, the robot's own beside it
    test_random=4,
    cv_repeats=3,
    correction_sweep_steps=1,
    curve_sizes=(6,),
    curve_test_trials=2,
    sweep_thresholds=(0.0, 0.04),
)
# resume and faults: the trial flow matters, not the analysis
LEAN = SMALL.with_overrides(
    exploration=("random",), curve_sizes=(), correction_sweep_steps=0, cv_repeats=1, sweep_thresholds=()
)


class StopAfter(Exception):
    pass


class CountingProgress:
    """Counts attempts; optionally raises after ``stop_after`` of them (a Ctrl-C stand-in)."""

    def __init__(self, stop_after: int | None = None) -> None:
        self.done = 0
        self.replayed = 0
        self.stop_after = stop_after

    def set_mode(self, mode, style):
        pass

    def set_phase(self, phase, spec):
        pass

    def add_planned(self, count):
        pass

    def note(self, text):
        pass

    def evaluated(self, style, name, reply):
        pass

    def trial_done(self, attempt, replayed):
        self.done += 1
        self.replayed += int(replayed)
        if self.stop_after is not None and self.done >= self.stop_after:
            raise StopAfter


def _run(tmp_path, robot=None, learner=None, progress=None, config=SMALL, styles=("side",)):
    journal = Journal(tmp_path / "coordinator.sqlite")
    learner = learner or ToyLearner(tmp_path)
    manager = ExperimentManager(config, "run", [robot or ToyRobot()], learner, journal, progress or CountingProgress())
    try:
        manager.run(styles)
    finally:
        journal.close()
    return manager, learner


def _keys(path):
    journal = Journal(path / "coordinator.sqlite")
    try:
        return [r.trial_key for r, _e, state in journal.trials() if state == "acked"], journal.count("pending")
    finally:
        journal.close()


def test_every_mode_runs_and_the_report_is_written(tmp_path):
    manager, learner = _run(tmp_path)
    journal = Journal(tmp_path / "coordinator.sqlite")
    metrics = build_metrics(journal, SMALL, "run", ("side",), {"wall_s": 1.0, "robots": ["toy"]})
    side = metrics["styles"]["side"]
    counts = side["trials"]
    assert counts["stage2/caregiver"] >= 8 and counts["test/two-stage"] == 4 and counts["test/hand-coded"] == 4
    assert counts["curve-6/test/two-stage"] == 2
    assert counts["test/stage1-only"] == 4 and counts["test/correction-sweep-x"] == 2
    assert side["novel_success"]["n"] == 4 and side["stage1_attempts_per_success"]["operator"] >= 1
    # region bounds each pair's success region with probes, then reaches for its estimated centre
    assert counts["stage1/probe-region"] >= 8 and 8 <= counts["stage1/label-region"] <= 16
    assert side["stage1_cv_cm"] is not None and side["two_stage_cv_cm"] is not None
    assert side["learning_curve"] and side["learning_curve"][0]["stage2_trials"] == 6
    # the journal and the learner's store hold the same attempts (curve copies live under their own runs)
    stored = learner.store.trial_keys("run")
    assert stored == {r.trial_key for r, _e, _s in journal.trials() if r.run_id == "run"}
    report = write_report(tmp_path, metrics).read_text()
    assert "Table 7.1" in report and "Table 7.3" in report and "![threshold sweep](sweep_side.png)" in report
    # the toy world's final offsets depend on its objects: the report tests and says so
    finals = side["object_effect"]["stage2_final"]
    assert finals["objects"] >= 2 and finals["n"] == sum(
        1 for r, _e, _s in journal.trials() if r.run_id == "run" and r.stage == "stage2" and r.tactile_success
    )
    assert min(finals[a]["p"] for a in "xyz") < 0.05
    assert "Do the labels depend on the object? One-way ANOVA" in report
    # and on where it stood: the same labels, regressed on the random poses (stage 1: its two positions)
    by_position = side["position_effect"]
    assert by_position["stage2_final"]["n"] == finals["n"] and by_position["stage2_final"]["predictors"] == 2
    assert by_position["stage1"] is None or by_position["stage1"]["positions"] == 2
    assert "Do the labels depend on where the object stood? A linear regression" in report
    assert (tmp_path / "sweep_side.png").exists() and (tmp_path / "correction_side.png").exists()
    # a finished run folder is what `graspling compare` reads: every axis of the style is compared
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    compared = compare.compare([tmp_path])
    assert [(r["style"], r["axis"]) for r in compared["axis_runs"]] == [("side", a) for a in "xyz"]
    assert compared["tally"]["object_matters"]["axis_runs"] >= 1
    journal.close()


def test_resume_continues_without_redoing_or_losing_a_trial(tmp_path):
    straight = tmp_path / "straight"
    straight.mkdir()
    _run(straight, config=LEAN)
    expected, _ = _keys(straight)

    broken = tmp_path / "broken"
    broken.mkdir()
    learner = ToyLearner(broken)
    with pytest.raises(StopAfter):
        _run(broken, learner=learner, progress=CountingProgress(stop_after=37), config=LEAN)
    before, _ = _keys(broken)
    assert 0 < len(before) < len(expected)
    progress = CountingProgress()
    _run(broken, learner=learner, progress=progress, config=LEAN)
    after, pending = _keys(broken)
    assert pending == 0
    assert after[: len(before)] == before  # nothing journaled was redone or dropped
    assert sorted(after) == sorted(expected) and len(set(after)) == len(after)
    assert progress.replayed == len(before)
    assert learner.store.trial_keys("run") == set(k for k in after if k.startswith("run/"))


def test_a_service_lost_mid_trial_redoes_it_from_place_and_stores_it_once(tmp_path):
    robot = ToyRobot(lose_on={"grasp": 5, "lift": 40, "correct": 3})
    learner = ToyLearner(tmp_path, lose_append_on=12)  # committed, ack lost: the resend is a duplicate
    manager, learner = _run(tmp_path, robot=robot, learner=learner, config=LEAN)
    assert robot.lost == 3 and manager.retries == 3
    keys, pending = _keys(tmp_path)
    assert pending == 0 and len(keys) == len(set(keys))
    stored = learner.store.trial_keys("run")
    assert stored == {k for k in keys if k.startswith("run/")}
    assert learner.store.trial_count("run") == len(stored)
    counts = Counter(k.split("/")[2] for k in keys)
    assert counts["stage2"] >= 8


def test_analysis_reads_the_thesis_numbers():
    assert thesis.THESIS_CV_CM["side"]["two_stage"]["x"] == (0.7462, 0.8018)
    assert thesis.THESIS_SUCCESS["top"]["stage1-only"] == (10, 10)


def test_an_operator_stage_1_learns_where_the_person_put_the_hand(tmp_path):
    config = LEAN.with_overrides(exploration=("operator", "random"))
    _manager, learner = _run(tmp_path, config=config)
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        records = [r for r, _e, _s in journal.trials() if r.stage == "stage1"]
        metrics = build_metrics(journal, config, "run", ("side",), {})
    finally:
        journal.close()
    operator = sorted((r for r in records if r.run_id == "run"), key=lambda r: r.trial_key)
    assert operator and all(r.condition == "explore-operator" and r.correction is not None for r in operator)
    # the robot reached above the middle of the range (its top in z); the person's push made every grasp
    # hold at once
    box = config.offset_ranges["side"]
    start = [(box.low[0] + box.high[0]) / 2, (box.low[1] + box.high[1]) / 2, box.high[2]]
    assert all(np.allclose(r.offset, start) and r.tactile_success for r in operator)
    assert metrics["styles"]["side"]["stage1_attempts_per_success"]["operator"] == 1.0
    # the label stage 1 trains on is the offset plus the push, not the offset the robot chose
    data = training_data("stage1", learner.store.trials("run", "side"))
    np.testing.assert_allclose(data.targets, [np.add(r.offset, r.correction) for r in operator])
    assert np.ptp(data.targets, axis=0).max() > 0.005  # the person's spot moves with the object
    # the random explorer ran beside it, under its own run and without a person
    beside = [r for r in records if r.run_id == "run.explore-random"]
    assert beside and all(r.correction is None for r in beside)


def test_an_object_the_reach_knocks_away_gives_no_label_and_its_pose_is_redrawn(tmp_path):
    robot = ToyRobot(knocked_by_reach=frozenset({"obj0"}))  # every reach pushes obj0 3 cm aside
    _manager, learner = _run(tmp_path, robot=robot, config=LEAN)
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        trials = [(r, e) for r, e, _s in journal.trials() if r.run_id == "run" and r.stage == "stage2"]
        metrics = build_metrics(journal, LEAN, "run", ("side",), {})
    finally:
        journal.close()
    knocked = [(r, e) for r, e in trials if r.object == "obj0"]
    # the caregiver refused every obj0 attempt; a knocked pose is not retried where it knocked (the same
    # offsets would knock again) but given up, and a new pose drawn, stage2_redraws times, each its own
    poses = {r.trial_key.rsplit("/", 1)[0]: r.pose for r, _e in knocked}
    assert len(poses) == LEAN.stage2_positions * (1 + LEAN.stage2_redraws)
    assert len({tuple(np.round(pose, 6)) for pose in poses.values()}) == len(poses)
    assert len(knocked) == len(poses) and all(r.trial_key.endswith("/0") for r, _e in knocked)
    for record, extras in knocked:
        assert not record.tactile_success and record.tactile_summary["caregiver_refused"] == 1.0
        assert "knocked away" in extras["caregiver_refused"] and "palm_after" not in extras
        assert np.array_equal(record.correction, np.zeros(3)) and "grasp_contact" not in record.tactile_summary
    # the other objects were corrected as usual, and only their held poses train stage 2
    held = [r for r, _e in trials if r.tactile_success]
    assert held and all(r.object != "obj0" for r in held)
    assert len(training_data("stage2", learner.store.trials("run", "side"))) == len(held)
    stage2 = metrics["styles"]["side"]["stage2"]
    assert stage2["caregiver_refused"] == len(knocked)
    # the other objects held at their first poses: no new pose was drawn for them
    assert stage2["poses_redrawn"] == LEAN.stage2_positions * LEAN.stage2_redraws
    # the corrected attempts say how far their objects had moved: the toy's others do not move at all
    corrected = [r for r, e in trials if "palm_after" in e]
    assert stage2["object_moved_cm"] == {"n": len(corrected), "median": 0.0, "p90": 0.0, "max": 0.0}
    report = write_report(tmp_path, metrics).read_text()
    assert f"The caregiver refused {len(knocked)} attempts: the reach had knocked the object away" in report
    assert f"a median of 0.00 cm (90 % within 0.00 cm, at most 0.00 cm; {len(corrected)} corrections)" in report


def test_a_pose_given_up_is_replaced_by_a_new_pose_of_the_same_object(tmp_path):
    catalog = [plan.ObjectInfo(o.name, o.set) for o in toy_catalog()]
    training, _novel = plan.choose_objects(catalog, LEAN)
    first = plan.stage2_specs(LEAN, "run", "side", training)[0]  # obj0's first stage-2 pose
    robot = ToyRobot(knocked_at=[first.pose[:2]])  # every reach knocks obj0 away there, and only there
    _manager, learner = _run(tmp_path, robot=robot, config=LEAN)
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        mine = sorted((r.trial_key, r) for r, _e, _s in journal.trials() if r.run_id == "run" and r.stage == "stage2")
        metrics = build_metrics(journal, LEAN, "run", ("side",), {})
    finally:
        journal.close()
    at_first = [r for key, r in mine if f"/{first.group}/" in key]
    assert len(at_first) == 1 and at_first[0].tactile_summary["caregiver_refused"]  # given up at once
    redrawn = [r for key, r in mine if f"/{first.group}r1/" in key]
    assert redrawn and redrawn[0].object == first.object and redrawn[-1].tactile_success
    assert tuple(redrawn[0].pose) != tuple(first.pose)
    assert not any(f"/{first.group}r2/" in key for key, _r in mine)  # the new pose held: no second one
    # so the object keeps every one of its labels
    rows = training_data("stage2", learner.store.trials("run", "side"))
    assert len(rows) == len(training) * LEAN.stage2_positions
    assert metrics["styles"]["side"]["stage2"]["poses_redrawn"] == 1
    # and a run resumed from its journal draws the same new pose
    again = plan.stage2_redraw(LEAN, first, 1)
    assert np.allclose(again.pose, redrawn[0].pose) and again.trial_key == redrawn[0].trial_key


def test_a_pose_whose_reach_the_arm_refuses_is_given_up_at_once_and_replaced(tmp_path):
    catalog = [plan.ObjectInfo(o.name, o.set) for o in toy_catalog()]
    training, _novel = plan.choose_objects(catalog, LEAN)
    first = plan.stage2_specs(LEAN, "run", "side", training)[0]  # obj0's first stage-2 pose
    robot = ToyRobot(unreachable_at=[first.pose[:2]])  # the arm refuses every reach there
    _manager, learner = _run(tmp_path, robot=robot, config=LEAN)
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        mine = sorted((r.trial_key, r, e) for r, e, _s in journal.trials() if r.run_id == "run" and r.stage == "stage2")
    finally:
        journal.close()
    # the same stage-1 offsets at the same place are refused again: one attempt, not max_corrections
    at_first = [(r, e) for key, r, e in mine if f"/{first.group}/" in key]
    assert len(at_first) == 1
    record, extras = at_first[0]
    assert "unreachable" in extras["refused"] and extras["correction_skipped"] and not record.tactile_success
    redrawn = [r for key, r, _e in mine if f"/{first.group}r1/" in key]
    assert redrawn and redrawn[-1].tactile_success and tuple(redrawn[0].pose) != tuple(first.pose)
    # so the object keeps every one of its labels
    assert len(training_data("stage2", learner.store.trials("run", "side"))) == len(training) * LEAN.stage2_positions
    # and the report counts the refusal
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        metrics = build_metrics(journal, LEAN, "run", ("side",), {})
    finally:
        journal.close()
    assert metrics["styles"]["side"]["stage2"]["reach_refused"] == 1
    assert "The arm refused 1 reach (unreachable)" in write_report(tmp_path, metrics).read_text()


def test_after_a_knocked_attempt_the_next_correction_is_still_the_caregivers_first(tmp_path):
    robot = ToyRobot(knocked_until_refused={"obj0"})  # the first stage-2 reach of obj0 knocks it, no later one
    _run(tmp_path, robot=robot, config=LEAN)
    journal = Journal(tmp_path / "coordinator.sqlite")
    try:
        mine = sorted(
            (r.trial_key, e)
            for r, e, _s in journal.trials()
            if r.run_id == "run" and r.stage == "stage2" and r.object == "obj0"
        )
    finally:
        journal.close()
    refused = [key for key, extras in mine if "caregiver_refused" in extras]
    assert len(refused) == 1 and refused[0].endswith("/0")
    group = refused[0].rsplit("/", 2)[-2]
    redrawn = dict(mine)[refused[0].replace(f"/{group}/0", f"/{group}r1/0")]
    assert "palm_after" in redrawn  # a new pose was drawn and this time the hand corrected...
    # ...as a first correction (try 0)
    assert robot.corrections and all(attempt == 0 for name, attempt in robot.corrections if name == "obj0")
