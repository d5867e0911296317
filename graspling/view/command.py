"""``graspling view``: serve the live, read-only view of every robot on the bus.

    graspling view                                  # http://127.0.0.1:8765/
    graspling view --port 9000 --ns graspling       # another port; the robots under another namespace
    graspling view --zenoh-config .graspling/secrets/observer.json5   # a secure bus: the observer reads
    graspling view --host 0.0.0.0                   # for other machines too (the page only reads)

The page shows, per robot namespace (the bus's own and each ``<ns>/simN``): the depth image, the cloud
with the featurizer's box and the reach's goal in 3-D beside the arm, hand and objects, the taxels on a
hand map and the coordinator's status, tallies, learning curve and cross-validation tables. Exit codes:
0 stopped by Ctrl-C or SIGTERM, 1 no bus or the port cannot be served (in use), 2 bad arguments or the
browser libraries are missing.
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket
import sys
import threading
from types import FrameType

from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.session import no_session_message

DEFAULT_PORT = 8765
DISCOVERY_PERIOD_S = 3.0  # how often the view looks for robots that came up


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling view", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_bus_arguments(parser)
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1, this machine)")
    return parser


def _cannot_serve(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be listened on (in use, no such address), or None: said before anything
    starts, in one line, rather than by the web server after the bus is open."""
    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind((host, port))
    except OSError as error:
        return error.strerror or str(error)
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import uvicorn
    import zenoh

    from graspling.shared.bus import Bus
    from graspling.view.app import create_app, missing_vendor
    from graspling.view.watch import Watch

    missing = missing_vendor()
    if missing:
        print(f"graspling view: missing {', '.join(missing)}; deploy/setup.sh installs them", file=sys.stderr)
        return 2
    problem = _cannot_serve(args.host, args.port)
    if problem:
        print(f"graspling view: cannot serve on {args.host}:{args.port}: {problem}", file=sys.stderr)
        return 1
    config = bus_config_from(args)
    try:
        bus = Bus.open(config)
    except zenoh.ZError as error:
        print(f"graspling view: {no_session_message(config, error)}", file=sys.stderr)
        return 1
    stop = threading.Event()
    watch = Watch(bus)

    def discover() -> None:
        while not stop.is_set():
            try:
                watch.refresh()
            except Exception as error:  # a bus hiccup: the next round tries again
                logging.getLogger("graspling.view").debug("robot discovery: %s", error)
            stop.wait(DISCOVERY_PERIOD_S)

    finder = threading.Thread(target=discover, name="view-discovery", daemon=True)
    finder.start()
    server = uvicorn.Server(uvicorn.Config(create_app(watch), host=args.host, port=args.port, log_level="warning"))

    def stop_serving(signum: int, frame: FrameType | None) -> None:
        server.should_exit = True

    signal.signal(signal.SIGTERM, stop_serving)
    print(f"graspling view: serving http://{args.host}:{args.port}/ (namespace {config.namespace})", file=sys.stderr)
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        finder.join(timeout=DISCOVERY_PERIOD_S + 1.0)
        bus.close()
    return 0 if server.started or server.should_exit else 1
