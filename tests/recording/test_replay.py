"""`graspling replay`: the schedule (timing, rate, loops that keep seq and stamps counting), the choice of
keys, the one-line errors; and the whole path: a recording made with `graspling record` from a camera the
test runs, replayed to a real featurizer, which answers features, and held to kinect-sim's contract."""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.recording import mcap_format as fmt
from graspling.recording.replay import BadInput, make_plan
from graspling.recording.timeline import Timeline
from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import graspling_cmd, stop_process
from tests.featurizer.synthetic_scene import Primitive, Scene, render
from tests.waiting import wait_for_answer, wait_for_token, wait_until

pytestmark = pytest.mark.timeout(300)

NAMESPACE = "graspling-replay-test"
FRAME_PERIOD_S = 1 / 30.0
CAN = Primitive("cylinder", (0.066, 0.066, 0.102), x=-0.33, y=0.12)


def test_the_timeline_keeps_the_timing_and_moves_it_to_now() -> None:
    timeline = Timeline(start_ns=10_000_000_000, end_ns=11_000_000_000, samples_per_key={"a": 11}, wall_start_s=500.0)
    assert timeline.due_s(0, 10_500_000_000) == pytest.approx(500.5)
    assert timeline.pass_s == pytest.approx(1.1)  # the span and one period of the busiest key
    assert timeline.due_s(1, 10_000_000_000) == pytest.approx(501.1)
    assert timeline.restamped(0, "a", 10_500_000_000, 10.5, 7) == {"stamp": pytest.approx(500.5), "seq": 7}
    for seq in range(8, 18):
        timeline.restamped(0, "a", 10_500_000_000, 10.5, seq)
    # the second pass: seq goes on after the first pass's last (7..17, 11 samples), stamps one pass later
    assert timeline.restamped(1, "a", 10_000_000_000, 10.0, 7) == {"stamp": pytest.approx(501.1), "seq": 18}
    twice = Timeline(start_ns=0, end_ns=2_000_000_000, samples_per_key={"a": 3}, rate=2.0, wall_start_s=0.0)
    assert twice.due_s(0, 2_000_000_000) == pytest.approx(1.0) and twice.pass_s == pytest.approx(1.5)
    assert twice.restamped(0, "b", 0, 0.0, None) == {"stamp": 0.0}
    with pytest.raises(ValueError):
        Timeline(start_ns=0, end_ns=1, samples_per_key={}, rate=0.0)


def write_recording(path, frames: int = 3) -> None:
    transform = m.Transform(
        source_frame="kinect", target_frame="robot", stated_error_m=0.0, stated_error_deg=0.0, matrix=np.eye(4)
    )
    with fmt.RecordingWriter(path, NAMESPACE, ["kinect/points", "icub/right_arm/state", "tf/kinect/robot"]) as out:
        out.add_rpc_reply(keys.KINECT_TF, codec.encode(m.Empty()), codec.encode(transform), 1)
        for seq in range(1, frames + 1):
            frame = m.PointCloudFrame(
                stamp=100.0 + seq / 30, seq=seq, scene_seq=1, points=np.zeros((480, 640, 3), np.float32)
            )
            out.add_publication(keys.KINECT_POINTS, codec.encode(frame), int(frame.stamp * 1e9))
            state = m.ArmState(
                stamp=frame.stamp,
                seq=seq,
                arm_joints=np.zeros(7),
                hand_joints=np.zeros(9),
                palm_position=np.zeros(3),
                palm_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
            )
            out.add_publication(keys.ARM_STATE, codec.encode(state), int(state.stamp * 1e9))


