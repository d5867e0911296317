"""Contract checks against the live simulators: `graspling up`, then `graspling bus check` per service.

The same checks run against any implementation of the keys — a hardware bridge later — with
`graspling bus check --service NAME --connect ENDPOINT`.
"""

from __future__ import annotations

import json
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from graspling.shared.services import SERVICES
from tests.conftest import free_port, graspling_cmd
from tests.waiting import WaitTimeout, wait_until

pytestmark = [pytest.mark.contract, pytest.mark.system]

SERVICES_UNDER_TEST = [e.name for e in SERVICES if e.always_on]


@pytest.fixture(scope="module")
def live_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = tmp_path_factory.mktemp("logs")
    up = subprocess.Popen(
        graspling_cmd("up", "--connect", endpoint, "--log-dir", str(logs)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=logs,  # the learner's default store (runs/learner) goes here, not into the checkout
    )

    def alive() -> set[str]:
        out = subprocess.run(
            graspling_cmd("bus", "ls", "--json", "--connect", endpoint), capture_output=True, text=True, timeout=30
        )
        return {e["service"] for e in json.loads(out.stdout)["services"]} if out.returncode == 0 else set()

    try:
        try:
            wait_until(lambda: set(SERVICES_UNDER_TEST) <= alive(), 90, "every service's token", 1.0, process=up)
        except WaitTimeout as timeout:
            tails = {p.name: p.read_text()[-800:] for p in Path(logs).glob("*.log")}
            pytest.fail(f"{timeout}: services alive {alive()}; logs: {tails}")
        yield endpoint
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(15)
        except subprocess.TimeoutExpired:
            up.kill()


@pytest.mark.parametrize("service", SERVICES_UNDER_TEST)
def test_service_meets_the_contract(live_stack: str, service: str) -> None:
    # The rate must be the declared one's order (a 6 Hz fallback renderer, a 1 Hz loop fail), not its last
    # percent: this machine runs the whole stack and the checker on two cores, and one stall of the camera
    # costs a 3 s window a fifth of its frames. The rates themselves are measured by the benches.
    out = subprocess.run(
        graspling_cmd(
            "bus",
            "check",
            "--service",
            service,
            "--json",
            "--seconds",
            "3",
            "--rate-tolerance",
            "0.6",
            "--connect",
            live_stack,
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    report = json.loads(out.stdout)
    failures = [r for r in report["results"] if not r["passed"]]
    assert report["passed"] and not failures, json.dumps(failures, indent=2)
    checked = {r["key"] for r in report["results"]}
    assert len(checked) >= 2, f"only {checked} checked for {service}"
