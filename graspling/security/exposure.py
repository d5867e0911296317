"""Whether a router would be reachable from other machines, and whether its config keeps strangers out.

`graspling up` and `graspling router` refuse to listen on a non-loopback address with an open router
(no user/password authentication, no deny-by-default access control) unless told ``--insecure``.
"""

from __future__ import annotations

import ipaddress
import json
from pathlib import Path

LOCAL_TRANSPORTS = ("unixsock-stream", "unixpipe", "shm")  # no network address to reach from elsewhere


def endpoint_host(endpoint: str) -> str | None:
    """The host part of a zenoh endpoint (``tcp/127.0.0.1:7447`` -> ``127.0.0.1``); None for local transports."""
    protocol, _, address = endpoint.partition("/")
    if protocol in LOCAL_TRANSPORTS:
        return None
    address = address.split("?")[0].split("#")[0]
    host, _, _port = address.rpartition(":")
    return host.strip("[]") or address


def is_loopback(endpoint: str) -> bool:
    """Whether only this machine can reach ``endpoint`` (loopback address or local transport)."""
    host = endpoint_host(endpoint)
    if host is None:
        return True
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name or an interface: assume others can reach it


def exposed(endpoints: list[str]) -> list[str]:
    """The endpoints other machines could reach."""
    return [endpoint for endpoint in endpoints if not is_loopback(endpoint)]


def is_secure_router_config(path: str | None) -> bool:
    """Whether a zenoh router config file authenticates every client and denies by default.

    Secure means: ``transport/auth/usrpwd/dictionary_file`` is set and ``access_control`` is enabled with
    ``default_permission: "deny"`` (what :mod:`graspling.security.secrets` writes).
    """
    if not path or not Path(path).is_file():
        return False
    import zenoh  # only here: the checks above run without it

    config = zenoh.Config.from_file(path)
    dictionary = json.loads(config.get_json("transport/auth/usrpwd/dictionary_file") or "null")
    enabled = json.loads(config.get_json("access_control/enabled") or "false")
    default = json.loads(config.get_json("access_control/default_permission") or '"allow"')
    return bool(dictionary) and enabled is True and default == "deny"


def refusal(listen: list[str], router_config: str | None, insecure: bool) -> str | None:
    """The one-line reason to refuse this router, or None when it may start."""
    reachable = exposed(listen)
    if not reachable or insecure or is_secure_router_config(router_config):
        return None
    return (
        f"refusing to listen on {', '.join(reachable)} (reachable from other machines) with an open router: "
        "run it with --secure (docs/security.md), or pass --insecure if that network is yours alone"
    )
