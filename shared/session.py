"""How a process joins the bus: its :class:`BusConfig` (flags, environment, a zenoh file) and the session.

    from graspling.shared.session import BusConfig, open_session
    session = open_session(BusConfig(connect=["tcp/127.0.0.1:7447"]))

:mod:`graspling.shared.bus` builds on it (and re-exports these names, where most code imports them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from dataclasses import dataclass
from typing import Any

import zenoh

from graspling.shared import guards, keys
from graspling.shared.config import setting

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


@dataclass
class BusConfig:
    """How a process joins the bus. Every graspling command takes these as flags (see
    :func:`graspling.shared.config.add_bus_arguments`); the last two are set in code or YAML only."""

    namespace: str = setting(
        keys.DEFAULT_NAMESPACE, "key prefix; a second simulated robot uses graspling/sim2", aliases=("--ns",)
    )
    mode: str = setting(
        "client", "zenoh mode: client reaches everything through a router", choices=("client", "peer", "router")
    )
    connect: list[str] = setting(
        default_factory=lambda: [DEFAULT_ROUTER],
        help=f"endpoint(s) to connect to (default {DEFAULT_ROUTER}; comma-separated in env)",
        metavar="ENDPOINT",
    )
    listen: list[str] = setting(
        default_factory=list, help="endpoint(s) to listen on (peer and router mode)", metavar="ENDPOINT"
    )
    zenoh_config: str | None = setting(
        None, "zenoh json5 file applied first; the flags above override it where given (not their defaults)"
    )
    multicast: bool = setting(False, "multicast scouting: off, so runs are deterministic, Docker-friendly", flag=False)
    open_timeout_s: float = setting(10.0, "s to keep trying to reach the router when opening", flag=False)


_FILE_SETTINGS = {"mode": "mode", "connect": "connect/endpoints", "listen": "listen/endpoints"}


def resolved(config: BusConfig) -> BusConfig:
    """``config`` with the file's own mode and endpoints where ``config`` leaves them at their defaults.

    Flags, environment and code override the file, but a default does not: a file that names its router
    (a secure identity's config) is not pointed back at the default 127.0.0.1:7447 because no --connect
    was given. A value given that equals the default does not override the file either.
    """
    if not config.zenoh_config:
        return config
    conf, blank, default = zenoh.Config.from_file(config.zenoh_config), zenoh.Config(), BusConfig()
    taken: dict[str, Any] = {}
    for field_name, path in _FILE_SETTINGS.items():
        own = conf.get_json(path)
        if getattr(config, field_name) == getattr(default, field_name) and own != blank.get_json(path):
            value = json.loads(own)
            if field_name == "mode" or isinstance(value, list):  # per-mode endpoint maps: left to the flags
                taken[field_name] = value
    return dataclasses.replace(config, **taken) if taken else config


def zenoh_config(config: BusConfig) -> zenoh.Config:
    """The zenoh.Config for a BusConfig: file first, then mode, endpoints, scouting off (see :func:`resolved`)."""
    config = resolved(config)
    conf = zenoh.Config.from_file(config.zenoh_config) if config.zenoh_config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(config.mode))
    conf.insert_json5("connect/endpoints", json.dumps(config.connect))
    conf.insert_json5("listen/endpoints", json.dumps(config.listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(config.multicast))
    if config.mode == "client":
        # A client without a router keeps retrying instead of failing at once, so a service started
        # before the router (compose, `up`) joins as soon as the router is there.
        conf.insert_json5("connect/timeout_ms", json.dumps(int(config.open_timeout_s * 1000)))
    if json.loads(conf.get_json("transport/link/rx/max_message_size")) == guards.ZENOH_DEFAULT_MAX_MESSAGE_BYTES:
        conf.insert_json5("transport/link/rx/max_message_size", json.dumps(guards.MAX_MESSAGE_BYTES))
    return conf


def open_session(config: BusConfig) -> zenoh.Session:
    """Open a zenoh session for ``config``; raises zenoh.ZError when the router can't be reached."""
    session = zenoh.open(zenoh_config(config))
    guards.remember_endpoints(session, config.connect)
    return session


def no_session_message(config: BusConfig, error: Exception) -> str:
    """The one line to show when :func:`open_session` failed for ``config``. zenoh says the same for a
    router that is not there and one that refused the credentials, so the line asks about both when a
    config file (credentials) was given, and names the credentials a secure router wants when none was."""
    reason = str(error).split(" at /")[0]  # zenoh's source location helps nobody here
    where = tried_endpoints(config)
    if config.zenoh_config:
        question = f"is a router at {where}, and does it admit the credentials in {config.zenoh_config}?"
    else:
        question = (
            f"is a router at {where}? `graspling up` starts one; "
            "one started with --secure admits only clients given --zenoh-config FILE"
        )
    return f"cannot open the bus ({question}): {reason}"


def tried_endpoints(config: BusConfig) -> str:
    """The router endpoints a session for ``config`` connects to (its config file's, unless flags say
    otherwise), comma-separated."""
    with contextlib.suppress(zenoh.ZError, ValueError):  # an unreadable file: its own error says so
        config = resolved(config)
    return ", ".join(config.connect) or DEFAULT_ROUTER
