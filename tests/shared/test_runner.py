"""The service runner: config precedence, liveliness, and a clean stop on SIGINT / SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from graspling.shared.bus import Bus, BusConfig
from graspling.shared.runner import ServiceConfig, load_config
from tests.conftest import free_port, wait_until


@dataclass
class DemoConfig(ServiceConfig):
    seed: int = 0  # random seed
    rate_hz: float = 50.0  # publication rate
    gui: bool = False  # open a window
    objects: list[str] = field(default_factory=list)  # names


def test_config_layers_defaults_then_yaml_then_environment_then_flags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config_file = tmp_path / "demo.yaml"
    config_file.write_text("seed: 3\nrate_hz: 10\nobjects: [cup, can]\n")
    monkeypatch.setenv("GRASPLING_RATE_HZ", "20")
    monkeypatch.setenv("GRASPLING_CONNECT", "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447")
    config = load_config(DemoConfig, ["--config", str(config_file), "--gui", "--ns", "graspling/sim2"], "demo")
    assert config.seed == 3  # from the file
    assert config.rate_hz == 20.0  # the environment beats the file
    assert config.gui is True and config.namespace == "graspling/sim2"  # flags
    assert config.objects == ["cup", "can"]
    assert config.connect == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert load_config(DemoConfig, ["--seed", "9"], "demo").seed == 9


def test_bad_config_values_are_refused_with_a_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        load_config(DemoConfig, ["--seed", "many"], "demo")
    assert "seed" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("speed: 3\n")
    with pytest.raises(SystemExit):
        load_config(DemoConfig, ["--config", str(bad)], "demo")
    assert "unknown fields" in capsys.readouterr().err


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
            alive = wait_until(lambda: [a for a in observer.alive() if a["service"] == "icub-sim"], 10)
            assert alive, "the service never declared its liveliness token"
            started = time.monotonic()
            process.send_signal(signum)
            process.wait(5)
            assert time.monotonic() - started < 2.0
            assert process.returncode == 0
            gone = wait_until(lambda: not [a for a in observer.alive() if a["service"] == "icub-sim"], 5)
            assert gone, "the liveliness token outlived the service"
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
        time.sleep(1.5)
        router = subprocess.Popen(
            [sys.executable, "-m", "graspling", "router", "--listen", endpoint],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        with Bus.open(BusConfig(mode="client", connect=[endpoint])) as observer:
            assert wait_until(lambda: [a for a in observer.alive() if a["service"] == "icub-sim"], 15)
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
        time.sleep(1.5)  # a simulation being built: not serving yet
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
            alive = wait_until(
                lambda: [a for a in observer.alive(timeout_s=0.2) if a["service"] == "icub-sim"], 15, interval_s=0.05
            )
            assert alive, "the service never declared its liveliness token"
            # The token says the service answers: the very first call after it appeared gets a reply.
            assert observer.call(keys.WORLD_OBJECTS, m.Empty(), timeout=2.0) == m.ObjectCatalog(objects=[])
    finally:
        process.terminate()
        process.wait(5)
