"""Fixtures shared by every test: free loopback ports, a router process, bus sessions, subprocess hygiene."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from graspling.shared.bus import Bus, BusConfig
from tests.waiting import wait_for_peers, wait_for_port

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def graspling_cmd(*args: str) -> list[str]:
    """The graspling CLI as a subprocess command line (this interpreter, so the venv is used)."""
    return [sys.executable, "-m", "graspling", *args]


def stop_process(process: subprocess.Popen, timeout_s: float = 5.0) -> int | None:  # type: ignore[type-arg]
    """SIGTERM, then SIGKILL after ``timeout_s``; returns the exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)
    return process.returncode


@contextmanager
def service_beside(module: str, *flags: str) -> Iterator[tuple[Bus, subprocess.Popen]]:  # type: ignore[type-arg]
    """A peer bus listening on a free loopback port and ``python -m module`` joined to it as a peer (quiet
    logs, ``flags`` after); the service is stopped (:func:`stop_process`) and the bus closed after. Its exit
    code is the process's ``returncode`` then."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    test_bus = Bus.open(BusConfig(mode="peer", connect=[], listen=[endpoint]))
    command = [sys.executable, "-m", module, "--mode", "peer", "--connect", endpoint, "--log-level", "warning"]
    service = subprocess.Popen([*command, *flags])
    try:
        yield test_bus, service
    finally:
        stop_process(service, 15.0)
        test_bus.close()


@contextmanager
def graspling_up(folder: Path) -> Iterator[tuple[str, subprocess.Popen]]:  # type: ignore[type-arg]
    """`graspling up` on a free loopback port, run in ``folder`` (its logs in folder/logs, the learner's
    store below it), quiet; (endpoint, process), stopped after. The caller waits for what it needs alive."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen(
        graspling_cmd("up", "--connect", endpoint, "--log-dir", str(folder / "logs")),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=folder,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        yield endpoint, process
    finally:
        stop_process(process, 30)


@contextmanager
def running_router() -> Iterator[tuple[str, subprocess.Popen]]:  # type: ignore[type-arg]
    """A `graspling router` process on a free loopback port: its endpoint and the process, stopped after."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    process = subprocess.Popen(
        graspling_cmd("router", "--listen", endpoint),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        wait_for_port("127.0.0.1", port, timeout_s=15, what="the router", process=process)
        yield endpoint, process
    finally:
        stop_process(process)


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """A `graspling router` process on a free loopback port, stopped after the test."""
    with running_router() as (endpoint, _process):
        yield endpoint


@pytest.fixture
def peer_pair() -> Iterator[tuple[Bus, Bus]]:
    """Two peer sessions on explicit loopback endpoints, multicast off: a listener and a connector."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    listener = Bus.open(BusConfig(mode="peer", listen=[endpoint], connect=[]))
    connector = Bus.open(BusConfig(mode="peer", connect=[endpoint]))
    try:
        wait_for_peers(listener, connector)
        yield listener, connector
    finally:
        connector.close()
        listener.close()
