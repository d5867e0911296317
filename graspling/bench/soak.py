"""`graspling bench soak`: the stack left running — its rates, lost frames, memory growth and restarts.

    graspling bench soak --seconds 600 --json          # starts `graspling up` on a free port, own namespace
    graspling bench soak --seconds 20 --no-load --json # the short form a test runs
    graspling bench soak --use-running --connect tcp/127.0.0.1:7447 --seconds 120 --json

Watches every publication of the key table for ``--seconds`` (samples, rate from the publishers' stamps,
frames lost from their ``seq``, malformed samples), samples the resident memory (RSS, psutil) of every
process of the stack — the router and each service — every ``--sample-s``, and counts restarts: from
`up --json`'s ``exited`` / ``restarted`` events when it started `up` itself, from a service's process id
changing between samples with ``--use-running``. Memory is compared between the end of the warm-up (the
first 60 s, or 20 % of a shorter run: imports, the first renders and the caches filling are not a leak)
and the end. With the light load (on by default for its own stack, ``--load`` with ``--use-running``: a
running experiment does not want objects moved under it) an object is placed now and then through
``world/place``, so world/state and the camera see the changes a real run makes.

``--json`` prints ``{"figures": {...}}``: ``keys`` (per key: rate_hz, arrival_rate_hz, declared_hz,
samples, lost, malformed), ``services`` (per process: rss_warmup_mb, rss_end_mb, rss_peak_mb, growth_pct,
restarts) and the totals ``lost``, ``malformed``, ``restarts``, ``places``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import psutil

from graspling.bench.bus import free_port, stop_child
from graspling.shared import keys, workspace
from graspling.shared.bus import Bus, BusConfig, Subscription
from graspling.shared.clients import WorldClient
from graspling.shared.errors import CallFailed, RpcError
from graspling.shared.keys import Kind
from graspling.shared.services import always_on

STACK_TIMEOUT_S = 240.0  # s for `graspling up` to bring every service alive on a busy machine
WARMUP_MAX_S = 60.0  # memory is compared from here on (imports, first renders and caches are not a leak)
WARMUP_FRACTION = 0.2  # ... or from this fraction of a shorter run
SAMPLE_S = 5.0  # s between RSS samples
PLACE_EVERY_S = 15.0  # s between placements of the light load
SOAK_NAMESPACE = "graspling-soak"
MB = 1e6


def warmup_seconds(seconds: float) -> float:
    """Where the warm-up ends: the first 60 s, or 20 % of a run too short for that."""
    return min(WARMUP_MAX_S, WARMUP_FRACTION * seconds)


# ------------------------------------------------------------------------------------ figure arithmetic


@dataclass
class KeyCount:
    """What the watch saw of one publication."""

    path: str
    declared_hz: float | None
    samples: int = 0
    first_stamp: float | None = None
    last_stamp: float | None = None
    lost: int = 0  # gaps in the publishers' seq
    malformed: int = 0

    def add(self, stamp: float) -> None:
        """One more sample, published at ``stamp``."""
        self.samples += 1
        self.first_stamp = stamp if self.first_stamp is None else min(self.first_stamp, stamp)
        self.last_stamp = stamp if self.last_stamp is None else max(self.last_stamp, stamp)


def key_figures(count: KeyCount, seconds: float) -> dict[str, Any]:
    """A publication's figures: rate from the publishers' stamps ((n - 1) / span), arrivals per second."""
    span = (count.last_stamp - count.first_stamp) if count.first_stamp is not None and count.last_stamp else 0.0
    rate = (count.samples - 1) / span if count.samples > 1 and span > 0 else None
    return {
        "rate_hz": None if rate is None else round(rate, 2),
        "arrival_rate_hz": round(count.samples / seconds, 2) if seconds > 0 else 0.0,
        "declared_hz": count.declared_hz,
        "samples": count.samples,
        "lost": count.lost,
        "malformed": count.malformed,
    }


def rss_figures(samples: list[tuple[float, int]], warmup_s: float) -> dict[str, Any]:
    """One process's memory from ``(s since the start, RSS bytes)`` samples, oldest first.

    The warm-up figure is the first sample at or after ``warmup_s`` (the last one if none is), the end
    figure the last sample; growth is their difference in % of the warm-up figure.
    """
    if not samples:
        return {"rss_warmup_mb": None, "rss_end_mb": None, "rss_peak_mb": None, "growth_pct": None}
    warm = next((rss for t, rss in samples if t >= warmup_s), samples[-1][1])
    end = samples[-1][1]
    return {
        "rss_warmup_mb": round(warm / MB, 1),
        "rss_end_mb": round(end / MB, 1),
        "rss_peak_mb": round(max(rss for _t, rss in samples) / MB, 1),
        "growth_pct": round((end - warm) / warm * 100, 1) if warm else None,
    }


def restarts_from_events(events: list[dict[str, Any]]) -> dict[str, int]:
    """Restarts per service from `up --json` events (each ``restarted`` follows an ``exited``)."""
    counts: dict[str, int] = {}
    for event in events:
        if event.get("event") == "restarted":
            counts[event["service"]] = counts.get(event["service"], 0) + 1
    return counts


def restarts_from_pids(pids: dict[str, list[int]]) -> dict[str, int]:
    """Restarts per service seen as a new process id between samples."""
    return {name: len(set(seen)) - 1 for name, seen in pids.items() if seen}


def figures(
    counts: list[KeyCount],
    seconds: float,
    memory: dict[str, list[tuple[float, int]]],
    restarts: dict[str, int],
    places: dict[str, int],
) -> dict[str, Any]:
    """The bench's ``figures``: per key, per service, and the totals."""
    warmup = warmup_seconds(seconds)
    services = {name: {**rss_figures(memory[name], warmup), "restarts": restarts.get(name, 0)} for name in memory}
    return {
        "seconds": round(seconds, 1),
        "warmup_s": round(warmup, 1),
        "keys": {count.path: key_figures(count, seconds) for count in counts},
        "services": services,
        "lost": sum(count.lost for count in counts),
        "malformed": sum(count.malformed for count in counts),
        "restarts": sum(restarts.values()),
        "places": places,
    }


