"""kinect-sim over a real zenoh bus: frames at 30 Hz, snapshots, calibration, errors that do not kill it.

The camera runs as its own process (`python -m graspling.services.kinect_sim.service`), as in
production: in one process with the test, the GIL shared with decoding 30 frames of 3.7 MB a second would
measure the test, not the camera. The test plays icub-sim: it publishes ``world/state`` and answers
``world/geometry`` with a hand-built table-top scene. Zenoh peers on loopback, multicast scouting off.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.services.kinect_sim.geometry import invert_rigid, rotation_angle
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.errors import RpcError
from tests.conftest import free_port, stop_process
from tests.kinect_sim.kinect_scenes import TABLE_TOP, table_top_scene
from tests.waiting import wait_for_answer, wait_until

pytestmark = pytest.mark.timeout(120)


class FakeWorld:
    """The part of icub-sim the camera needs: world/state at 30 Hz and world/geometry."""

    def __init__(self, bus: Bus) -> None:
        self.geometry, self.state = table_top_scene(scene_seq=1)
        self.geometry_calls = 0
        self._publisher = bus.publisher(keys.WORLD_STATE)
        bus.serve(keys.WORLD_GEOMETRY, self._answer_geometry)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)
        self._thread.start()

    def _answer_geometry(self, _request: m.Empty) -> m.SceneGeometry:
        self.geometry_calls += 1
        return self.geometry

    def place(self, object_xy: tuple[float, float], scene_seq: int) -> None:
        self.geometry, self.state = table_top_scene(object_xy=object_xy, scene_seq=scene_seq)

    def _publish(self) -> None:
        seq = 0
        while not self._stop.wait(1 / 30):
            seq += 1
            state = self.state
            self._publisher.put(
                m.WorldState(
                    stamp=time.time(),
                    seq=seq,
                    scene_seq=state.scene_seq,
                    names=state.names,
                    positions=state.positions,
                    orientations=state.orientations,
                )
            )

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@pytest.fixture(scope="module")
def running() -> Iterator[tuple[Bus, FakeWorld]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    test_bus = Bus.open(BusConfig(mode="peer", connect=[], listen=[endpoint]))
    world = FakeWorld(test_bus)
    camera = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "graspling.services.kinect_sim.service",
            "--seed",
            "5",
            "--mode",
            "peer",
            "--connect",
            endpoint,
            "--log-level",
            "warning",
        ]
    )
    try:
        # Ready when the calibration answers (numba may compile the kernels on a first run: seconds).
        wait_for_answer(
            lambda: test_bus.call(keys.KINECT_TF, m.Empty(), timeout=1.0),
            60.0,
            "the camera to answer its calibration",
            interval_s=0.2,
            process=camera,
        )
        yield test_bus, world
        assert camera.poll() is None, "the camera died during the tests"
    finally:
        code = stop_process(camera, timeout_s=10.0)
        world.stop()
        test_bus.close()
    assert code == 0


def test_snapshot_waits_for_the_scene_and_shows_the_object(running):
    bus, world = running
    frame = bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=1, timeout_s=8.0))
    assert frame.scene_seq >= 1 and frame.points.shape == (480, 640, 3)
    truth = bus.call(keys.KINECT_TF_TRUTH, m.Empty()).matrix
    points = frame.points.reshape(-1, 3)
    points = points[np.isfinite(points[:, 2])]
    in_robot = points @ truth[:3, :3].T + truth[:3, 3]
    # The object: a 6 x 6 x 15 cm box standing on the table top at (-0.35, 0.15).
    near_object = in_robot[
        (np.abs(in_robot[:, 0] + 0.35) < 0.05)
        & (np.abs(in_robot[:, 1] - 0.15) < 0.05)
        & (in_robot[:, 2] > TABLE_TOP + 0.01)
    ]
    assert len(near_object) > 300
    assert np.max(near_object[:, 2]) == pytest.approx(TABLE_TOP + 0.15, abs=0.01)
    # A new scene: the snapshot waits for it (the world publishes it a moment later).
    threading.Timer(0.3, world.place, args=((-0.40, 0.25), 2)).start()
    started = time.monotonic()
    frame = bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=2, timeout_s=5.0))
    assert frame.scene_seq == 2 and time.monotonic() - started > 0.25


def test_points_and_depth_stream_at_30_hz_without_gaps(running):
    bus, _ = running
    arrivals: list[tuple[float, int, int]] = []
    depth_seqs: list[int] = []
    points = bus.subscribe(keys.KINECT_POINTS, lambda f: arrivals.append((time.monotonic(), f.seq, f.scene_seq)))
    depth = bus.subscribe(keys.KINECT_DEPTH, lambda f: depth_seqs.append(f.seq))
    wait_until(lambda: arrivals and depth_seqs, 10.0, "the first point cloud and depth frames")
    window_start = time.monotonic()
    time.sleep(2.5)  # not a wait: the window the rate is measured over, once frames flow
    points.close()
    depth.close()
    window = [a for a in arrivals if a[0] >= window_start]
    rate = (len(window) - 1) / (window[-1][0] - window[0][0])
    # 30 Hz on a quiet machine; the bound leaves room for a CI machine busy with other tests, while a
    # camera that fell back to a slow renderer (~6 Hz for TinyRenderer) or paced itself wrong fails.
    assert 20.0 < rate < 34.0
    seqs = [a[1] for a in arrivals]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # none lost
    assert points.stats.dropped == 0 and depth.stats.dropped == 0 and len(depth_seqs) >= len(seqs) - 2


SPOTS = ((-0.35, 0.15), (-0.40, 0.25))  # where the tests' object stands, in turn


def _place_and_snapshot(bus: Bus, world: FakeWorld, spot: tuple[float, float]) -> m.PointCloudFrame:
    """The object put at ``spot`` as a new scene, and the snapshot that shows it."""
    scene = world.state.scene_seq + 1
    world.place(spot, scene)
    return bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=scene, timeout_s=5.0))


def _snapshot_once_idle(bus: Bus, world: FakeWorld, deadline_s: float = 10.0) -> m.PointCloudFrame:
    """A snapshot of a new scene taken once the camera has noticed that nobody streams any more (a
    subscriber that just left can still count as matched for a moment): two new scenes 0.3 s apart
    measured one frame apart."""
    snapshots: list[m.PointCloudFrame] = []

    def next_is_one_frame_on() -> m.PointCloudFrame | None:
        frame = _place_and_snapshot(bus, world, SPOTS[len(snapshots) % 2])
        snapshots.append(frame)
        return frame if len(snapshots) > 1 and frame.seq == snapshots[-2].seq + 1 else None

    # 0.3 s: a camera still streaming at 30 Hz would be nine frames on, not one
    return wait_until(next_is_one_frame_on, deadline_s, "the camera to stop measuring frames for nobody", 0.3)


def test_an_idle_camera_measures_only_the_frames_snapshots_ask_for(running):
    bus, world = running
    first = _snapshot_once_idle(bus, world)
    time.sleep(1.0)  # not a wait: 30 ticks of the frame clock with nobody streaming, which must make no frame
    again = bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=first.scene_seq, timeout_s=5.0))
    # the scene stayed as it was: the same frame, and nothing measured for it
    assert again.seq == first.seq and np.array_equal(again.points, first.points, equal_nan=True)
    moved = _place_and_snapshot(bus, world, SPOTS[0])
    # a new scene is a new frame (measured after it was asked for), and none was made in between
    assert moved.seq == first.seq + 1 and moved.stamp > first.stamp + 0.9


def test_a_snapshot_is_the_same_frame_whether_or_not_anyone_streams(running):
    """A watcher of the camera (`bus hz`, a recorder) must not change what the experiment perceives:
    the snapshot of a scene is the scene's first frame, however many frames were streamed since."""
    bus, world = running
    streamed: list[m.PointCloudFrame] = []
    subscription = bus.subscribe(keys.KINECT_POINTS, streamed.append)
    try:
        wait_until(lambda: streamed, 10.0, "the first streamed frame")
        scene = world.state.scene_seq + 1
        world.place(SPOTS[1], scene)
        wait_until(
            lambda: sum(frame.scene_seq == scene for frame in streamed) >= 4, 10.0, "four frames of the new scene"
        )
        while_streaming = bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=scene, timeout_s=5.0))
    finally:
        subscription.close()
    of_scene = [frame for frame in streamed if frame.scene_seq == scene]
    assert while_streaming.seq == of_scene[0].seq < of_scene[-1].seq
    _snapshot_once_idle(bus, world)  # ends with the object at SPOTS[0] or SPOTS[1]: put it elsewhere first
    _place_and_snapshot(bus, world, (-0.30, 0.05))
    idle = _place_and_snapshot(bus, world, SPOTS[1])  # the same scene again, nobody streaming
    assert idle.seq > while_streaming.seq
    assert np.array_equal(idle.points, while_streaming.points, equal_nan=True)


