"""Only the owner speaks for a key (issue 20, point 2): an experiment refuses to go on beside an impostor.

`graspling up` runs the services on a private port; the test adds an impostor, and a small experiment
(`--use-running`) must stop with a message naming both, exit non-zero, and print no traceback:

* a second ``learner/trials`` server (a plain zenoh queryable answering a made-up ack) beside the real
  learner: the first ``learner/trials`` call asks every server and names both zenoh ids;
* a second icub-sim liveliness token beside the real one: the stack's first look at the services names
  both tokens.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import graspling_cmd, graspling_up
from tests.system.test_experiment_faults import SMALL, all_alive
from tests.waiting import wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(600)]


@pytest.fixture(scope="module")
def up(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    folder = tmp_path_factory.mktemp("up")
    with graspling_up(folder) as (endpoint, process):
        wait_until(lambda: all_alive(endpoint), 180, "`graspling up` to show its services alive", 0.5, process=process)
        yield endpoint, folder


def experiment(endpoint: str, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        graspling_cmd("experiment", "--use-running", "--out", str(out), "--connect", endpoint, "--no-progress", *SMALL),
        capture_output=True,
        text=True,
        timeout=300,
        cwd=out.parent,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def test_a_second_learner_trials_server_stops_the_experiment(up: tuple[str, Path], tmp_path: Path) -> None:
    endpoint, _folder = up
    impostor = Bus.open(BusConfig(mode="client", connect=[endpoint]))
    key_expr = keys.LEARNER_TRIALS.under(impostor.namespace)
    ack = bytes(codec.encode_payload(m.TrialAck(trial_id=999_999, duplicate=False)))
    queryable = impostor.session.declare_queryable(key_expr, lambda query: query.reply(key_expr, ack), complete=True)
    try:
        done = experiment(endpoint, tmp_path / "run")
    finally:
        queryable.undeclare()
        impostor.close()
    assert done.returncode != 0, done.stdout[-2000:] + done.stderr[-2000:]
    print(done.stderr.strip().splitlines()[-1])
    assert "Traceback" not in done.stderr
    assert "duplicate_server" in done.stderr and "learner/trials" in done.stderr
    assert str(impostor.session.zid()) in done.stderr, done.stderr[-2000:]
    assert done.stderr.count("zenoh id ") >= 2, done.stderr[-2000:]


def test_a_second_icub_sim_token_stops_the_experiment(up: tuple[str, Path], tmp_path: Path) -> None:
    endpoint, _folder = up
    impostor = Bus.open(BusConfig(mode="client", connect=[endpoint]))
    try:
        impostor.declare_alive("icub-sim", "9.9.9")
        done = experiment(endpoint, tmp_path / "run")
    finally:
        impostor.close()
    assert done.returncode != 0, done.stdout[-2000:] + done.stderr[-2000:]
    print(done.stderr.strip().splitlines()[-1])
    assert "Traceback" not in done.stderr
    assert "@graspling/alive/icub-sim/9.9.9/" in done.stderr, done.stderr[-2000:]
    assert done.stderr.count("@graspling/alive/icub-sim/") >= 2, done.stderr[-2000:]