# -------------------------------------------------------------------------------------------- watching


class Watch:
    """Every publication of the key table, counted as it arrives."""

    def __init__(self, bus: Bus) -> None:
        self.counts: list[KeyCount] = []
        self._subscriptions: list[Subscription[Any]] = []
        self._lock = threading.Lock()
        for key in keys.ALL:
            if key.kind is Kind.PUB:
                count = KeyCount(key.path, key.rate_hz)
                self.counts.append(count)
                self._subscriptions.append(bus.subscribe(key, functools.partial(self._keep, count)))

    def _keep(self, count: KeyCount, message: Any) -> None:
        stamp = getattr(message, "stamp", None)
        with self._lock:
            count.add(stamp if isinstance(stamp, float) else time.time())

    def close(self) -> list[KeyCount]:
        """Stop watching; the counts, with each subscription's lost and malformed samples."""
        for count, subscription in zip(self.counts, self._subscriptions, strict=True):
            subscription.close()
            count.lost, count.malformed = subscription.stats.dropped, subscription.stats.malformed
        return self.counts


def stack_processes(endpoint: str, up_pid: int | None) -> dict[str, psutil.Process]:
    """The stack's processes by service name ("router" for the router): `up`'s children, or with no `up`
    of ours, every graspling process whose command line names the endpoint."""
    if up_pid is not None:
        candidates = psutil.Process(up_pid).children()
    else:
        candidates = [p for p in psutil.process_iter() if _cmdline_has(p, endpoint)]
    found: dict[str, psutil.Process] = {}
    for process in candidates:
        try:
            cmdline = process.cmdline()
            if process.status() == psutil.STATUS_ZOMBIE:
                continue
        except psutil.Error:
            continue
        if "--router" in cmdline or ("graspling" in cmdline and "router" in cmdline):
            found["router"] = process
        elif "run" in cmdline and cmdline.index("run") + 1 < len(cmdline):
            found[cmdline[cmdline.index("run") + 1]] = process
    return found


