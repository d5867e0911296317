"""Garbage and oversized samples cost the services (and the router) no lasting memory (issue 20, point 5).

The issue measured +106 MB in caregiver-sim, +78 MB in the router and +90 MB in kinect-sim after 30 MB
garbage samples, still there after a soak. Here a router, kinect-sim (a ``world/state`` subscriber) and
caregiver-sim (an ``icub/right_arm/state`` subscriber) run as their own processes; the test publishes
20 samples of 30 MB on each key, and each process's resident memory, once settled, must have grown by at
most ``MAX_GROWTH_MB``. Then it floods both keys with ~31 MB of garbage of legal size (random bytes just
under ``max_bytes``), again and again: each flood grows zenoh's own buffers by ~20 MB per process until a
high-water mark (~40 MB, measured) that stays (malloc_trim frees nothing of it: the memory is held, not
merely cached by glibc). How many floods reach it depends on the machine's load (one to three here; a
flood may add nothing and the next ~20 MB), so the test floods until two floods in a
row add at most ``MAX_PLATEAU_FLOOD_MB`` to every process (at most ``MAX_GARBAGE_FLOODS`` floods), and the
high-water mark must stay under ``MAX_HIGH_WATER_MB``: a leak keeps growing with every flood and fails both.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest
import zenoh

from graspling.shared import keys
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.clients import KinectClient
from tests.conftest import free_port, graspling_cmd, stop_process
from tests.waiting import wait_for_answer, wait_for_port, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(400)]

MIB = 1024 * 1024
MAX_GROWTH_MB = 20.0
BIG_SAMPLES = 20
BIG_BYTES = 30 * MIB
LEGAL_GARBAGE = 496  # samples of random bytes just under each key's max_bytes, per flood
MAX_GARBAGE_FLOODS = 8
MAX_PLATEAU_FLOOD_MB = 5.0
MAX_HIGH_WATER_MB = 60.0


def spawn(args: list[str], log: Path) -> subprocess.Popen:  # type: ignore[type-arg]
    with log.open("ab") as out:
        return subprocess.Popen(
            graspling_cmd(*args),
            stdout=out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )


def settled_rss_mb(process: psutil.Process, what: str) -> float:
    """The process's resident memory once it has stayed within 1 MB for 3 s (at most 60 s of waiting)."""
    readings: list[tuple[float, float]] = []

    def steady() -> float | None:
        now = time.monotonic()
        readings.append((now, process.memory_info().rss / MIB))
        recent = [rss for at, rss in readings if at >= now - 3.0]
        if now - readings[0][0] >= 3.0 and max(recent) - min(recent) < 1.0:
            return recent[-1]
        return None

    return wait_until(steady, 60, f"{what}'s memory to settle", interval_s=0.25)


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[tuple[str, dict[str, subprocess.Popen]]]:  # type: ignore[type-arg]
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    processes = {"router": spawn(["router", "--listen", endpoint], tmp_path / "router.log")}
    try:
        wait_for_port("127.0.0.1", port, 15, "the router", process=processes["router"])
        for service in ("kinect-sim", "caregiver-sim"):
            processes[service] = spawn(["run", service, "--connect", endpoint], tmp_path / f"{service}.log")
        yield endpoint, processes
    finally:
        for process in reversed(processes.values()):
            stop_process(process, 10)


def flood(bus: Bus, samples: list[bytes], repeat: int) -> None:
    """Publish each of ``samples`` ``repeat`` times on world/state and icub/right_arm/state, raw."""
    for key in (keys.WORLD_STATE, keys.ARM_STATE):
        publisher = bus.session.declare_publisher(
            key.under(bus.namespace), congestion_control=zenoh.CongestionControl.BLOCK
        )
        try:
            wait_until(lambda p=publisher: p.matching_status.matching, 10, f"a subscriber of {key.path}")
            for _ in range(repeat):
                for sample in samples:
                    publisher.put(sample)
        finally:
            publisher.undeclare()


def quiet(floods: list[dict[str, float]]) -> bool:
    """Whether these are two floods that each added at most ``MAX_PLATEAU_FLOOD_MB`` to every process."""
    return len(floods) == 2 and all(growth <= MAX_PLATEAU_FLOOD_MB for one in floods for growth in one.values())


def test_garbage_and_oversized_samples_leave_no_memory_behind(stack) -> None:  # type: ignore[no-untyped-def]
    endpoint, processes = stack
    bus = Bus.open(BusConfig(mode="client", connect=[endpoint]))
    rng = np.random.default_rng(20)
    try:
        wait_for_answer(lambda: KinectClient(bus).calibration(timeout_s=2.0), 90, "kinect-sim")
        wait_until(lambda: {"caregiver-sim", "kinect-sim"} <= {e["service"] for e in bus.alive()}, 60, "the tokens")
        watched = {name: psutil.Process(process.pid) for name, process in processes.items()}
        before = {name: settled_rss_mb(process, name) for name, process in watched.items()}
        flood(bus, [rng.integers(0, 256, BIG_BYTES, dtype=np.uint8).tobytes()], BIG_SAMPLES)
        after_big = {name: settled_rss_mb(process, name) for name, process in watched.items()}
        # garbage of legal size is decoded (and refused): floods until two in a row add (almost) nothing
        garbage = [rng.integers(0, 256, keys.ARM_STATE.max_bytes - 16, dtype=np.uint8).tobytes() for _ in range(8)]
        floods: list[dict[str, float]] = []  # each flood's growth per process
        settled = after_big
        while len(floods) < MAX_GARBAGE_FLOODS and not quiet(floods[-2:]):
            flood(bus, garbage, LEGAL_GARBAGE // len(garbage))
            previous, settled = settled, {name: settled_rss_mb(process, name) for name, process in watched.items()}
            floods.append({name: round(settled[name] - previous[name], 1) for name in before})
    finally:
        bus.close()
    big = {name: round(after_big[name] - before[name], 1) for name in before}
    high_water = {name: round(settled[name] - after_big[name], 1) for name in before}
    print(f"resident memory (MB) before {before}; growth: 30 MB samples {big}")
    print(f"growth: garbage floods {floods}, high-water mark {high_water}")
    for name, process in processes.items():
        assert process.poll() is None, f"{name} died"
    assert all(value <= MAX_GROWTH_MB for value in big.values()), big
    assert quiet(floods[-2:]), f"still growing after {len(floods)} floods: {floods}"
    assert all(value <= MAX_HIGH_WATER_MB for value in high_water.values()), high_water
