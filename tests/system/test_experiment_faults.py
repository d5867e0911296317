"""Faults during an experiment: the experiment itself interrupted, and the helpers the fault tests share.

Services (and the router) killed mid-run are the fault matrix of ``tests/system/test_faults.py``.

* resume test: the experiment (with its own embedded stack) is interrupted; `--resume` continues it;
  every trial acknowledged before the interruption is kept unchanged, none is stored twice, and the
  planned phases are complete.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
from pathlib import Path

import pytest

from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.supervision.stack import BASE_SERVICES, ROBOT_SERVICES
from tests.conftest import free_port, graspling_cmd
from tests.system.test_experiment_quick import graspling_processes, journal_keys, store_keys
from tests.system.test_up import bus_ls
from tests.waiting import wait_until

# minutes of physics each (3-4 on a quiet 2-core machine for quick); the suite-wide 300 s is for unit tests
pytestmark = [pytest.mark.system, pytest.mark.timeout(1200)]

# A small experiment: one style, the thesis' exploration only, no learning curve: ~40 trials.
SMALL = [
    "--config",
    "quick",
    "--style",
    "side",
    "--set",
    "exploration=[random]",
    "--set",
    "curve_sizes=[]",
    "--set",
    "correction_sweep_steps=0",
    "--set",
    "test_random=4",
    "--set",
    "cv_repeats=5",
    "--set",
    "sweep_thresholds=[0.02,0.04]",
]


def all_alive(endpoint: str) -> bool:
    return set(ROBOT_SERVICES) | set(BASE_SERVICES) <= set(bus_ls(endpoint))


def acked(folder: Path) -> int:
    try:
        return len(journal_keys(folder)[0])
    except sqlite3.Error:
        return 0


def records(folder: Path) -> dict[str, bytes]:
    with sqlite3.connect(folder / "coordinator.sqlite") as db:
        rows = db.execute("SELECT trial_key, record FROM trials WHERE state = 'acked'")
        return {key: bytes(record) for key, record in rows}


def check_complete(folder: Path, store: Path) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    run_id = metrics["run_id"]
    keys, pending = journal_keys(folder, run_id)
    assert pending == 0
    assert len(keys) == len(set(keys))
    stored = store_keys(store, run_id)
    assert sorted(stored) == sorted(keys), "the learner's store and the journal disagree"
    counts = metrics["styles"]["side"]["trials"]
    # every planned test pose was tried once per condition; every stage-2 pose at least once
    assert counts["test/two-stage"] == counts["test/control"] == counts["test/hand-coded"] == 4
    assert counts["test/stage1-only"] == 4
    quick = plan.quick()
    stage2 = metrics["styles"]["side"]["stage2"]
    # the planned poses, and a new one for each pose given up without a grasp (knocked, say)
    assert stage2["poses"] - stage2["poses_redrawn"] == quick.training_objects * quick.stage2_positions
    return metrics


def test_an_interrupted_experiment_resumes_without_losing_or_repeating_a_trial(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "run"
    command = graspling_cmd("experiment", "--out", str(out), "--connect", endpoint, "--no-progress", *SMALL)
    first = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        wait_until(lambda: acked(out) >= 18 or first.poll() is not None, 600, "18 acknowledged trials", 0.2)
        assert first.poll() is None
        first.send_signal(signal.SIGINT)
        first.wait(60)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(10)
    assert first.returncode == 130, first.stdout.read()[-3000:] if first.stdout else ""
    wait_until(lambda: not graspling_processes(endpoint), 15, "the interrupted run's processes to end")
    before = records(out)
    assert not (out / "metrics.json").exists() and len(before) >= 18

    resumed = subprocess.run(
        graspling_cmd("experiment", "--resume", str(out), "--connect", endpoint, "--no-progress"),
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
    )
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    after = records(out)
    assert all(after[key] == record for key, record in before.items()), "a journaled trial changed on resume"
    metrics = check_complete(out, out / "trials.db")
    assert len(metrics["sessions"]) == 2
    print(f"{len(before)} trials before the interruption, {len(after)} after resuming")
