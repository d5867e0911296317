"""The service runner: configuration, logging, the session, liveliness, clean shutdown.

Every service module ends with::

    def main(argv: list[str] | None = None) -> int:
        return run_service("icub-sim", Config, serve, argv)

and `graspling run icub-sim` calls it. ``Config`` extends :class:`ServiceConfig` (the bus and the
logging) with the service's own settings and its logic's config as sections; the runner reads it with
:func:`graspling.shared.config.load_config`: the dataclass defaults, then a YAML file (``--config
FILE``), then the environment (``GRASPLING_<FIELD>``, e.g. ``GRASPLING_CONNECT``), then command-line
flags (``--field-name``), each later source overriding the earlier.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import graspling
from graspling.shared.bus import Bus, BusConfig, open_session
from graspling.shared.config import load_config, section, setting

log = logging.getLogger("graspling")

C = TypeVar("C", bound="ServiceConfig")

SHUTDOWN_GRACE_S = 2.0  # after SIGINT/SIGTERM the service must be gone within this


@dataclass
class ServiceConfig:
    """The fields every service has: how it joins the bus and how it logs."""

    bus: BusConfig = section(BusConfig)  # --ns, --mode, --connect, --listen, --zenoh-config
    log_level: str = setting("info", "debug, info, warning, error")
    log_format: str = setting("text", "text, or json: one JSON object per line for log collectors")


# ------------------------------------------------------------------------------------------ logging


class _JsonFormatter(logging.Formatter):
    def __init__(self, service: str) -> None:
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "t": round(record.created, 3),
            "service": self.service,
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry)


def setup_logging(service: str, level: str = "info", fmt: str = "text") -> None:
    """Log to stderr, one line per record, naming the service (JSON lines with fmt='json')."""
    handler = logging.StreamHandler(sys.stderr)
    if fmt == "json":
        handler.setFormatter(_JsonFormatter(service))
    else:
        handler.setFormatter(logging.Formatter(f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


# --------------------------------------------------------------------------------------------- run


def run_service(
    service: str,
    config_type: type[C],
    serve: Callable[[C, Bus, threading.Event], None],
    argv: list[str] | None = None,
    description: str = "",
) -> int:
    """Run one service until SIGINT/SIGTERM: config, logging, session, liveliness token, serve().

    ``serve(config, bus, stopping)`` declares what the service offers and returns once ``stopping``
    is set. The runner then closes every declaration and the session. Exit code 0 on a clean stop.

    The liveliness token is declared when the service serves: the first time serve() (or a thread it
    started) looks at ``stopping`` — its loop or its final wait, after its publishers and servers are
    declared — not while it is still building its simulation.
    """
    config = load_config(config_type, argv, prog=f"graspling run {service}", description=description)
    setup_logging(service, config.log_level, config.log_format)
    stopping = _ServingEvent()

    def on_signal(signum: int, _frame: object) -> None:
        if stopping.was_set():
            return
        log.info("received %s, stopping", signal.Signals(signum).name)
        stopping.set()
        # If serve() does not return in time, leave anyway: an orphaned simulator is worse.
        watchdog = threading.Timer(SHUTDOWN_GRACE_S, lambda: os._exit(3))
        watchdog.daemon = True
        watchdog.start()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    session = _open_with_retry(config.bus, stopping)
    if session is None:
        return 1 if not stopping.was_set() else 0
    bus = Bus(session, config.bus.namespace)

    def announce() -> None:
        bus.declare_alive(service, graspling.__version__)
        log.info(
            "%s %s up on %s (mode %s, connect %s, listen %s)",
            service,
            graspling.__version__,
            config.bus.namespace,
            config.bus.mode,
            ",".join(config.bus.connect),
            ",".join(config.bus.listen),
        )

    try:
        stopping.on_first_look(announce)
        serve(config, bus, stopping)
    except Exception:
        log.exception("%s failed", service)
        return 1
    finally:
        bus.close()
        log.info("%s stopped", service)
    return 0


class _ServingEvent(threading.Event):
    """The ``stopping`` event a service gets: the first is_set() or wait() on it runs a callback once.

    A service looks at ``stopping`` only once it has declared what it offers (its loop, or its final
    wait), so that is when the runner declares the liveliness token. The runner's own checks use
    :meth:`was_set`, which does not count as a look.
    """

    def __init__(self) -> None:
        super().__init__()
        self._first_look: Callable[[], None] | None = None
        self._look_lock = threading.Lock()

    def on_first_look(self, callback: Callable[[], None]) -> None:
        self._first_look = callback

    def _looked(self) -> None:
        if self._first_look is None:
            return
        with self._look_lock:
            callback, self._first_look = self._first_look, None
        if callback is not None:
            callback()

    def was_set(self) -> bool:
        return super().is_set()

    def is_set(self) -> bool:
        self._looked()
        return super().is_set()

    def wait(self, timeout: float | None = None) -> bool:
        self._looked()
        return super().wait(timeout)


def _open_with_retry(config: BusConfig, stopping: _ServingEvent, patience_s: float = 60.0) -> Any:
    """Open the session, retrying while the router is not up yet (compose starts everything at once)."""
    deadline = time.monotonic() + patience_s
    delay = 0.2
    while not stopping.was_set():
        try:
            return open_session(config)
        except Exception as error:
            if time.monotonic() > deadline:
                log.error("cannot reach the bus at %s: %s", ",".join(config.connect), error)
                return None
            log.warning("bus not reachable yet (%s); retrying in %.1f s", error, delay)
            stopping.wait(delay)
            delay = min(delay * 2, 2.0)
    return None
