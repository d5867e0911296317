"""The process launcher: a zenoh router and graspling services as supervised child processes.

It is what `graspling up` runs, and what an experiment uses (``stack``) to start the services it misses:

    graspling up                      # router on tcp/127.0.0.1:7447 + all always-on services
    graspling up --only icub-sim,learner --ns graspling/sim2

The router child is a minimal process that imports zenoh alone, so it listens within a fraction of a
second, and the services are started once it does: they then join at their first try instead of
competing for the CPU with a router still importing numpy. Each child's output goes to
``<log-dir>/<service>.log``. A child that dies is restarted with a
backoff (0.5 s doubling to 10 s, reset after 30 s of healthy running). Ctrl-C (or SIGTERM) stops every
child — SIGTERM first, SIGKILL after a grace period — and the children are bound to this process's
life (PR_SET_PDEATHSIG), so none outlives it even if it is killed outright.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:  # the router child runs this module and must not pay for numpy and the codec
    from graspling.shared.bus import BusConfig

ROUTER_READY_S = 5.0  # how long start() waits for the router to listen before starting the services anyway
GRACE_S = 3.0  # after SIGTERM, children get this long before SIGKILL
HEALTHY_S = 30.0  # a child that ran this long resets its restart backoff
MAX_BACKOFF_S = 10.0

_PR_SET_PDEATHSIG = 1
ROUTER_CHILD_MODULE = "graspling.services.coordinator.supervision.launcher"  # this module: the router child


def _die_with_parent() -> None:
    """Runs in the child before exec: receive SIGTERM when the parent (the launcher) dies."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    os.setpgrp()  # own process group, so a terminal's Ctrl-C reaches only the launcher, which then
    # stops the children in order


@dataclass
class Child:
    """One supervised process."""

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = 0.5
    restart_at: float | None = None
    log_file: IO[bytes] | None = field(default=None, repr=False)

    def start(self, env: dict[str, str]) -> None:
        if self.log_file is None:
            self.log_file = self.log_path.open("ab")
        self.process = subprocess.Popen(
            self.argv,
            stdout=self.log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            preexec_fn=_die_with_parent,
        )
        self.started_at = time.monotonic()
        self.restart_at = None


def graspling_command() -> list[str]:
    """How to start a graspling subcommand from here: this interpreter, the CLI module."""
    return [sys.executable, "-m", "graspling"]


