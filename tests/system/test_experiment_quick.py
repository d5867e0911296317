"""`graspling experiment --config quick`: the README's main command, end to end, on the embedded stack.

It starts the router and every service itself (on a free port), runs both styles, writes the report and
stops everything it started. Also checks that the journal and the learner's store hold the same trials.
"""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from tests.conftest import free_port, graspling_cmd

# minutes of physics each (3-4 on a quiet 2-core machine for quick); the suite-wide 300 s is for unit tests
pytestmark = [pytest.mark.system, pytest.mark.timeout(1200)]

REPO = Path(__file__).resolve().parents[2]


def run_experiment(out: Path, endpoint: str, *extra: str, timeout_s: float = 900) -> subprocess.CompletedProcess[str]:
    command = graspling_cmd("experiment", "--out", str(out), "--connect", endpoint, "--no-progress", *extra)
    return subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=out.parent,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def journal_keys(folder: Path, run_id: str | None = None) -> tuple[list[str], int]:
    """(acknowledged trial keys, pending count) of a run folder's journal."""
    with sqlite3.connect(folder / "coordinator.sqlite") as db:
        acked = [row[0] for row in db.execute("SELECT trial_key FROM trials WHERE state = 'acked' ORDER BY seq")]
        pending = db.execute("SELECT COUNT(*) FROM trials WHERE state = 'pending'").fetchone()[0]
    if run_id is not None:
        acked = [k for k in acked if k.startswith(f"{run_id}/")]
    return acked, int(pending)


def store_keys(store: Path, run_id: str) -> list[str]:
    with sqlite3.connect(store) as db:
        return [row[0] for row in db.execute("SELECT trial_key FROM trials WHERE run_id = ?", (run_id,))]


def graspling_processes(endpoint: str) -> list[psutil.Process]:
    found = []
    for process in psutil.process_iter(["cmdline"]):
        try:
            if endpoint in " ".join(process.info["cmdline"] or []) and process.status() != psutil.STATUS_ZOMBIE:
                found.append(process)
        except psutil.Error:
            continue
    return found


def test_quick_experiment_runs_end_to_end_and_writes_the_report(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "quick"
    started = time.monotonic()
    try:
        result = run_experiment(out, endpoint, "--config", "quick")
    finally:
        leftovers = graspling_processes(endpoint)
        for process in leftovers:
            process.kill()
    took = time.monotonic() - started
    logs = {p.name: p.read_text()[-2000:] for p in (out / "logs").glob("*.log")} if (out / "logs").exists() else {}
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}\n{logs}"
    assert not leftovers, f"processes outlived the experiment: {[p.info['cmdline'] for p in leftovers]}"
    print(f"quick experiment: {took:.0f} s\n{result.stdout}")

    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["styles"]) == {"side", "top"}
    for style, data in metrics["styles"].items():
        for name in ("stage1_cv_cm", "two_stage_cv_cm", "control_cv_cm"):
            assert data[name] is not None and set(data[name]) == {"x", "y", "z"}, (style, name)
        for name in ("novel_success", "control_success"):
            assert data[name]["n"] > 0 and len(data[name]["ci95"]) == 2
        # the thesis' protocol: the operator labels stage 1, scored against the regions the caregiver knows
        assert set(data["stage1_attempts_per_success"]) == {"operator"}
        assert data["stage1_label_error_cm"]["operator"]["n_labels"] > 0
        assert data["loo_cv_cm"] is not None
        assert data["verdict_agreement"] is not None
    assert metrics["caregiver_knowledge"]["how"] == "shipped"
    report = (out / "report.md").read_text()
    assert "Table 7.1" in report and "Table 7.6" in report and "## The figures, plainly" in report
    for png in ("success_side.png", "sweep_top.png", "correction_side.png", "exploration_top.png"):
        assert (out / png).stat().st_size > 1000, png

    run_id = metrics["run_id"]
    acked, pending = journal_keys(out, run_id)
    stored = store_keys(out / "trials.db", run_id)
    assert pending == 0
    assert sorted(stored) == sorted(acked) and len(set(stored)) == len(stored)
