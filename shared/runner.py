"""The service runner: configuration, logging, the session, liveliness, clean shutdown.

Every service module ends with::

    def main(argv: list[str] | None = None) -> int:
        return run_service("icub-sim", Config, serve, argv)

and `graspling run icub-sim` calls it. Configuration comes from the dataclass defaults, then a YAML
file (``--config FILE``), then the environment (``GRASPLING_<FIELD>``, e.g. ``GRASPLING_CONNECT``),
then command-line flags (``--field-name``): each later source overrides the earlier.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import signal
import sys
import threading
import time
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

import graspling
from graspling.shared import keys
from graspling.shared.bus import DEFAULT_ROUTER, Bus, BusConfig, open_session

log = logging.getLogger("graspling")

C = TypeVar("C", bound="ServiceConfig")

SHUTDOWN_GRACE_S = 2.0  # after SIGINT/SIGTERM the service must be gone within this


@dataclass
class ServiceConfig:
    """The fields every service has: how it joins the bus and how it logs."""

    namespace: str = keys.DEFAULT_NAMESPACE  # key prefix; a second simulated robot uses graspling/sim2
    mode: str = "client"  # zenoh mode: client reaches everything through the router
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])  # router endpoint(s)
    listen: list[str] = field(default_factory=list)  # endpoints to listen on (peer/router mode only)
    zenoh_config: str | None = None  # optional zenoh json5 file, applied before the fields above
    log_level: str = "info"  # debug, info, warning, error
    log_format: str = "text"  # text, or json: one JSON object per line for log collectors

    def bus_config(self) -> BusConfig:
        """The BusConfig these fields describe."""
        return BusConfig(
            mode=self.mode,
            connect=list(self.connect),
            listen=list(self.listen),
            namespace=self.namespace,
            zenoh_config=self.zenoh_config,
        )


# ------------------------------------------------------------------------------------------- config


def _field_comments(config_type: type) -> dict[str, str]:
    """The trailing ``# comment`` of each field in the config's source, used as the flag's help."""
    comments: dict[str, str] = {}
    for klass in reversed(config_type.__mro__):
        try:
            import inspect

            source = inspect.getsource(klass)
        except (OSError, TypeError):
            continue
        for line in source.splitlines():
            stripped = line.strip()
            if ":" in stripped and "#" in stripped and not stripped.startswith(("#", "def ", "return")):
                name = stripped.split(":", 1)[0].strip()
                if name.isidentifier():
                    comments[name] = stripped.split("#", 1)[1].strip()
    return comments


def _coerce(value: Any, hint: Any, name: str) -> Any:
    """Turn a YAML / environment / flag value into the field's type; ValueError if it can't."""
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if origin in (typing.Union, types.UnionType):
        if value is None or value == "":
            return None
        return _coerce(value, args[0], name)
    if origin is list:
        if isinstance(value, str):
            value = [value]
        value = [
            part for item in value for part in (item.split(",") if isinstance(item, str) else [item]) if part != ""
        ]
        return [_coerce(item, args[0] if args else str, name) for item in value]
    if hint is bool:
        if isinstance(value, str):
            lowered = value.lower()
            if lowered not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise ValueError(f"{name}: expected a boolean, got {value!r}")
            return lowered in ("1", "true", "yes", "on")
        return bool(value)
    if hint in (int, float, str):
        return hint(value)
    if hint is Path:
        return Path(value)
    return value


def load_config(config_type: type[C], argv: list[str] | None, prog: str, description: str = "") -> C:
    """Build a service config from defaults, ``--config`` YAML, GRASPLING_* environment and flags."""
    hints = typing.get_type_hints(config_type)
    comments = _field_comments(config_type)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--config", help="YAML file of config fields (overridden by env and flags)")
    for f in dataclasses.fields(config_type):
        flag = "--" + f.name.replace("_", "-")
        help_text = comments.get(f.name, "") + f"  [env GRASPLING_{f.name.upper()}]"
        if f.name == "namespace":
            parser.add_argument("--ns", flag, dest=f.name, help=help_text)
        elif typing.get_origin(hints[f.name]) is list:
            parser.add_argument(flag, dest=f.name, action="append", help=help_text + " (repeatable)")
        elif hints[f.name] is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        else:
            parser.add_argument(flag, dest=f.name, help=help_text)
    args = parser.parse_args(argv)

    values: dict[str, Any] = {}
    if args.config:
        loaded = yaml.safe_load(Path(args.config).read_text()) or {}
        if not isinstance(loaded, dict):
            parser.error(f"{args.config}: expected a mapping of config fields")
        unknown = set(loaded) - {f.name for f in dataclasses.fields(config_type)}
        if unknown:
            parser.error(f"{args.config}: unknown fields {sorted(unknown)}")
        values.update(loaded)
    for f in dataclasses.fields(config_type):
        env = os.environ.get(f"GRASPLING_{f.name.upper()}")
        if env is not None:
            values[f.name] = env
        flag_value = getattr(args, f.name)
        if flag_value is not None:
            values[f.name] = flag_value
    try:
        coerced = {name: _coerce(value, hints[name], name) for name, value in values.items()}
    except (ValueError, TypeError) as error:
        parser.error(str(error))
    return config_type(**coerced)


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

    bus_config = config.bus_config()
    session = _open_with_retry(bus_config, stopping)
    if session is None:
        return 1 if not stopping.was_set() else 0
    bus = Bus(session, config.namespace)

    def announce() -> None:
        bus.declare_alive(service, graspling.__version__)
        log.info(
            "%s %s up on %s (mode %s, connect %s, listen %s)",
            service,
            graspling.__version__,
            config.namespace,
            config.mode,
            ",".join(config.connect),
            ",".join(config.listen),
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
