"""`graspling router`: zenoh's own router mode, run from zenoh-python (no zenohd binary is needed).

    graspling router --listen tcp/127.0.0.1:7447

Services connect to it as clients by explicit endpoint; multicast scouting stays off.
"""

from __future__ import annotations

import logging
import signal
import threading

import graspling
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.runner import setup_logging

log = logging.getLogger("graspling.router")


def run_router(listen: list[str], zenoh_config: str | None = None) -> int:
    """Serve as the bus's router until SIGINT / SIGTERM."""
    setup_logging("router")
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    config = BusConfig(mode="router", connect=[], listen=listen, zenoh_config=zenoh_config)
    with Bus.open(config) as bus:
        bus.declare_alive("router", graspling.__version__)
        log.info("router listening on %s", ", ".join(listen))
        stopping.wait()
    log.info("router stopped")
    return 0