def _cmdline_has(process: psutil.Process, text: str) -> bool:
    try:
        return text in " ".join(process.cmdline())
    except psutil.Error:
        return False


class MemorySampler:
    """RSS of every process of the stack, every few seconds, on a thread of its own."""

    def __init__(self, endpoint: str, up_pid: int | None, began: float, sample_s: float) -> None:
        self.memory: dict[str, list[tuple[float, int]]] = {}
        self.pids: dict[str, list[int]] = {}
        self._endpoint, self._up_pid, self._began, self._sample_s = endpoint, up_pid, began, sample_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-rss", daemon=True)
        self._thread.start()

    def sample(self) -> None:
        now = time.monotonic() - self._began
        for name, process in stack_processes(self._endpoint, self._up_pid).items():
            try:
                rss = int(process.memory_info().rss)
            except psutil.Error:
                continue  # it ended between the listing and the look: the next sample sees its successor
            self.memory.setdefault(name, []).append((now, rss))
            self.pids.setdefault(name, []).append(process.pid)

    def _run(self) -> None:
        self.sample()
        while not self._stop.wait(self._sample_s):
            self.sample()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sample()  # the end figure is taken at the end


class Placer:
    """The light load: a catalog object placed at a random pose of the workspace now and then."""

    def __init__(self, bus: Bus, every_s: float, seed: int = 0) -> None:
        self.placed = {"ok": 0, "failed": 0}
        self._world = WorldClient(bus)
        self._every_s = every_s
        self._random = random.Random(seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-place", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        names: list[str] = []
        while not self._stop.wait(self._every_s):
            try:
                names = names or [o.name for o in self._world.objects().objects if o.set == "training"]
                self._world.place(
                    self._random.choice(names),
                    self._random.uniform(*workspace.RANDOM_X_M),
                    self._random.uniform(*workspace.RANDOM_Y_M),
                    self._random.uniform(*workspace.RANDOM_YAW_RAD),
                )
                self.placed["ok"] += 1
            except (CallFailed, RpcError, IndexError):
                self.placed["failed"] += 1  # icub-sim restarting, say: the soak goes on

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


# ------------------------------------------------------------------------------------------- the stack


class UpEvents:
    """`up --json`'s events, read from its stdout on a thread as they come."""

    def __init__(self, stream: IO[str]) -> None:
        self.events: list[dict[str, Any]] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), name="soak-up-events", daemon=True)
        self._thread.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            if line.startswith("{"):
                try:
                    self.events.append(json.loads(line))
                except json.JSONDecodeError:
                    continue


@contextmanager
def own_stack(log_dir: Path) -> Iterator[tuple[str, str, subprocess.Popen[str], UpEvents]]:
    """`graspling up` on a free port in its own namespace, logs in ``log_dir``; (endpoint, namespace, up, events)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "graspling", "up", "--connect", endpoint, "--ns", SOAK_NAMESPACE, "--json"]
    up = subprocess.Popen(
        [*command, "--log-dir", str(log_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    assert up.stdout is not None
    try:
        yield endpoint, SOAK_NAMESPACE, up, UpEvents(up.stdout)
    finally:
        stop_child(up, grace_s=30)


def wait_alive(bus: Bus, services: set[str], up: subprocess.Popen[str] | None) -> None:
    """Wait until every service's liveliness token is visible; SystemExit naming the missing ones."""
    deadline = time.monotonic() + STACK_TIMEOUT_S
    alive: set[str] = set()
    while time.monotonic() < deadline:
        if up is not None and up.poll() is not None:
            raise SystemExit(f"graspling bench soak: graspling up exited with code {up.returncode}")
        alive = {entry["service"] for entry in bus.alive(timeout_s=0.5)}
        if services <= alive:
            return
    missing = ", ".join(sorted(services - alive))
    raise SystemExit(f"graspling bench soak: {missing} not alive within {STACK_TIMEOUT_S:g} s")


