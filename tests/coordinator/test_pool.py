"""Parallel robots: every job runs once, results keep job order, an error stops the pool."""

from __future__ import annotations

import random
import threading
import time

import pytest

from graspling.services.coordinator.experiment.journal import Journal
from graspling.services.coordinator.experiment.manager import ExperimentManager
from graspling.services.coordinator.experiment.pool import Interrupted, RobotPool
from graspling.shared.messages import PlaceReply
from tests.coordinator.toylab import TOY_FLOW, ToyLearner, ToyRobot


def test_jobs_spread_over_robots_and_come_back_in_order():
    pool = RobotPool(["a", "b", "c"])
    used: list[str] = []
    lock = threading.Lock()
    # The first three jobs meet before they end, so each must run on its own robot at the same time.
    all_robots_busy = threading.Barrier(3, timeout=10.0)

    def job(index):
        def run(robot):
            if index < 3:
                all_robots_busy.wait()
            with lock:
                used.append(robot)
            return index * 10

        return run

    assert pool.map([job(i) for i in range(12)]) == [i * 10 for i in range(12)]
    assert len(used) == 12 and len(set(used)) == 3


def test_an_error_in_a_job_is_raised_on_the_caller():
    pool = RobotPool(["a", "b"])

    def bad(robot):
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        pool.map([lambda r: 1, bad, lambda r: 2])


@pytest.mark.parametrize("robots", [["a"], ["a", "b"]])
def test_an_outside_stop_event_ends_the_map_before_the_next_job(robots):
    """A signal handler sets the event (its KeyboardInterrupt may be lost): no job starts after it."""
    stop = threading.Event()
    pool = RobotPool(robots, stop)
    ran: list[int] = []

    def job(index):
        def run(_robot):
            ran.append(index)
            if index == 1:
                stop.set()
            return index

        return run

    with pytest.raises(Interrupted):
        pool.map([job(i) for i in range(6)])
    assert len(ran) <= len(robots) + 1 and 0 in ran and 1 in ran


def test_two_toy_robots_run_the_experiment_with_every_trial_once(tmp_path):
    config = TOY_FLOW.with_overrides(test_random=4, exploration=("random", "guided"))
    robots = [ToyRobot(name="sim1"), ToyRobot(name="sim2")]
    journal = Journal(tmp_path / "coordinator.sqlite")
    learner = ToyLearner(tmp_path)
    ExperimentManager(config, "run", robots, learner, journal).run(("side",))
    keys = [r.trial_key for r, _e, _s in journal.trials()]
    assert len(keys) == len(set(keys)) and journal.count("pending") == 0
    assert all(robot.calls.get("place", 0) > 5 for robot in robots)  # both robots worked
    assert learner.store.trial_keys("run") == {k for k in keys if k.startswith("run/")}
    journal.close()


class JitteryToyRobot(ToyRobot):
    """A toy robot whose placings take a random few milliseconds, so trials finish in another order
    every run, as real parallel robots' do."""

    def __init__(self, name: str, jitter_seed: int) -> None:
        super().__init__(name=name)
        self.jitter = random.Random(jitter_seed)

    def place(self, obj: str, x: float, y: float, yaw: float) -> PlaceReply:
        time.sleep(self.jitter.uniform(0.0, 0.01))  # not a wait: placings of random length reorder the trials
        return super().place(obj, x, y, yaw)


def test_the_guided_explorer_proposes_the_same_whichever_robot_finishes_first(tmp_path):
    """Stage 1 learns in rounds, in plan order: the order trials finish in changes none of its trials."""
    config = TOY_FLOW.with_overrides(test_random=1, stage1_successes=2, exploration=("guided",))
    runs = []
    for jitter in (1, 2):
        journal = Journal(tmp_path / f"coordinator-{jitter}.sqlite")
        robots = [JitteryToyRobot("sim1", jitter), JitteryToyRobot("sim2", jitter + 10)]
        ExperimentManager(config, "run", robots, ToyLearner(tmp_path / f"learner-{jitter}"), journal).run(("side",))
        runs.append(
            {
                r.trial_key: (r.offset.tolist(), r.tactile_success)
                for r, _e, _s in journal.trials()
                if r.stage == "stage1"
            }
        )
        journal.close()
    assert runs[0] == runs[1] and len(runs[0]) >= 16