def test_the_plan_leaves_a_live_service_its_keys(tmp_path) -> None:
    path = tmp_path / "r.mcap"
    write_recording(path)
    recording = fmt.open_recording(path)
    everything = make_plan(recording, None, alive=set())
    assert [key.path for key in everything.publications] == ["icub/right_arm/state", "kinect/points"]
    assert everything.replaced == ["kinect-sim"] and list(everything.rpc_replies) == ["tf/kinect/robot"]
    beside_icub = make_plan(recording, None, alive={"icub-sim"})
    assert [key.path for key in beside_icub.publications] == ["kinect/points"]
    assert "icub-sim is alive" in beside_icub.skipped["icub/right_arm/state"]
    named = make_plan(recording, ["icub/right_arm/state"], alive={"icub-sim"})
    assert [key.path for key in named.publications] == ["icub/right_arm/state"] and named.replaced == []
    with pytest.raises(BadInput, match="no key 'kinect/pointz'"):
        make_plan(recording, ["kinect/pointz"], alive=set())
    with pytest.raises(BadInput, match="kinect/depth is not in"):
        make_plan(recording, ["kinect/depth"], alive=set())
    with pytest.raises(BadInput, match="nothing to replay"):
        make_plan(recording, None, alive={"icub-sim", "kinect-sim"})


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda path: None, "no such file"),
        (lambda path: path.write_bytes(b"\x89MCAP0\r\n truncated"), "not a readable MCAP recording"),
    ],
)
def test_the_command_refuses_bad_files_in_one_line(tmp_path, make, reason) -> None:
    path = tmp_path / "bad.mcap"
    make(path)
    done = subprocess.run(graspling_cmd("replay", str(path), "--json"), capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and reason in json.loads(done.stdout)["error"]["message"]
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


class Camera:
    """A camera the test runs: a rendered can at 30 Hz on kinect/points and kinect/depth, stamped by its
    frame clock's ticks (as kinect-sim stamps them), and the calibration."""

    def __init__(self, bus: Bus) -> None:
        self.points, transform = render(Scene([CAN]), seed=31)
        depth = np.nan_to_num(self.points[..., 2] * 1000.0, nan=0.0).astype(np.uint16)
        self.depth = depth
        self.transform = m.Transform(
            source_frame="kinect", target_frame="robot", stated_error_m=0.0, stated_error_deg=0.0, matrix=transform
        )
        bus.serve(keys.KINECT_TF, lambda _request: self.transform)
        self._points_out = bus.publisher(keys.KINECT_POINTS)
        self._depth_out = bus.publisher(keys.KINECT_DEPTH)
        self.published = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        tick = time.time()
        while not self._stop.wait(max(0.0, tick - time.time())):
            self.published += 1
            seq = self.published
            self._points_out.put(m.PointCloudFrame(stamp=tick, seq=seq, scene_seq=1, points=self.points))
            self._depth_out.put(
                m.DepthFrame(
                    stamp=tick, seq=seq, scene_seq=1, fx=525.0, fy=525.0, cx=319.5, cy=239.5, depth_mm=self.depth
                )
            )
            tick += FRAME_PERIOD_S

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


@pytest.fixture
def recorded(router_endpoint: str, tmp_path) -> Iterator[tuple[str, str]]:
    """A recording of the test's camera made with `graspling record`: (router endpoint, file)."""
    path = str(tmp_path / "camera.mcap")
    camera_bus = Bus.open(BusConfig(mode="client", connect=[router_endpoint], namespace=NAMESPACE))
    camera = Camera(camera_bus)
    try:
        done = subprocess.run(
            graspling_cmd(
                "record", "kinect/points", "kinect/depth", "tf/kinect/robot", "--out", path, "--seconds", "3",
                "--connect", router_endpoint, "--ns", NAMESPACE, "--json",
            ),
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        camera.stop()
        camera_bus.close()
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["dropped"] == 0 and report["per_key"]["kinect/points"]["written"] >= 30
    assert report["rpc_answers"] == {"tf/kinect/robot": "recorded"}
    yield router_endpoint, path


def test_a_replay_stands_in_for_kinect_sim(recorded: tuple[str, str]) -> None:
    endpoint, path = recorded
    bus_flags = ["--connect", endpoint, "--ns", NAMESPACE]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    replay = subprocess.Popen(graspling_cmd("replay", path, "--loop", *bus_flags), env=env, stderr=subprocess.PIPE)
    featurizer = subprocess.Popen(
        graspling_cmd("run", "featurizer", *bus_flags, "--log-level", "warning"), env=env, stderr=subprocess.DEVNULL
    )
    client = Bus.open(BusConfig(mode="client", connect=[endpoint], namespace=NAMESPACE))
    try:
        wait_for_token(client, "kinect-sim", timeout_s=30, process=replay)
        features = wait_for_answer(
            lambda: client.call(keys.FEATURES, m.FeaturesRequest(min_scene_seq=1, timeout_s=3.0), timeout=10.0),
            120.0,
            "the featurizer to answer on replayed frames",
            interval_s=0.5,
            process=featurizer,
        )
        assert features.candidates == 1 and features.scene_seq == 1
        assert abs(features.stamp - time.time()) < 5.0  # a replayed frame, stamped now
        check = subprocess.run(
            graspling_cmd("bus", "check", "--service", "kinect-sim", *bus_flags, "--json"),
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        report = json.loads(check.stdout)
        failed = [result for result in report["results"] if not result["passed"]]
        assert check.returncode == 0 and report["passed"], failed
        frames: list[m.PointCloudFrame] = []
        client.subscribe(keys.KINECT_POINTS, frames.append)
        wait_until(lambda: len(frames) >= 120, 60, "frames across a loop of the 3 s recording")
        seqs = [frame.seq for frame in frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # seq keeps counting through the loops
    finally:
        client.close()
        stop_process(featurizer)
        stop_process(replay)
    assert replay.returncode == 0, replay.stderr.read() if replay.stderr else ""


def test_check_hands_every_flag_to_process_replay(tmp_path) -> None:
    missing = tmp_path / "missing.mcap"
    argv = ["replay", "--check", str(missing), "--service", "featurizer", "--references", "r.json", "--json"]
    done = subprocess.run(graspling_cmd(*argv), capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    message = json.loads(done.stdout)["error"]["message"]
    assert message.startswith("graspling replay --check:")  # process replay's own answer
