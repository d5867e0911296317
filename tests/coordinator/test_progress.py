"""coordinator/status carries the run's results so far: tallies per condition and cross-validations."""

from __future__ import annotations

from graspling.services.coordinator.experiment.progress import ConsoleProgress
from graspling.services.coordinator.experiment.trial import Attempt
from graspling.shared import codec
from graspling.shared import messages as m
from tests.coordinator.test_analysis import _record


def test_the_status_tallies_each_condition_and_learning_curve_run_apart() -> None:
    progress = ConsoleProgress("run", enabled=False)
    done = [
        ("run", "stage2", "caregiver", True),
        ("run", "stage2", "caregiver", False),
        ("run", "test", "two-stage", True),
        ("run.curve-20", "test", "two-stage", False),
        ("run.curve-20", "test", "two-stage", True),
    ]
    for index, (run_id, stage, condition, held) in enumerate(done):
        attempt = Attempt(_record(f"k{index}", stage, condition, held, held, run_id=run_id))
        progress.trial_done(attempt, replayed=False)
    status = codec.decode(codec.encode(progress.status()), m.CoordinatorStatus)  # as the page gets it
    tallies = {(t.stage, t.condition, t.run): (t.attempts, t.successes) for t in status.tallies}
    assert tallies == {
        ("stage2", "caregiver", ""): (2, 1),
        ("test", "two-stage", ""): (1, 1),
        ("test", "two-stage", "curve-20"): (2, 1),
    }
    assert (status.trials, status.successes) == (5, 3)


def test_the_status_keeps_each_cross_validation_as_it_comes_and_skips_the_sweep() -> None:
    progress = ConsoleProgress("run", enabled=False)
    axes = [m.AxisError("x", 0.5, 0.1), m.AxisError("y", 0.4, 0.1), m.AxisError("z", 0.3, 0.1)]
    progress.evaluated("side", "stage1", m.EvaluateReply(30, 3, 5, axes, [], 1.0))
    progress.evaluated("side", "sweep", m.EvaluateReply(30, 3, 1, [], [], 1.0))
    status = codec.decode(codec.encode(progress.status()), m.CoordinatorStatus)
    assert [(cv.style, cv.model, cv.n_trials) for cv in status.cross_validation] == [("side", "stage1", 30)]
    assert [a.mean_cm for a in status.cross_validation[0].axes] == [0.5, 0.4, 0.3]