def soak(
    bus: Bus, endpoint: str, up: subprocess.Popen[str] | None, events: UpEvents | None, options: argparse.Namespace
) -> dict[str, Any]:
    """Watch the stack for ``options.seconds``; the figures."""
    wait_alive(bus, {entry.name for entry in always_on()}, up)
    began = time.monotonic()
    watch = Watch(bus)
    sampler = MemorySampler(endpoint, up.pid if up is not None else None, began, options.sample_s)
    placer = Placer(bus, options.place_every_s) if options.load else None
    try:
        deadline = began + options.seconds
        while (left := deadline - time.monotonic()) > 0:
            if up is not None and up.poll() is not None:
                raise SystemExit(f"graspling bench soak: graspling up exited with code {up.returncode}")
            time.sleep(min(left, 1.0))
    finally:
        seconds = time.monotonic() - began
        if placer is not None:
            placer.stop()
        sampler.stop()
        counts = watch.close()
    restarts = restarts_from_events(events.events) if events is not None else restarts_from_pids(sampler.pids)
    places = placer.placed if placer is not None else {"ok": 0, "failed": 0}
    result: dict[str, Any] = {"figures": figures(counts, seconds, sampler.memory, restarts, places)}
    if events is not None:
        result["events"] = [e for e in events.events if e.get("event") in ("exited", "restarted")]
    return result


def run_bench(options: argparse.Namespace) -> dict[str, Any]:
    """Soak a running stack, or one started here for the purpose."""
    if options.use_running:
        with Bus.open(BusConfig(connect=[options.connect], namespace=options.ns, open_timeout_s=30.0)) as bus:
            return soak(bus, options.connect, None, None, options)
    with tempfile.TemporaryDirectory(prefix="graspling-bench-soak-") as folder, own_stack(Path(folder)) as stack:
        endpoint, namespace, up, events = stack
        bus = Bus.open(BusConfig(connect=[endpoint], namespace=namespace, open_timeout_s=30.0))
        with bus:
            return soak(bus, endpoint, up, events, options)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling bench soak", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=600.0, help="s to watch after the stack is up (600)")
    parser.add_argument("--sample-s", type=float, default=SAMPLE_S, help=f"s between RSS samples ({SAMPLE_S:g})")
    parser.add_argument(
        "--load",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="place an object now and then (default: on for its own stack, off with --use-running)",
    )
    parser.add_argument("--place-every-s", type=float, default=PLACE_EVERY_S, help="s between placements")
    parser.add_argument("--use-running", action="store_true", help="soak the stack at --connect / --ns")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="with --use-running: the router")
    parser.add_argument("--ns", default="graspling", help="with --use-running: the namespace")
    parser.add_argument("--json", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling bench soak``."""
    options = build_parser().parse_args(argv)
    if options.seconds <= 0 or options.sample_s <= 0:
        raise SystemExit("graspling bench soak: --seconds and --sample-s must be positive")
    if options.load is None:
        options.load = not options.use_running
    result = run_bench(options)
    if options.json:
        print(json.dumps(result, indent=2))
        return 0
    figures_ = result["figures"]
    for path, entry in figures_["keys"].items():
        print(f"{path:<24} {entry['rate_hz'] or 0:>7.1f} Hz  {entry['samples']:>7} samples  {entry['lost']} lost")
    for name, entry in figures_["services"].items():
        print(
            f"{name:<24} {entry['rss_warmup_mb']} -> {entry['rss_end_mb']} MB ({entry['growth_pct']} %), "
            f"{entry['restarts']} restarts"
        )
    print(f"lost {figures_['lost']}, malformed {figures_['malformed']}, restarts {figures_['restarts']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
