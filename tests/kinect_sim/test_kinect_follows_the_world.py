"""kinect-sim keeps following the world's scene_seq (issue 20, point 3), with the real icub-sim.

The world's ``scene_seq`` never goes back, so the camera ignores a state older than the newest it saw.
Alone, that rule let one stray ``world/state`` with a far-future ``scene_seq`` freeze the camera: every
real state after it looked old, and a snapshot for the next place handed out a frame of the stray scene.
Here icub-sim and kinect-sim run as their own processes on a router; the test publishes the stray, then
places an object, and the camera must show the place's scene within 5 s; then icub-sim is SIGKILLed and
restarted, and the camera must follow the new world's scenes as well.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.clients import KinectClient, WorldClient
from graspling.shared.errors import CallFailed, RpcError
from tests.conftest import graspling_cmd, stop_process
from tests.waiting import wait_for_answer, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(300)]

STRAY_JUMP = 10**12  # far beyond anything icub-sim counts (its counter starts from the wall clock in ms)


def start(service: str, endpoint: str, log_path: str) -> subprocess.Popen:  # type: ignore[type-arg]
    with open(log_path, "ab") as log:
        return subprocess.Popen(
            graspling_cmd("run", service, "--connect", endpoint, "--log-level", "info"),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )


@pytest.fixture
def world_and_camera(router_endpoint: str, tmp_path) -> Iterator[tuple[Bus, dict]]:  # type: ignore[no-untyped-def]
    bus = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    processes = {
        "icub-sim": start("icub-sim", router_endpoint, str(tmp_path / "icub-sim.log")),
        "kinect-sim": start("kinect-sim", router_endpoint, str(tmp_path / "kinect-sim.log")),
        "endpoint": router_endpoint,
        "logs": tmp_path,
    }
    try:
        wait_for_answer(lambda: WorldClient(bus).objects(timeout_s=2.0), 90, "icub-sim", process=processes["icub-sim"])
        wait_for_answer(
            lambda: KinectClient(bus).snapshot(0, wait_s=2.0), 90, "a first frame", process=processes["kinect-sim"]
        )
        yield bus, processes
    finally:
        bus.close()
        for name in ("kinect-sim", "icub-sim"):
            stop_process(processes[name], timeout_s=10.0)


def place_and_snapshot(bus: Bus, obj: str, x: float, y: float) -> tuple[m.PlaceReply, m.PointCloudFrame]:
    """Place ``obj`` and take a snapshot showing the place's scene, asked for within 5 s."""
    placed = WorldClient(bus).place(obj, x, y)
    frame = KinectClient(bus).snapshot(placed.scene_seq, wait_s=5.0, timeout_s=7.0)
    return placed, frame


def object_seen_at(bus: Bus, frame: m.PointCloudFrame, x: float, y: float) -> int:
    """How many of the frame's points lie within 4 cm (x, y) of the object's place, above the table."""
    truth = KinectClient(bus).true_calibration().matrix
    points = frame.points.reshape(-1, 3)
    points = points[np.isfinite(points[:, 2])] @ truth[:3, :3].T + truth[:3, 3]
    table_top = np.percentile(points[:, 2], 50)  # most of what the camera sees is the table top
    near = (np.abs(points[:, 0] - x) < 0.04) & (np.abs(points[:, 1] - y) < 0.04) & (points[:, 2] > table_top + 0.02)
    return int(near.sum())


def publish_stray(bus: Bus) -> int:
    """One world/state like the world's newest, but with a far-future scene_seq; its scene_seq."""
    newest: list[m.WorldState] = []
    subscription = bus.subscribe(keys.WORLD_STATE, newest.append)
    try:
        state = wait_until(lambda: newest and newest[-1], 10, "a world/state to copy")
    finally:
        subscription.close()
    stray = dataclasses.replace(state, seq=state.seq + 1, scene_seq=state.scene_seq + STRAY_JUMP)
    publisher = bus.publisher(keys.WORLD_STATE)
    wait_until(publisher.has_subscribers, 10, "kinect-sim's world/state subscription")
    publisher.put(stray)
    publisher.close()
    return stray.scene_seq


def test_a_stray_far_future_state_does_not_freeze_the_camera(world_and_camera) -> None:  # type: ignore[no-untyped-def]
    bus, processes = world_and_camera
    obj = WorldClient(bus).objects().objects[0].name
    placed, frame = place_and_snapshot(bus, obj, -0.32, 0.10)
    assert frame.scene_seq == placed.scene_seq
    stray = publish_stray(bus)
    placed, frame = place_and_snapshot(bus, obj, -0.38, 0.20)
    assert frame.scene_seq != stray, "the camera shows the stray state's scene: it froze on it"
    assert frame.scene_seq == placed.scene_seq
    assert object_seen_at(bus, frame, -0.38, 0.20) > 50, "the frame does not show the object at its new place"
    log = (processes["logs"] / "kinect-sim.log").read_text()
    assert f"world/state of scene {stray} ignored" in log


def test_a_restarted_icub_sim_is_followed(world_and_camera) -> None:  # type: ignore[no-untyped-def]
    bus, processes = world_and_camera
    obj = WorldClient(bus).objects().objects[0].name
    placed, frame = place_and_snapshot(bus, obj, -0.32, 0.10)
    assert frame.scene_seq == placed.scene_seq
    before = placed.scene_seq
    processes["icub-sim"].send_signal(signal.SIGKILL)
    processes["icub-sim"].wait(10)
    processes["icub-sim"] = start("icub-sim", processes["endpoint"], str(processes["logs"] / "icub-sim.log"))
    wait_for_answer(
        lambda: WorldClient(bus).objects(timeout_s=2.0),
        90,
        "the restarted icub-sim",
        retry_on=(CallFailed, RpcError),
        process=processes["icub-sim"],
    )
    placed, frame = place_and_snapshot(bus, obj, -0.38, 0.20)
    assert placed.scene_seq != before
    assert frame.scene_seq == placed.scene_seq
    assert object_seen_at(bus, frame, -0.38, 0.20) > 50
