"""The real kinect-sim and featurizer services together, over a real bus: the test is the router and the
world (it publishes ``world/state`` and answers ``world/geometry`` for a juice box on icub-sim's table).

kinect-sim runs with its default calibration error (1.5 deg, 1 cm), so the box's size is right but its
centre is off by the calibration's error - the error stage 2 of the thesis corrects.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.bench.featurize import catalog_objects, scene_geometry, true_box, world_poses
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.feature_schema import FEATURE_SET
from tests.conftest import free_port
from tests.waiting import wait_for_answer, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(240)]

X, Y, YAW = -0.33, 0.10, 0.5


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation about z (all the world's poses here are)."""
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


@pytest.fixture(scope="module")
def running() -> Iterator[tuple[Bus, object]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus.open(BusConfig(mode="router", connect=[], listen=[endpoint]))
    juice_box = {obj.name: obj for obj in catalog_objects()}["juice_box"]
    geometry = scene_geometry(juice_box)
    poses = world_poses(juice_box, X, Y, YAW)
    names = list(poses)
    positions = np.array([poses[name][:3, 3] for name in names])
    orientations = np.array([_quaternion(poses[name][:3, :3]) for name in names])
    bus.serve(keys.WORLD_GEOMETRY, lambda _request: geometry)
    publisher = bus.publisher(keys.WORLD_STATE)
    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.wait(1 / 30):
            seq += 1
            publisher.put(
                m.WorldState(
                    stamp=time.time(), seq=seq, scene_seq=1, names=names, positions=positions, orientations=orientations
                )
            )

    world = threading.Thread(target=publish, daemon=True)
    world.start()
    processes = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                f"graspling.services.{module}.service",
                "--mode",
                "client",
                "--connect",
                endpoint,
                "--log-level",
                "warning",
            ]
        )
        for module in ("kinect_sim", "featurizer")
    ]
    try:
        yield bus, juice_box
        assert all(process.poll() is None for process in processes), "a service died during the test"
    finally:
        stop.set()
        for process in processes:
            process.send_signal(signal.SIGTERM)
        codes = []
        for process in processes:
            try:
                codes.append(process.wait(timeout=10.0))
            except subprocess.TimeoutExpired:
                process.kill()
                codes.append(process.wait(timeout=5.0))
        world.join(timeout=2.0)
        bus.close()
    assert codes == [0, 0]


def test_features_of_a_kinect_sim_frame(running) -> None:
    bus, juice_box = running
    reply = wait_for_answer(
        lambda: bus.call(keys.FEATURES, m.FeaturesRequest(min_scene_seq=1, timeout_s=5.0), timeout=10.0),
        90.0,  # kinect-sim may compile its kernels on a first run
        "the featurizer's first features of a kinect-sim frame",
        interval_s=0.5,
    )
    centre, size = true_box(juice_box, X, Y, YAW)
    assert reply.candidates == 1 and np.isfinite(reply.values).all() and reply.feature_set == FEATURE_SET
    np.testing.assert_allclose(reply.bbox_size, size, atol=0.01)
    # The calibration's 1.5 deg at 0.9 m and 1 cm move the centre by up to about 3.5 cm.
    assert np.linalg.norm(reply.bbox_center - centre) < 0.04
    truth = bus.call(keys.KINECT_TF_TRUTH, m.Empty())
    published = bus.call(keys.KINECT_TF, m.Empty())
    assert not np.allclose(truth.matrix, published.matrix)  # the featurizer used the published one


def test_the_stream_follows_the_camera(running) -> None:
    bus, _ = running
    received: list[m.ObjectFeatures] = []
    subscription = bus.subscribe(keys.FEATURES_STREAM, received.append)
    try:
        wait_until(lambda: len(received) >= 5, 30.0, "five samples of the features stream")
    finally:
        subscription.close()
    assert len(received) >= 5
    seqs = [sample.frame_seq for sample in received]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
