"""The one set of bus flags every graspling command takes (as zenoh's examples share one helper)."""

from __future__ import annotations

import argparse
import os

from graspling.shared import keys
from graspling.shared.bus import DEFAULT_ROUTER, BusConfig


def _env_list(name: str, default: list[str]) -> list[str]:
    value = os.environ.get(name)
    return [item for item in value.split(",") if item] if value else default


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --mode, --connect, --listen, --ns and --zenoh-config (each also from GRASPLING_* env)."""
    group = parser.add_argument_group("bus")
    group.add_argument(
        "--mode",
        default=os.environ.get("GRASPLING_MODE", "client"),
        choices=["client", "peer", "router"],
        help="zenoh mode [env GRASPLING_MODE]",
    )
    group.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER}) [env GRASPLING_CONNECT, comma-separated]",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable) [env GRASPLING_LISTEN]",
    )
    group.add_argument(
        "--ns",
        default=os.environ.get("GRASPLING_NAMESPACE", keys.DEFAULT_NAMESPACE),
        help="key namespace, e.g. graspling/sim2 [env GRASPLING_NAMESPACE]",
    )
    group.add_argument(
        "--zenoh-config",
        default=os.environ.get("GRASPLING_ZENOH_CONFIG"),
        help="zenoh json5 file applied first [env GRASPLING_ZENOH_CONFIG]",
    )


def bus_config_from(args: argparse.Namespace) -> BusConfig:
    """The BusConfig the parsed bus flags describe."""
    return BusConfig(
        mode=args.mode,
        connect=args.connect or _env_list("GRASPLING_CONNECT", [DEFAULT_ROUTER]),
        listen=args.listen or _env_list("GRASPLING_LISTEN", []),
        namespace=args.ns,
        zenoh_config=args.zenoh_config,
    )