class Launcher:
    """Starts, watches, restarts and stops the router and the services."""

    def __init__(
        self,
        services: list[str],
        bus: BusConfig,
        router_listen: list[str] | None,
        log_dir: Path,
        emit_json: bool = False,
        extra_args: dict[str, list[str]] | None = None,
        child_configs: dict[str, str] | None = None,
    ) -> None:
        """``child_configs``: a zenoh config file per child ("router" included) in place of the bus's own
        (on a secure bus each process joins as its own identity, with its own credentials)."""
        self.bus = bus
        self.log_dir = log_dir
        self.emit_json = emit_json
        self._stop = threading.Event()
        self.children: list[Child] = []
        log_dir.mkdir(parents=True, exist_ok=True)
        base = graspling_command()
        from graspling.shared import keys
        from graspling.shared.config import service_flags

        self.router_listen = list(router_listen or [])
        if router_listen:
            # The router's token lives in the default namespace, as `graspling router` declares it.
            token = keys.alive_key(keys.DEFAULT_NAMESPACE, "router", graspling_version())
            argv = [sys.executable, "-m", ROUTER_CHILD_MODULE, "--router", token, *router_listen]
            router_config = (child_configs or {}).get("router", bus.zenoh_config)
            if router_config:
                argv += ["--zenoh-config", router_config]
            self.children.append(Child("router", argv, log_dir / "router.log"))

        for name in services:
            own = dataclasses.replace(bus, zenoh_config=(child_configs or {}).get(name, bus.zenoh_config))
            argv = base + ["run", name] + service_flags(own) + (extra_args or {}).get(name, [])
            self.children.append(Child(name, argv, log_dir / f"{name}.log"))

    def event(self, kind: str, child: Child, **extra: object) -> None:
        if self.emit_json:
            print(
                json.dumps(
                    {"event": kind, "service": child.name, "pid": child.process.pid if child.process else None, **extra}
                ),
                flush=True,
            )
        else:
            details = " ".join(f"{k}={v}" for k, v in extra.items())
            pid = child.process.pid if child.process else "-"
            print(f"[up] {kind:<9} {child.name:<14} pid {pid} {details}".rstrip(), flush=True)

    def start(self) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for child in self.children:
            child.start(env)
            self.event("started", child, log=str(child.log_path))
            if child.name == "router":
                _wait_listening(self.router_listen, ROUTER_READY_S)  # the services retry anyway

    def stop(self) -> None:
        self._stop.set()

    def supervise(self, poll_s: float = 0.2) -> None:
        """Restart children that exit until stop() is called (or SIGINT / SIGTERM arrives)."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        while not self._stop.wait(poll_s):
            now = time.monotonic()
            for child in self.children:
                process = child.process
                if process is None:
                    continue
                if child.restart_at is not None:
                    if now >= child.restart_at:
                        child.restarts += 1
                        child.start(env)
                        self.event("restarted", child, restarts=child.restarts)
                    continue
                code = process.poll()
                if code is None:
                    if now - child.started_at > HEALTHY_S:
                        child.backoff_s = 0.5
                    continue
                self.event("exited", child, code=code, restart_in_s=child.backoff_s)
                child.restart_at = now + child.backoff_s
                child.backoff_s = min(child.backoff_s * 2, MAX_BACKOFF_S)

    def shutdown(self) -> None:
        """SIGTERM every child (services first, router last), SIGKILL what is left after the grace."""
        ordered = [c for c in self.children if c.name != "router"] + [c for c in self.children if c.name == "router"]
        for child in ordered:
            if child.process and child.process.poll() is None:
                child.process.terminate()
        deadline = time.monotonic() + GRACE_S
        for child in ordered:
            if child.process is None:
                continue
            try:
                child.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait(1.0)
            self.event("stopped", child, code=child.process.returncode)
            if child.log_file:
                child.log_file.close()

    def run(self) -> int:
        """start(), supervise() until a signal, shutdown(). Returns the exit code for the CLI."""
        previous = {sig: signal.signal(sig, lambda *_: self.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.start()
            self.supervise()
        finally:
            self.shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return 0


def graspling_version() -> str:
    import graspling

    return graspling.__version__


def _wait_listening(endpoints: list[str], timeout_s: float) -> bool:
    """Wait until a TCP connection to the first tcp endpoint succeeds; False after ``timeout_s``."""
    import socket

    tcp = [e for e in endpoints if e.startswith("tcp/")]
    if not tcp:
        return False
    host, _, port = tcp[0][len("tcp/") :].rpartition(":")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.02)
    return False


def run_router(argv: list[str]) -> int:
    """The router child: ``--router TOKEN_KEY ENDPOINT... [--zenoh-config FILE]``; zenoh alone.

    The same configuration as `graspling router` (router mode, these listen endpoints, no multicast
    scouting) and the same liveliness token, without importing the rest of graspling.
    """
    import zenoh

    config_file = None
    if "--zenoh-config" in argv:
        at = argv.index("--zenoh-config")
        config_file, argv = argv[at + 1], argv[:at] + argv[at + 2 :]
    token_key, listen = argv[1], argv[2:]
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("scouting/multicast/enabled", "false")
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    session = zenoh.open(config)
    token = session.liveliness().declare_token(token_key)
    print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} router INFO: router listening on {', '.join(listen)}", flush=True)
    stopping.wait()
    token.undeclare()
    session.close()
    print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} router INFO: router stopped", flush=True)
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] != ["--router"]:
        sys.exit(f"usage: python -m {ROUTER_CHILD_MODULE} --router TOKEN_KEY ENDPOINT... (run by `graspling up`)")
    sys.exit(run_router(sys.argv[1:]))
