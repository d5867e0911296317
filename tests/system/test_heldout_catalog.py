"""`graspling experiment --config thesis --catalog` on meshes the simulated caregiver has never seen, end to end.

The catalog is ``catalogs/heldout/ci.yaml`` (2 training + 1 novel objects of the held-out catalog, every
one a mesh none of icub-sim's objects share). The caregiver has no knowledge of them, so the run first
scans them (``graspling knowledge --scan``: 304 trials, about a minute on two quiet cores), caches the
scan under ``.graspling/knowledge/`` of its working folder — a fresh one here — and says so in
metrics.json and the report; the next run of the same catalog would find the cache (``ensure_knowledge``
is asked, as the experiment asks it). The experiment is the thesis config made small by ``--set``.

    .venv/bin/python -m pytest -q tests/system/test_heldout_catalog.py -s   # prints the run's time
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

from graspling.services.coordinator.supervision.knowledge import ensure_knowledge
from graspling.shared.caregiver_knowledge import load_knowledge
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES
from tests.conftest import REPO, free_port, graspling_cmd
from tests.system.test_experiment_quick import graspling_processes

# one run of physics with the scan: ~2-3 min on a quiet 2-core machine (the suite-wide 300 s is for unit
# tests)
pytestmark = [pytest.mark.system, pytest.mark.timeout(1800)]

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
    # 2 objects x 2 positions x 4 = 16 stage-1 labels: the learner trains on 5 or more, even when the
    # person's spot misses one object-position (a whole pair without a label)
    "stage1_successes=4",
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
def first(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    """The run, in a fresh folder: it scans the catalog."""
    folder = tmp_path_factory.mktemp("heldout")
    run = run_experiment(folder, "first")
    assert run.done.returncode == 0, run.failure()
    print(f"\nheld-out catalog: {run.seconds:.0f} s, the scan {run.metrics['caregiver_knowledge']['scan_s']} s")
    yield run


def test_the_first_run_scans_the_catalog_and_says_so(first: Run) -> None:
    printed = json.loads(first.done.stdout)  # --json: stdout is the JSON alone, whatever PyBullet printed
    assert printed == first.metrics
    knowledge = first.metrics["caregiver_knowledge"]
    assert knowledge["how"] == "scanned", knowledge
    assert isinstance(knowledge["scan_s"], float) and knowledge["scan_s"] > 0, knowledge
    assert (first.out / "logs" / "knowledge-scan.log").is_file()
    assert set(first.metrics["styles"]) == set(GRASP_STYLES)
    for style, data in first.metrics["styles"].items():
        assert data["novel_success"]["n"] > 0, style


def test_the_scan_is_cached_and_knows_every_training_object_in_both_styles(first: Run) -> None:
    cache = Path(first.metrics["caregiver_knowledge"]["path"])
    cache = cache if cache.is_absolute() else first.out.parent / cache
    assert cache.parent == first.out.parent / ".graspling" / "knowledge", cache
    knowledge = load_knowledge(cache)
    assert knowledge.about["catalog_sha256"] == first.metrics["caregiver_knowledge"]["catalog_sha256"]
    training = {spec.name for spec in load_catalog(CATALOG).values() if spec.set == "training"}
    for style in GRASP_STYLES:
        assert set(knowledge.objects(style)) == training, (style, knowledge.objects(style))


def test_the_next_run_of_the_same_catalog_takes_the_cache(first: Run) -> None:
    folder = first.out.parent
    known = ensure_knowledge(CATALOG, 1, folder / "next" / "logs", cache=folder / ".graspling" / "knowledge")
    assert known.how == "cached" and known.scan_s is None
    assert str(known.path).endswith(first.metrics["caregiver_knowledge"]["path"])
    assert not (folder / "next" / "logs").exists()  # nothing was scanned


def test_the_report_says_the_knowledge_was_scanned(first: Run) -> None:
    said = [line for line in (first.out / "report.md").read_text().splitlines() if "caregiver went by" in line]
    assert len(said) == 1 and "this run scanned" in said[0], said
