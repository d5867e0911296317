"""The fault matrix: every always-on service, and the router, fails once during one small experiment.

`graspling up` runs the router and the services on a private port; the experiment uses them
(``--use-running``). While its trials run, each fault of :data:`FAULTS` is dealt in turn: SIGKILL of each
always-on service, SIGKILL of the router, SIGTERM of the router (the caregiver's kill and the router
restart in stage 2, where the caregiver is asked). `up` restarts whatever exits. Before the next fault the
stack has recovered: the victim is a new process, every service is alive on the bus again, and a trial
that started after the fault has been acknowledged. At the end the run has completed and no acknowledged
trial is lost or doubled: the coordinator's journal of acked trials and the learner's store hold the same
keys, after each fault and at the end.

One experiment carries all seven faults (each experiment takes minutes; the suite's budget is ~20 min on
2 cores): the run happens once, in a module fixture, and each fault is its own parametrized case that
reads what happened to it.

    .venv/bin/python -m pytest -v tests/system/test_faults.py
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import pytest

from graspling.shared import codec
from graspling.shared.messages import TrialRecord
from tests.conftest import free_port, graspling_cmd, stop_process
from tests.system.test_experiment_faults import SMALL, acked, all_alive, check_complete
from tests.system.test_experiment_quick import journal_keys, store_keys
from tests.waiting import WaitTimeout, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(1500)]


@dataclass(frozen=True)
class Fault:
    """One fault: which child of `up` gets which signal."""

    victim: str  # the child's name in `up` (a service, or "router")
    signal: signal.Signals
    during: str | None = None  # dealt once the run's trials are of this stage (where the victim is needed)

    @property
    def name(self) -> str:
        return f"{self.victim}-{'kill9' if self.signal is signal.SIGKILL else 'sigterm'}"


FAULTS = (
    Fault("icub-sim", signal.SIGKILL),
    Fault("kinect-sim", signal.SIGKILL),
    Fault("featurizer", signal.SIGKILL),
    Fault("learner", signal.SIGKILL),
    Fault("router", signal.SIGKILL),
    Fault("caregiver-sim", signal.SIGKILL, during="stage2"),  # it is asked only in stage 2
    Fault("router", signal.SIGTERM, during="stage2"),  # a router restart: it stops cleanly, `up` starts it again
)
TRIALS_BEFORE_FIRST = 3  # acked trials before the first fault (the run is under way)
TRIALS_BETWEEN = 2  # acked trials after one fault's recovery before the next
RECOVERY_S = 240  # a killed child back, every service alive and a new acked trial, at most this long
STAGE_WAIT_S = 600  # for a fault dealt in a later stage: training and the tests between stages take a while


@dataclass
class Outcome:
    """What happened to one fault."""

    fault: Fault
    acked_at_fault: int = 0
    stage_at_fault: str | None = None
    pid_before: int = 0
    pid_after: int | None = None
    recovery_s: float | None = None
    error: str | None = None  # why it did not recover, or could not be dealt
    lost: list[str] = field(default_factory=list)  # acked before the fault, missing from the store after
    unknown: list[str] = field(default_factory=list)  # in the store, not in the journal at all


@dataclass
class MatrixRun:
    outcomes: dict[str, Outcome]
    experiment_code: int | None
    experiment_output: str
    folder: Path
    store: Path
    up_events: list[dict]
    seconds: float


def _child(up: subprocess.Popen, victim: str) -> psutil.Process | None:  # type: ignore[type-arg]
    for child in psutil.Process(up.pid).children():
        try:
            cmdline = child.cmdline()
        except psutil.Error:
            continue
        if child.status() == psutil.STATUS_ZOMBIE:
            continue
        if (victim == "router" and "--router" in cmdline) or (victim != "router" and victim in cmdline):
            return child
    return None


def acked_trial_started_after(folder: Path, wall_time: float) -> bool:
    """Whether the journal holds an acknowledged trial that started after ``wall_time`` (s, wall clock):
    a whole trial done by the recovered stack, not one that was in flight when the fault came."""
    with sqlite3.connect(folder / "coordinator.sqlite") as db:
        rows = db.execute("SELECT record FROM trials WHERE state = 'acked' ORDER BY seq DESC LIMIT 4").fetchall()
    return any(codec.decode(bytes(row[0]), TrialRecord).started_at > wall_time for row in rows)


def latest_stage(folder: Path) -> str | None:
    """The stage of the newest journaled trial (stage1, stage2, test), or None before the first."""
    with sqlite3.connect(folder / "coordinator.sqlite") as db:
        row = db.execute("SELECT record FROM trials ORDER BY seq DESC LIMIT 1").fetchone()
    return None if row is None else codec.decode(bytes(row[0]), TrialRecord).stage


def ready_for(fault: Fault, folder: Path, wanted: int) -> bool:
    try:
        return acked(folder) >= wanted and (fault.during is None or latest_stage(folder) == fault.during)
    except sqlite3.Error:  # the journal not written yet
        return False


def _stored_against_journal(folder: Path, store: Path, before: list[str]) -> tuple[list[str], list[str]]:
    """(acked keys of ``before`` missing from the store, store keys the journal does not hold)."""
    with sqlite3.connect(folder / "coordinator.sqlite") as db:
        run_id = json.loads(db.execute("SELECT value FROM meta WHERE key = 'run_id'").fetchone()[0])
        journaled = {row[0] for row in db.execute("SELECT trial_key FROM trials")}
    stored = set(store_keys(store, run_id))
    return sorted(set(before) - stored), sorted(stored - journaled)


def _deal(
    fault: Fault,
    up: subprocess.Popen,  # type: ignore[type-arg]
    experiment: subprocess.Popen,  # type: ignore[type-arg]
    endpoint: str,
    folder: Path,
    store: Path,
) -> Outcome:
    outcome = Outcome(fault)
    victim = _child(up, fault.victim)
    if victim is None:
        outcome.error = f"no {fault.victim} child of `up` to signal"
        return outcome
    before, _pending = journal_keys(folder)
    outcome.acked_at_fault, outcome.pid_before = len(before), victim.pid
    outcome.stage_at_fault = latest_stage(folder)
    dealt, dealt_at = time.monotonic(), time.time()
    victim.send_signal(fault.signal)
    try:
        replaced = wait_until(
            lambda: (c := _child(up, fault.victim)) is not None and c.pid != victim.pid and c,
            60,
            f"`up` to restart {fault.victim}",
            0.2,
            process=up,
        )
        outcome.pid_after = replaced.pid
        wait_until(lambda: all_alive(endpoint), RECOVERY_S, "every service alive again", 0.5, process=up)
        wait_until(
            lambda: acked_trial_started_after(folder, dealt_at),
            RECOVERY_S,
            f"a trial started after the {fault.name} and acknowledged",
            0.5,
            process=experiment,
        )
        outcome.recovery_s = round(time.monotonic() - dealt, 1)
    except WaitTimeout as error:
        outcome.error = str(error)
        return outcome
    outcome.lost, outcome.unknown = _stored_against_journal(folder, store, before)
    return outcome


def _popen(command: list[str], cwd: Path, log: Path) -> subprocess.Popen:  # type: ignore[type-arg]
    with log.open("w") as out:  # the child holds its own descriptor
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, text=True, cwd=cwd, env=env)


@pytest.fixture(scope="module")
def matrix(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MatrixRun]:
    """The experiment under `up`, every fault dealt in turn; what happened, for the cases below."""
    root = tmp_path_factory.mktemp("faults")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder, store = root / "run", root / "runs" / "learner" / "trials.db"  # up's learner, run from root
    began = time.monotonic()
    up_command = graspling_cmd("up", "--connect", endpoint, "--json", "--log-dir", str(root / "logs"))
    up = _popen(up_command, root, root / "up.jsonl")
    experiment = None
    outcomes: dict[str, Outcome] = {}
    try:
        wait_until(lambda: all_alive(endpoint), 120, "`graspling up` to show its services alive", 0.5, process=up)
        command = graspling_cmd(
            "experiment", "--out", str(folder), "--connect", endpoint, "--use-running", "--no-progress", *SMALL
        )
        experiment = _popen(command, root, root / "experiment.log")
        wanted = TRIALS_BEFORE_FIRST
        for fault in FAULTS:
            try:
                wait_until(
                    lambda fault=fault, wanted=wanted: ready_for(fault, folder, wanted),
                    STAGE_WAIT_S if fault.during else RECOVERY_S,
                    f"{wanted} acked trials" + (f" and a {fault.during} trial" if fault.during else ""),
                    0.5,
                    process=experiment,
                )
            except WaitTimeout as error:
                outcomes[fault.name] = Outcome(fault, error=f"not dealt: {error}")
                continue
            outcomes[fault.name] = outcome = _deal(fault, up, experiment, endpoint, folder, store)
            wanted = acked(folder) + TRIALS_BETWEEN
            print(f"{fault.name}: {outcome}")
        code = experiment.wait(900)
    finally:
        if experiment is not None and experiment.poll() is None:
            experiment.kill()
            experiment.wait(10)
        stop_process(up, 15)
    up_log = (root / "up.jsonl").read_text()
    events = [json.loads(line) for line in up_log.splitlines() if line.startswith("{")]
    yield MatrixRun(
        outcomes, code, (root / "experiment.log").read_text(), folder, store, events, round(time.monotonic() - began, 1)
    )


@pytest.mark.parametrize("fault", FAULTS, ids=[f.name for f in FAULTS])
def test_the_stack_recovers_from_the_fault_and_keeps_every_acked_trial(matrix: MatrixRun, fault: Fault) -> None:
    outcome = matrix.outcomes[fault.name]
    assert outcome.error is None, outcome.error
    assert not outcome.lost, f"acked before the {fault.name}, missing from the learner's store: {outcome.lost}"
    assert not outcome.unknown, f"stored but never journaled (a doubled attempt?): {outcome.unknown}"
    restarted = [e for e in matrix.up_events if e["event"] == "restarted" and e["service"] == fault.victim]
    assert restarted, f"`up --json` reported no restart of {fault.victim}"


def test_the_run_completes_with_no_acked_trial_lost_or_doubled(matrix: MatrixRun) -> None:
    assert matrix.experiment_code == 0, matrix.experiment_output[-4000:]
    metrics = check_complete(matrix.folder, matrix.store)
    recovered = {name: o.recovery_s for name, o in matrix.outcomes.items()}
    redone = [line for line in matrix.experiment_output.splitlines() if "waiting for" in line]
    print(
        f"matrix run {matrix.seconds} s; recovery s {recovered}; "
        f"{metrics['retried_trials']} attempts redone; {metrics['trials_total']} trials",
        *redone,
        sep="\n",
    )
