"""`graspling experiment --config thesis --catalog` on meshes the simulated caregiver has never seen, end to end.

The catalog is ``catalogs/heldout/ci.yaml`` (2 training + 1 novel objects of the held-out catalog, every
one a mesh none of icub-sim's objects share). The caregiver has no knowledge of them, so the run first
scans them (``graspling knowledge --scan``), caches the scan under ``.graspling/knowledge/`` of its
working folder — a fresh one here — and says so in metrics.json; a second run on the same catalog
finds the cache and scans nothing. The experiment is the thesis config made small by ``--set``: the
scan is the same whatever the config, and dominates the time.

    .venv/bin/python -m pytest -q tests/system/test_heldout_catalog.py -s   # prints each run's time
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil
import pytest

from graspling.shared.caregiver_knowledge import load_knowledge
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES
from tests.conftest import REPO, free_port, graspling_cmd
from tests.system.test_experiment_quick import graspling_processes

# two runs of physics, the first with the scan: ~3-4 min on a quiet 2-core machine (the suite-wide 300 s
# is for unit tests)
pytestmark = [pytest.mark.system, pytest.mark.timeout(3300)]

CATALOG = REPO / "catalogs" / "heldout" / "ci.yaml"
# the thesis config, small: every mode that needs the caregiver runs (operator stage 1, stage 2), on a
# handful of trials; no correction sweep, no learning curve, a token cross-validation
SMALL = [
    "--config",
    "thesis",
    "--sims",
    "2",  # the scan runs on as many robots as the run: two processes, the machine's two cores
    "--set",
    "training_objects=2",
    "--set",
    "novel_objects=1",
    "--set",
    "stage1_successes=2",  # 2 objects x 2 positions x 2 = 8 stage-1 labels: the learner trains on 5 or more
    "--set",
    "stage2_positions=4",  # 8 poses: stage 2 and the control train on 5 successes or more
    "--set",
    "test_fixed_per_position=1",
    "--set",
    "test_random=2",
    "--set",
    "cv_repeats=2",
    "--set",
    "sweep_thresholds=[0.0,0.05]",
    "--set",
    "correction_sweep_objects=0",
    "--set",
    "curve_sizes=[]",
]
RUN_TIMEOUT_S = 1500  # one run; the first includes the scan


@dataclass(frozen=True)
class Run:
    """One finished `graspling experiment` run: what it printed, its folder and how long it took."""

    done: subprocess.CompletedProcess[str]
    out: Path
    seconds: float

    @property
    def metrics(self) -> dict[str, Any]:
        return json.loads((self.out / "metrics.json").read_text())

    def failure(self) -> str:
        """What to show when the run did not do what it should: its output's ends and its logs' ends."""
        logs = self.out / "logs"
        tails = {p.name: p.read_text()[-1500:] for p in sorted(logs.glob("*.log"))} if logs.is_dir() else {}
        return f"exit {self.done.returncode}\n{self.done.stdout[-2000:]}\n{self.done.stderr[-3000:]}\n{tails}"


def leftovers(endpoint: str, folder: Path) -> list[psutil.Process]:
    """Processes a run left behind: the services on its endpoint, and whatever works in ``folder`` (the
    scan is bus-free and names no endpoint; it and its workers run where the experiment runs)."""
    found = {process.pid: process for process in graspling_processes(endpoint)}
    for process in psutil.process_iter(["cwd"]):
        try:
            cwd = process.info["cwd"]
            if cwd and Path(cwd).is_relative_to(folder) and process.status() != psutil.STATUS_ZOMBIE:
                found[process.pid] = process
        except psutil.Error:
            continue
    return list(found.values())


def run_experiment(folder: Path, name: str, *extra: str) -> Run:
    """`graspling experiment --json` on the small catalog, in ``folder`` (so its knowledge cache is
    ``folder/.graspling/knowledge``), on a private router port; whatever it leaves running is killed."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = folder / name
    command = graspling_cmd(
        "experiment",
        "--out",
        str(out),
        "--connect",
        endpoint,
        "--catalog",
        str(CATALOG),
        "--no-progress",
        "--json",
        *SMALL,
        *extra,
    )
    started = time.monotonic()
    try:
        done = subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
            cwd=folder,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
    finally:  # a run that timed out leaves its services and the scan: killed before the failure is told
        left = leftovers(endpoint, folder)
        for process in left:
            process.kill()
    assert not left, f"processes outlived the experiment: {[p.pid for p in left]}"
    return Run(done, out, time.monotonic() - started)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Run, Run]]:
    """The first run (it scans), then a second in the same folder (it finds the scan)."""
    folder = tmp_path_factory.mktemp("heldout")
    first = run_experiment(folder, "first")
    assert first.done.returncode == 0, first.failure()
    second = run_experiment(folder, "second", "--style", "top")
    scan_s = first.metrics["caregiver_knowledge"]["scan_s"]
    print(f"\nheld-out catalog: first run {first.seconds:.0f} s (scan {scan_s} s), second run {second.seconds:.0f} s")
    yield first, second


def test_the_first_run_scans_the_catalog_and_says_so(runs: tuple[Run, Run]) -> None:
    first, _ = runs
    printed = json.loads(first.done.stdout)  # --json: stdout is the JSON alone, whatever PyBullet printed
    assert printed == first.metrics
    knowledge = first.metrics["caregiver_knowledge"]
    assert knowledge["how"] == "scanned", knowledge
    assert isinstance(knowledge["scan_s"], float) and knowledge["scan_s"] > 0, knowledge
    assert (first.out / "logs" / "knowledge-scan.log").is_file()
    assert set(first.metrics["styles"]) == set(GRASP_STYLES)
    for style, data in first.metrics["styles"].items():
        assert data["novel_success"]["n"] > 0, style


def test_the_scan_is_cached_and_knows_every_training_object_in_both_styles(runs: tuple[Run, Run]) -> None:
    first, _ = runs
    cache = Path(first.metrics["caregiver_knowledge"]["path"])
    cache = cache if cache.is_absolute() else first.out.parent / cache
    assert cache.parent == first.out.parent / ".graspling" / "knowledge", cache
    knowledge = load_knowledge(cache)
    assert knowledge.about["catalog_sha256"] == first.metrics["caregiver_knowledge"]["catalog_sha256"]
    training = {spec.name for spec in load_catalog(CATALOG).values() if spec.set == "training"}
    for style in GRASP_STYLES:
        assert set(knowledge.objects(style)) == training, (style, knowledge.objects(style))


def test_a_second_run_on_the_same_catalog_takes_the_cache_and_scans_nothing(runs: tuple[Run, Run]) -> None:
    first, second = runs
    assert second.done.returncode == 0, second.failure()
    json.loads(second.done.stdout)
    knowledge = second.metrics["caregiver_knowledge"]
    assert knowledge["how"] == "cached", knowledge
    assert knowledge["scan_s"] is None
    assert knowledge["path"] == first.metrics["caregiver_knowledge"]["path"]
    assert not (second.out / "logs" / "knowledge-scan.log").exists()


@pytest.mark.xfail(
    strict=True,
    reason="report.md does not yet say how the caregiver came by its knowledge (coordinator/analysis/report.py)",
)
def test_the_report_says_the_knowledge_was_scanned(runs: tuple[Run, Run]) -> None:
    first, second = runs
    said = [line for line in (first.out / "report.md").read_text().splitlines() if "knowledge" in line.lower()]
    assert any("scanned" in line for line in said), said
    said = [line for line in (second.out / "report.md").read_text().splitlines() if "knowledge" in line.lower()]
    assert any("earlier scan" in line or "cached" in line for line in said), said
