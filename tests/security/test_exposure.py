"""An open router refuses to listen where other machines reach it, unless told --insecure; fast, no router."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from graspling.security import secrets
from graspling.security.exposure import is_loopback, refusal
from tests.conftest import free_port, graspling_cmd


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.0.0.2:7447", True),
        ("tcp/[::1]:7447", True),
        ("tcp/localhost:7447", True),
        ("unixsock-stream//tmp/zenoh.sock", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:7447", False),
        ("tcp/192.168.1.20:7447", False),
        ("udp/10.0.0.1:7447", False),
        ("tcp/router:7447", False),
    ],
)
def test_loopback_endpoints_are_told_from_reachable_ones(endpoint: str, loopback: bool) -> None:
    assert is_loopback(endpoint) is loopback


def test_only_an_exposed_open_router_is_refused(tmp_path: Path) -> None:
    assert refusal(["tcp/127.0.0.1:7447"], None, insecure=False) is None
    folder, _ = secrets.ensure(tmp_path, ["tcp/127.0.0.1:7447"], ["tcp/0.0.0.0:7447"], "graspling")
    assert refusal(["tcp/0.0.0.0:7447"], str(folder.router_config), insecure=False) is None
    assert refusal(["tcp/0.0.0.0:7447"], None, insecure=True) is None
    reason = refusal(["tcp/0.0.0.0:7447"], None, insecure=False)
    assert reason is not None and "--secure" in reason and "--insecure" in reason and "\n" not in reason


@pytest.mark.parametrize("verb", ["router", "up"])
def test_the_commands_refuse_a_non_loopback_listen_without_secure(verb: str, tmp_path: Path) -> None:
    port = free_port()
    command = graspling_cmd(verb, "--listen", f"tcp/0.0.0.0:{port}", "--connect", f"tcp/127.0.0.1:{port}")
    result = subprocess.run(
        [*command, *(["--log-dir", str(tmp_path / "logs")] if verb == "up" else [])],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr
    assert f"graspling {verb}: refusing to listen on tcp/0.0.0.0:{port}" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "logs").exists() or not list((tmp_path / "logs").iterdir()), "nothing was started"
