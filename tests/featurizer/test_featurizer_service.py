"""featurizer over a real zenoh bus: features on request and as a stream, structured errors for every
bad input, and a service that is still alive at the end.

The featurizer runs as its own process (`python -m graspling.services.featurizer.service`), as in
production. The test plays kinect-sim: it answers ``kinect/snapshot`` and ``tf/kinect/robot`` with
synthetic frames (one per scene) and publishes ``kinect/points``. Zenoh peers on loopback, multicast
scouting off.
"""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, request_raw
from graspling.shared.errors import RpcError
from graspling.shared.feature_schema import FEATURE_SET, feature_names_of
from tests.conftest import service_beside
from tests.featurizer.synthetic_scene import Primitive, Scene, render
from tests.waiting import wait_for_answer, wait_until

pytestmark = pytest.mark.timeout(180)

CAN = Primitive("cylinder", (0.066, 0.066, 0.102), x=-0.33, y=0.12)
# scene_seq -> what the camera shows: 1 a can, 2 an empty table, 3 nothing at all, 4 a frame 10 s old
STALE_SCENE = 4


class FakeKinect:
    """The part of kinect-sim the featurizer needs."""

    def __init__(self, bus: Bus) -> None:
        can, transform = render(Scene([CAN]), seed=31)
        empty, _ = render(Scene([]), seed=32)
        self.points = {1: can, 2: empty, 3: np.full_like(can, np.nan), STALE_SCENE: can}
        self.transform = m.Transform(
            source_frame="kinect", target_frame="robot", stated_error_m=0.0, stated_error_deg=0.0, matrix=transform
        )
        self.seq = 0
        self._lock = threading.Lock()
        bus.serve(keys.KINECT_SNAPSHOT, self._snapshot)
        bus.serve(keys.KINECT_TF, lambda _request: self.transform)
        self._publisher = bus.publisher(keys.KINECT_POINTS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)
        self._thread.start()

    def _frame(self, scene_seq: int) -> m.PointCloudFrame:
        with self._lock:
            self.seq += 1
            seq = self.seq
        stamp = time.time() - (10.0 if scene_seq == STALE_SCENE else 0.0)
        return m.PointCloudFrame(stamp=stamp, seq=seq, scene_seq=scene_seq, points=self.points[scene_seq])

    def _snapshot(self, request: m.SnapshotRequest) -> m.PointCloudFrame:
        if request.min_scene_seq not in self.points:
            time.sleep(min(request.timeout_s, 0.3))  # not a wait: a camera waiting in vain for the scene
            raise RpcError("timeout", f"no frame of scene >= {request.min_scene_seq}", "min_scene_seq")
        return self._frame(request.min_scene_seq)

    def _publish(self) -> None:
        while not self._stop.wait(0.1):  # 10 Hz is plenty for the test
            self._publisher.put(self._frame(1))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@pytest.fixture(scope="module")
def running() -> Iterator[tuple[Bus, subprocess.Popen]]:
    with service_beside("graspling.services.featurizer.service") as (test_bus, featurizer):
        kinect = FakeKinect(test_bus)
        try:
            wait_for_answer(
                lambda: test_bus.call(keys.FEATURES, m.FeaturesRequest(min_scene_seq=1, timeout_s=2.0), timeout=5.0),
                60.0,
                "the featurizer to answer features",
                interval_s=0.3,
                process=featurizer,
            )
            yield test_bus, featurizer
        finally:
            kinect.stop()
    assert featurizer.returncode == 0


def test_features_of_the_can(running) -> None:
    bus, _ = running
    reply = bus.call(keys.FEATURES, m.FeaturesRequest(min_scene_seq=1, timeout_s=3.0))
    assert reply.scene_seq == 1 and reply.feature_set == FEATURE_SET and np.isfinite(reply.values).all()
    assert feature_names_of(reply.feature_set)[0] == "bbox_size_x" and reply.candidates == 1
    np.testing.assert_allclose(reply.bbox_size, CAN.axis_aligned_size(), atol=0.01)
    np.testing.assert_allclose(reply.bbox_center, CAN.center, atol=0.01)


@pytest.mark.parametrize(
    ("request_", "code", "field"),
    [
        (m.FeaturesRequest(min_scene_seq=2, timeout_s=3.0), "not_found", None),
        (m.FeaturesRequest(min_scene_seq=3, timeout_s=3.0), "failed", "points"),
        (m.FeaturesRequest(min_scene_seq=STALE_SCENE, timeout_s=3.0), "failed", "stamp"),
        (m.FeaturesRequest(min_scene_seq=99, timeout_s=0.5), "timeout", "min_scene_seq"),
        (m.FeaturesRequest(min_scene_seq=1, timeout_s=-1.0), "bad_request", "timeout_s"),
    ],
    ids=["empty table", "all NaN", "stale", "no such scene", "negative timeout"],
)
def test_bad_inputs_are_structured_errors(running, request_, code, field) -> None:
    bus, _ = running
    with pytest.raises(RpcError) as caught:
        bus.call(keys.FEATURES, request_, timeout=10.0)
    assert (caught.value.code, caught.value.field) == (code, field)


def test_malformed_requests_are_answered_bad_request(running) -> None:
    bus, _ = running
    for payload in (b"\x00garbage", codec.encode(m.SnapshotRequest(min_scene_seq=1, timeout_s=1.0))):
        with pytest.raises(RpcError) as caught:
            request_raw(bus.session, keys.FEATURES, bus.namespace, payload, timeout=5.0)
        assert caught.value.code == "bad_request"


def test_the_stream_publishes_while_someone_listens(running) -> None:
    bus, _ = running
    received: list[m.ObjectFeatures] = []
    subscription = bus.subscribe(keys.FEATURES_STREAM, received.append)
    try:
        wait_until(lambda: len(received) >= 3, 20.0, "three samples of the features stream")
    finally:
        subscription.close()
    assert len(received) >= 3
    assert all(sample.scene_seq == 1 and sample.candidates == 1 for sample in received)
    stamps = [sample.stamp for sample in received]
    assert stamps == sorted(stamps)


def test_the_service_is_still_alive_after_all_that(running) -> None:
    bus, process = running
    assert process.poll() is None
    assert "featurizer" in {entry["service"] for entry in bus.alive()}
    assert bus.call(keys.FEATURES, m.FeaturesRequest(min_scene_seq=1, timeout_s=3.0)).candidates == 1