def test_published_calibration_is_off_by_the_configured_error(running):
    bus, _ = running
    published = bus.call(keys.KINECT_TF, m.Empty())
    truth = bus.call(keys.KINECT_TF_TRUTH, m.Empty())
    assert (published.source_frame, published.target_frame) == ("kinect", "robot")
    error = invert_rigid(truth.matrix) @ published.matrix
    assert np.degrees(rotation_angle(error[:3, :3])) == pytest.approx(1.5, abs=1e-6)
    assert np.linalg.norm(error[:3, 3]) == pytest.approx(0.01, abs=1e-9)
    assert (published.stated_error_deg, published.stated_error_m) == (1.5, 0.01)


def test_bad_requests_and_bad_world_states_get_errors_and_the_camera_lives_on(running):
    bus, _ = running
    with pytest.raises(RpcError) as error:
        bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=-3, timeout_s=1.0))
    assert error.value.code == "bad_request" and error.value.field == "min_scene_seq"
    with pytest.raises(RpcError) as error:
        bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=0, timeout_s=1e6))
    assert error.value.code == "bad_request" and error.value.field == "timeout_s"
    with pytest.raises(RpcError) as error:
        bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=10**6, timeout_s=0.3))
    assert error.value.code == "timeout"
    # Garbage on the snapshot key and on world/state: answered / ignored, never fatal.
    replies = list(bus.session.get(keys.KINECT_SNAPSHOT.under(bus.namespace), payload=b"\xc1garbage", timeout=5.0))
    assert replies and replies[0].err is not None
    bus.session.put(keys.WORLD_STATE.under(bus.namespace), b"not msgpack at all")
    bus.session.put(keys.WORLD_STATE.under(bus.namespace), b"\x80")
    bad_rows = m.WorldState(
        stamp=0.0,
        seq=1,
        scene_seq=99,
        names=["a", "b"],
        positions=np.zeros((1, 3)),
        orientations=np.array([[0.0, 0.0, 0.0, 1.0]]),
    )
    bus.publisher(keys.WORLD_STATE).put(bad_rows)
    time.sleep(0.3)  # not a wait: time for the bad states to reach the camera, which must ignore them
    frame = bus.call(keys.KINECT_SNAPSHOT, m.SnapshotRequest(min_scene_seq=0, timeout_s=2.0))
    assert frame.scene_seq < 99
    assert bus.call(keys.KINECT_TF, m.Empty()).matrix.shape == (4, 4)
