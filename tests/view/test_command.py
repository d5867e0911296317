"""`graspling view` fails in one line: no router, a port in use."""

from __future__ import annotations

import socket
import subprocess

from tests.conftest import free_port, graspling_cmd


def test_no_router_is_one_line_and_exit_1() -> None:
    command = graspling_cmd("view", "--connect", f"tcp/127.0.0.1:{free_port()}", "--port", str(free_port()))
    done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert "cannot open the bus (is a router at" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_port_in_use_is_refused_without_a_traceback(router_endpoint: str) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        command = graspling_cmd("view", "--connect", router_endpoint, "--port", str(port))
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [done.stderr.strip()] and "cannot serve on" in done.stderr
    assert "in use" in done.stderr and "Traceback" not in done.stderr
