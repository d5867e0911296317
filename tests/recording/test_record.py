"""`graspling record`: the recorder over real zenoh sessions (every sample written, drops counted, clouds
decimated, Foxglove mirrors), the raw-bytes subscriber it uses, and the command's one-line errors."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest

from graspling.recording import mcap_format as fmt
from graspling.recording.record import (
    Recorder,
    RecordReport,
    SampleQueue,
    default_keys,
    resolve_keys,
)
from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import free_port, graspling_cmd, stop_process
from tests.waiting import wait_for_server, wait_for_subscriber, wait_until

pytestmark = pytest.mark.timeout(120)


def arm_state(seq: int, stamp: float) -> m.ArmState:
    return m.ArmState(
        stamp=stamp,
        seq=seq,
        arm_joints=np.full(7, 0.1 * seq),
        hand_joints=np.zeros(9),
        palm_position=np.array([-0.3, 0.1, 0.0]),
        palm_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
    )


def cloud(seq: int, stamp: float) -> m.PointCloudFrame:
    points = np.full((480, 640, 3), np.nan, np.float32)
    points[200:280, 300:340] = (0.0, 0.0, 1.0 + seq * 0.01)
    return m.PointCloudFrame(stamp=stamp, seq=seq, scene_seq=1, points=points)


def test_raw_subscription_hands_over_the_exact_payload(peer_pair: tuple[Bus, Bus]) -> None:
    publisher_bus, subscriber_bus = peer_pair
    got: list[tuple[bytes, int]] = []
    subscription = subscriber_bus.subscribe_raw(keys.ARM_STATE, lambda payload, ns: got.append((payload, ns)))
    publisher = publisher_bus.publisher(keys.ARM_STATE)
    wait_for_subscriber(publisher)
    before_ns = time.time_ns()
    publisher.put(arm_state(1, 5.0))
    wait_until(lambda: got, 5, "the raw sample")
    payload, arrived_ns = got[0]
    assert payload == codec.encode(arm_state(1, 5.0)) and arrived_ns >= before_ns
    assert subscription.received == 1


def test_keys_resolve_from_the_table_and_bad_ones_are_named() -> None:
    assert [key.path for key in resolve_keys(["kinect/points", "/tf/kinect/robot"])] == [
        "kinect/points",
        "tf/kinect/robot",
    ]
    with pytest.raises(ValueError, match="no key 'kinect/pointz'"):
        resolve_keys(["kinect/pointz"])
    with pytest.raises(ValueError, match="an rpc a recording cannot answer"):
        resolve_keys(["icub/right_arm/reach"])
    defaults = {key.path for key in default_keys()}
    assert {"kinect/points", "kinect/depth", "icub/right_arm/state", "world/state", "tf/kinect/robot"} <= defaults
    assert "bench/frames" not in defaults and "icub/right_arm/reach" not in defaults


def test_the_queue_refuses_what_passes_its_byte_budget() -> None:
    queue = SampleQueue(max_bytes=100)
    assert queue.offer(("a",), 60) and not queue.offer(("b",), 60) and queue.offer(("c",), 40)
    assert queue.take(0.1) == ("a",) and queue.take(0.1) == ("c",) and queue.take(0.01) is None


def test_every_sample_is_written_and_gaps_in_seq_are_counted(peer_pair: tuple[Bus, Bus], tmp_path) -> None:
    publisher_bus, recorder_bus = peer_pair
    transform = m.Transform(
        source_frame="kinect", target_frame="robot", stated_error_m=0.01, stated_error_deg=1.0, matrix=np.eye(4)
    )
    publisher_bus.serve(keys.KINECT_TF, lambda _request: transform)
    wait_for_server(recorder_bus, keys.KINECT_TF)
    path = tmp_path / "r.mcap"
    report = RecordReport(out=str(path), namespace=recorder_bus.namespace)
    chosen = resolve_keys(["icub/right_arm/state", "kinect/points", "tf/kinect/robot", "world/objects"])
    recorder = Recorder(recorder_bus, chosen, fmt.RecordingWriter(path, "graspling", []), report, cloud_every=2)
    recorder.start()
    arms, clouds = publisher_bus.publisher(keys.ARM_STATE), publisher_bus.publisher(keys.KINECT_POINTS)
    wait_for_subscriber(arms)
    wait_for_subscriber(clouds)
    arm_seqs = [1, 2, 3, 6, 7]  # 4 and 5 never published: two dropped
    for seq in arm_seqs:
        arms.put(arm_state(seq, 100.0 + seq))
    for seq in range(1, 7):
        clouds.put(cloud(seq, 200.0 + seq))
    wait_until(lambda: report.counts["kinect/points"].received == 6, 10, "six clouds to arrive")
    wait_until(lambda: report.counts["icub/right_arm/state"].received == 5, 10, "five arm states")
    recorder.stop()
    assert report.counts["icub/right_arm/state"].written == 5 and report.counts["icub/right_arm/state"].seq_gaps == 2
    assert report.counts["kinect/points"].written == 3 and report.counts["kinect/points"].decimated == 3
    assert report.dropped == 2 and report.rpc_answers["tf/kinect/robot"] == "recorded"
    assert report.rpc_answers["world/objects"].startswith("not recorded")
    recording = fmt.open_recording(path)
    arm_messages = list(recording.messages(topics=["icub/right_arm/state"]))
    assert [codec.decode(r.payload, m.ArmState).seq for r in arm_messages] == arm_seqs
    assert [r.log_time_ns for r in arm_messages] == [int((100.0 + seq) * 1e9) for seq in arm_seqs]
    kept = [codec.decode(r.payload, m.PointCloudFrame).seq for r in recording.messages(topics=["kinect/points"])]
    assert kept == [1, 3, 5]
    assert recording.info.topics["foxglove/kinect/points"] == "foxglove"
    assert recording.info.message_counts["foxglove/icub/joints"] == 5
    (reply,) = recording.messages(topics=["tf/kinect/robot"])
    assert codec.decode(reply.payload, m.Transform).stated_error_deg == 1.0


def test_sigterm_ends_a_recording_with_its_file_closed(router_endpoint: str, tmp_path) -> None:
    path = tmp_path / "s.mcap"
    publisher_bus = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    arms = publisher_bus.publisher(keys.ARM_STATE)
    recorder = subprocess.Popen(
        graspling_cmd("record", "icub/right_arm/state", "--out", str(path), "--connect", router_endpoint, "--json"),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(arms.has_subscribers, 30, "the recorder to subscribe", process=recorder)
        for seq in range(1, 11):
            arms.put(arm_state(seq, 10.0 + seq))
        stop_process(recorder, timeout_s=20)
    finally:
        stop_process(recorder)
        publisher_bus.close()
    report = json.loads(recorder.stdout.read() if recorder.stdout else "{}")
    assert recorder.returncode in (0, 1) and report["dropped"] == 0
    counts = fmt.open_recording(path).info.message_counts.get("icub/right_arm/state", 0)
    assert counts == report["samples"] == report["per_key"]["icub/right_arm/state"]["written"]


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["kinect/pointz"], "no key 'kinect/pointz'"),
        (["icub/right_arm/reach"], "cannot answer"),
        ([], "cannot open the bus"),
    ],
)
def test_the_command_fails_in_one_line_and_as_json(tmp_path, argv, reason) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    command = ["record", *argv, "--out", str(tmp_path / "x.mcap"), "--connect", endpoint, "--open-timeout", "0.5"]
    done = subprocess.run(graspling_cmd(*command, "--json"), capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert reason in json.loads(done.stdout)["error"]["message"]
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
