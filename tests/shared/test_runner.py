"""The service runner: liveliness, and a clean stop on SIGINT / SIGTERM (config: test_config.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from graspling.shared.bus import Bus, BusConfig
from tests.conftest import free_port
from tests.waiting import wait_for_token, wait_until

DEMO_SERVICE = textwrap.dedent("""
    import sys, threading
    from dataclasses import dataclass
    from graspling.shared import keys, messages as m
    from graspling.shared.runner import ServiceConfig, run_service

    @dataclass
    class Config(ServiceConfig):
        pass

    def serve(config, bus, stopping):
        bus.serve(keys.WORLD_OBJECTS, lambda request: m.ObjectCatalog(objects=[]))
        stopping.wait()

    sys.exit(run_service("icub-sim", Config, serve, sys.argv[1:]))
""")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_service_announces_itself_and_stops_within_two_seconds(router_endpoint: str, signum: int) -> None:
    process = subprocess.Popen(
        [sys.executable, "-c", DEMO_SERVICE, "--connect", router_endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        with Bus.open(BusConfig(mode="client", connect=[router_endpoint])) as observer:
            wait_for_token(observer, "icub-sim", 10, process=process)
            started = time.monotonic()
            process.send_signal(signum)
            process.wait(5)
            assert time.monotonic() - started < 2.0
            assert process.returncode == 0
            wait_until(
                lambda: not [a for a in observer.alive() if a["service"] == "icub-sim"],
                5,
                "the liveliness token to go with the service",
            )
    finally:
        if process.poll() is None:
            process.kill()
    assert "stopped" in (process.stdout.read() if process.stdout else "")


def test_a_service_waits_for_a_router_that_comes_up_late() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen(
        [sys.executable, "-c", DEMO_SERVICE, "--connect", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    router = None
    try:
        # Its first attempt to open the session lasts about 10 s (zenoh's connect timeout): a router that
        # comes up during it is one case, one that comes after the runner's retry another; this is the first.
        time.sleep(1.5)  # not a wait: the router starts late on purpose, while the service tries to reach it
        assert process.poll() is None, "the service gave up before the router came"
        router = subprocess.Popen(
            [sys.executable, "-m", "graspling", "router", "--listen", endpoint],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        with Bus.open(BusConfig(mode="client", connect=[endpoint])) as observer:
            wait_for_token(observer, "icub-sim", 15, process=process)
    finally:
        for p in (process, router):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(5)


SLOW_TO_BUILD_SERVICE = textwrap.dedent("""
    import sys, time
    from dataclasses import dataclass
    from graspling.shared import keys, messages as m
    from graspling.shared.runner import ServiceConfig, run_service

    @dataclass
    class Config(ServiceConfig):
        pass

    def serve(config, bus, stopping):
        time.sleep(1.5)  # not a wait: a simulation being built, not serving yet
        bus.serve(keys.WORLD_OBJECTS, lambda request: m.ObjectCatalog(objects=[]))
        stopping.wait()

    sys.exit(run_service("icub-sim", Config, serve, sys.argv[1:]))
""")


def test_a_service_is_alive_only_once_it_serves(router_endpoint: str) -> None:
    from graspling.shared import keys
    from graspling.shared import messages as m

    process = subprocess.Popen(
        [sys.executable, "-c", SLOW_TO_BUILD_SERVICE, "--connect", router_endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with Bus.open(BusConfig(mode="client", connect=[router_endpoint])) as observer:
            wait_for_token(observer, "icub-sim", 15, process=process)
            # The token says the service answers: the very first call after it appeared gets a reply.
            assert observer.call(keys.WORLD_OBJECTS, m.Empty(), timeout=2.0) == m.ObjectCatalog(objects=[])
    finally:
        process.terminate()
        process.wait(5)
