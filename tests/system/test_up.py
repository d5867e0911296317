"""`graspling up`: every always-on service comes up behind the embedded router, and Ctrl-C ends them all."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from graspling.shared.services import SERVICES
from tests.conftest import free_port, graspling_cmd
from tests.waiting import WaitTimeout, wait_until

pytestmark = pytest.mark.system


def always_on_services() -> list[str]:
    return [e.name for e in SERVICES if e.always_on]


def bus_ls(endpoint: str) -> list[str]:
    out = subprocess.run(
        graspling_cmd("bus", "ls", "--json", "--connect", endpoint), capture_output=True, text=True, timeout=30
    )
    if out.returncode != 0:
        return []
    return sorted(entry["service"] for entry in json.loads(out.stdout)["services"])


def test_up_brings_every_service_alive_and_ctrl_c_stops_them_all(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    expected = sorted(always_on_services() + ["router"])
    up = subprocess.Popen(
        graspling_cmd("up", "--connect", endpoint, "--log-dir", str(tmp_path / "logs")),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,  # the learner's default store (runs/learner) goes here, not into the checkout
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        started = time.monotonic()
        try:
            wait_until(lambda: bus_ls(endpoint) == expected, 60, f"{expected} to be alive", 0.5, process=up)
        except WaitTimeout as timeout:
            logs = {p.name: p.read_text()[-1500:] for p in (tmp_path / "logs").glob("*.log")}
            raise AssertionError(f"{timeout}; alive: {bus_ls(endpoint)}; logs: {logs}") from None
        took = time.monotonic() - started
        print(f"all of {expected} alive after {took:.1f} s")
        children = psutil.Process(up.pid).children(recursive=True)
        assert len(children) >= len(expected)
        up.send_signal(signal.SIGINT)
        stopped_at = time.monotonic()
        up.wait(10)
        assert time.monotonic() - stopped_at < 5.0
        assert up.returncode == 0
        wait_until(
            lambda: not any(c.is_running() and c.status() != psutil.STATUS_ZOMBIE for c in children),
            2,
            "the children of `graspling up` to end with it",
        )
    finally:
        if up.poll() is None:
            up.kill()
            up.wait(5)


def test_up_restarts_a_killed_service(tmp_path: Path) -> None:
    victim = always_on_services()[0]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    up = subprocess.Popen(
        graspling_cmd("up", "--only", victim, "--connect", endpoint, "--json", "--log-dir", str(tmp_path / "logs")),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    try:
        wait_until(lambda: victim in bus_ls(endpoint), 60, f"{victim}'s token", 0.5, process=up)
        child = next(c for c in psutil.Process(up.pid).children() if "run" in c.cmdline() and victim in c.cmdline())
        child.kill()
        wait_until(lambda: victim not in bus_ls(endpoint), 15, f"the killed {victim}'s token to go", 0.3)
        wait_until(lambda: victim in bus_ls(endpoint), 60, f"the restarted {victim}'s token", 0.5, process=up)
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(10)
        except subprocess.TimeoutExpired:
            up.kill()
    events = [json.loads(line) for line in (up.stdout.read() if up.stdout else "").splitlines() if line.startswith("{")]
    assert any(e["event"] == "restarted" and e["service"] == victim for e in events)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))


def test_bus_tools_without_a_router_say_so_in_one_line() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens here
    out = subprocess.run(
        graspling_cmd("bus", "ls", "--json", "--connect", endpoint), capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2
    assert "cannot open the bus" in out.stderr and "Traceback" not in out.stderr
    assert endpoint in out.stderr and "graspling up" in out.stderr  # where it looked, and what to do
