"""`graspling bench view`: what the live view costs the stack — its CPU and the camera's rate, page open or not.

    graspling bench view --json                       # its own `graspling up`, 4 rounds of 20 s each way
    graspling bench view --seconds 30 --rounds 3 --json

Starts `graspling up` on a free port (its own namespace), subscribes to ``kinect/points`` as `bus hz` would
(so the camera streams at 30 Hz throughout) and places an object every ``--place-every-s``, then alternates
windows without the view and with `graspling view` running and its page open in a headless Chromium (the
system's; see :mod:`graspling.view.browser`): none/open in one round and open/none in the next, so that a
drift of the machine falls on both. In each window it takes the CPU time of every process of the stack
(the router and each service, psutil) and counts ``kinect/points`` (its rate from the publisher's stamps,
frames lost from its ``seq``). The view's own server and the browser are reported apart: they are the
watcher, not the stack.

``--json`` prints ``{"figures": {...}}``: ``stack_cpu_pct`` (none, open: mean % of one core),
``stack_cpu_ratio`` (open / none), ``kinect_points`` (per state: rate_hz, lost), ``view_cpu_pct``,
``browser_cpu_pct`` and ``rounds`` (each window's figures).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import psutil

from graspling.bench.bus import free_port, stop_child
from graspling.bench.soak import KeyCount, Placer, key_figures, own_stack, stack_processes, wait_alive
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.services import always_on

VIEW_TIMEOUT_S = 60.0  # s for the view server to answer, and for the page to show its first depth image
PLACE_EVERY_S = 6.0  # an object placed this often: a scene that changes about as often as in a run


def _cpu_seconds(processes: list[psutil.Process]) -> float:
    total = 0.0
    for process in processes:
        try:
            times = process.cpu_times()
            total += times.user + times.system
        except psutil.Error:
            continue
    return total


def _browser_processes() -> list[psutil.Process]:
    """Playwright's driver among this process's children, and the Chromium it runs."""
    found = []
    for child in psutil.Process().children():
        try:
            if "playwright" in " ".join(child.cmdline()):
                found += [child, *child.children(recursive=True)]
        except psutil.Error:
            continue
    return found


class PointsCount:
    """kinect/points counted while a window is open."""

    def __init__(self, bus: Bus) -> None:
        self.count: KeyCount | None = None
        self.subscription = bus.subscribe(keys.KINECT_POINTS, self._keep)
        self._dropped_at_start = 0

    def _keep(self, frame: m.PointCloudFrame) -> None:
        count = self.count
        if count is not None:
            count.add(frame.stamp)

    def start(self) -> None:
        self._dropped_at_start = self.subscription.stats.dropped
        self.count = KeyCount(keys.KINECT_POINTS.path, keys.KINECT_POINTS.rate_hz)

    def stop(self, seconds: float) -> dict[str, Any]:
        count, self.count = self.count, None
        assert count is not None
        count.lost = self.subscription.stats.dropped - self._dropped_at_start
        return key_figures(count, seconds)


def _window(
    seconds: float, stack: list[psutil.Process], watchers: dict[str, list[psutil.Process]], points: PointsCount
) -> dict[str, Any]:
    """One measuring window: CPU of the stack and of each watcher (% of one core), kinect/points."""
    began = time.monotonic()
    stack_before = _cpu_seconds(stack)
    watchers_before = {name: _cpu_seconds(processes) for name, processes in watchers.items()}
    points.start()
    time.sleep(seconds)  # a benchmark's measuring window: the time over which CPU and frames are counted
    took = time.monotonic() - began
    frames = points.stop(took)
    return {
        "stack_cpu_pct": round(100 * (_cpu_seconds(stack) - stack_before) / took, 1),
        **{
            f"{name}_cpu_pct": round(100 * (_cpu_seconds(watchers[name]) - before) / took, 1)
            for name, before in watchers_before.items()
        },
        "kinect_points_hz": frames["rate_hz"],
        "kinect_points_lost": frames["lost"],
    }


def _wait_view(url: str, view: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + VIEW_TIMEOUT_S
    while time.monotonic() < deadline:
        if view.poll() is not None:
            raise SystemExit(f"graspling bench view: graspling view exited with code {view.returncode}")
        try:
            with urllib.request.urlopen(f"{url}api/robots", timeout=2.0) as answer:
                if answer.status == 200:
                    return
        except OSError:
            time.sleep(0.2)  # not listening yet
    raise SystemExit(f"graspling bench view: the view at {url} did not answer within {VIEW_TIMEOUT_S:g} s")


def _start_view(endpoint: str, namespace: str) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    command = [sys.executable, "-m", "graspling", "view", "--port", str(port), "--connect", endpoint, "--ns", namespace]
    view = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    url = f"http://127.0.0.1:{port}/"
    try:
        _wait_view(url, view)
    except BaseException:
        stop_child(view)
        raise
    return view, url


def measure(endpoint: str, namespace: str, up_pid: int, options: argparse.Namespace) -> dict[str, Any]:
    """The rounds, with the stack of ``up_pid`` alive at ``endpoint``."""
    from playwright.sync_api import sync_playwright

    from graspling.view.browser import launch

    bus = Bus.open(BusConfig(connect=[endpoint], namespace=namespace, open_timeout_s=30.0))
    placer = None
    try:
        wait_alive(bus, {entry.name for entry in always_on()}, None)
        stack = list(stack_processes(endpoint, up_pid).values())
        points = PointsCount(bus)  # the camera streams in every window, as under `bus hz kinect/points`
        placer = Placer(bus, options.place_every_s) if options.place_every_s > 0 else None
        rounds: list[dict[str, Any]] = []
        with sync_playwright() as playwright:
            browser = launch(playwright)
            for index in range(options.rounds):
                order = ("none", "open") if index % 2 == 0 else ("open", "none")
                for state in order:
                    if state == "none":  # no view at all: neither its server nor a page
                        figures = _window(options.seconds, stack, {}, points)
                    else:
                        view, url = _start_view(endpoint, namespace)
                        page = browser.new_page(viewport={"width": 1400, "height": 1000})
                        try:
                            page.goto(url)
                            page.wait_for_function(
                                "() => document.querySelector('img.depth')?.naturalWidth > 0",
                                timeout=VIEW_TIMEOUT_S * 1000,
                            )
                            watchers = {"view": [psutil.Process(view.pid)], "browser": _browser_processes()}
                            figures = _window(options.seconds, stack, watchers, points)
                        finally:
                            page.close()
                            stop_child(view)
                    rounds.append({"round": index, "view": state, **figures})
            browser.close()
    finally:
        if placer is not None:
            placer.stop()
        bus.close()
    return summarise(rounds)


def summarise(rounds: list[dict[str, Any]]) -> dict[str, Any]:
    """The windows' figures, each state's mean, and the stack's CPU with the page open over without."""

    def mean(state: str, field: str) -> float:
        return round(statistics.fmean(r[field] for r in rounds if r["view"] == state), 2)

    without, opened = mean("none", "stack_cpu_pct"), mean("open", "stack_cpu_pct")
    return {
        "stack_cpu_pct": {"none": without, "open": opened},
        "stack_cpu_ratio": round(opened / without, 3) if without else None,
        "kinect_points": {
            state: {
                "rate_hz": mean(state, "kinect_points_hz"),
                "lost": sum(r["kinect_points_lost"] for r in rounds if r["view"] == state),
            }
            for state in ("none", "open")
        },
        "view_cpu_pct": mean("open", "view_cpu_pct"),
        "browser_cpu_pct": mean("open", "browser_cpu_pct"),
        "rounds": rounds,
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling bench view", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=20.0, help="s per window (20)")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of one window without and one with the view (4)")
    parser.add_argument(
        "--place-every-s",
        type=float,
        default=PLACE_EVERY_S,
        help=f"s between objects placed in every window, a scene that changes as in a run (0: none; {PLACE_EVERY_S:g})",
    )
    parser.add_argument("--json", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling bench view``."""
    options = build_parser().parse_args(argv)
    if options.seconds <= 0 or options.rounds < 1:
        raise SystemExit("graspling bench view: --seconds must be positive and --rounds at least 1")
    with tempfile.TemporaryDirectory(prefix="graspling-bench-view-") as folder, own_stack(Path(folder)) as stack:
        endpoint, namespace, up, _events = stack
        result = {"figures": measure(endpoint, namespace, up.pid, options)}
    if options.json:
        print(json.dumps(result, indent=2))
        return 0
    figures = result["figures"]
    cpu, points = figures["stack_cpu_pct"], figures["kinect_points"]
    ratio = figures["stack_cpu_ratio"]
    print(f"stack CPU: {cpu['none']} % without the view, {cpu['open']} % with the page open (ratio {ratio})")
    for state in ("none", "open"):
        print(f"kinect/points {state}: {points[state]['rate_hz']} Hz, {points[state]['lost']} lost")
    print(f"view server CPU: {figures['view_cpu_pct']} %, browser CPU (open): {figures['browser_cpu_pct']} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
