"""`graspling experiment --record`: its flags, where the recording goes, and the recorder it starts beside the
run (a real `graspling record` on a real router, decimating the kinect readings, stopped by SIGTERM)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from graspling.recording import mcap_format as fmt
from graspling.recording.experiment_record import (
    DEFAULT_CLOUD_EVERY,
    ask_to_stop,
    recorder_summary,
    recording_path,
    report_path,
    robot_names,
    split_record_flags,
    start_recorder,
)
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import graspling_cmd, stop_process
from tests.waiting import wait_until

pytestmark = pytest.mark.timeout(120)


def test_the_record_flags_are_taken_out_of_the_experiments() -> None:
    flags, rest = split_record_flags(["--config", "quick", "--record", "--record-cloud-every", "5", "--out", "x"])
    assert flags.record and flags.record_cloud_every == 5 and rest == ["--config", "quick", "--out", "x"]
    flags, rest = split_record_flags(["--config", "quick"])
    assert not flags.record and flags.record_cloud_every == DEFAULT_CLOUD_EVERY and rest == ["--config", "quick"]


def test_a_resumed_run_records_beside_the_first_session(tmp_path) -> None:
    assert recording_path(tmp_path) == tmp_path / "bus.mcap"
    (tmp_path / "bus.mcap").write_bytes(b"")
    (tmp_path / "bus-2.mcap").write_bytes(b"")
    assert recording_path(tmp_path) == tmp_path / "bus-3.mcap"


def test_each_of_several_robots_gets_its_own_recording() -> None:
    assert robot_names(["graspling"]) == [None]
    assert robot_names(["graspling/sim1", "graspling/sim2"]) == ["sim1", "sim2"]


def test_a_robots_recording_and_report_are_named_after_it(tmp_path) -> None:
    assert recording_path(tmp_path, "sim2") == tmp_path / "bus-sim2.mcap"
    assert report_path(tmp_path, "sim2") == tmp_path / "bus-sim2-record.json"
    assert report_path(tmp_path) == tmp_path / "bus-record.json"
    (tmp_path / "bus-sim2.mcap").write_bytes(b"")
    assert recording_path(tmp_path, "sim2") == tmp_path / "bus-sim2-2.mcap"
    assert recording_path(tmp_path, "sim1") == tmp_path / "bus-sim1.mcap"


def test_the_recorder_beside_a_run_decimates_clouds_and_closes_its_file(router_endpoint: str, tmp_path) -> None:
    (tmp_path / "logs").mkdir()
    namespace = "graspling-experiment-record-test"
    bus = Bus.open(BusConfig(mode="client", connect=[router_endpoint], namespace=namespace))
    clouds = bus.publisher(keys.KINECT_POINTS)
    recorder = start_recorder(tmp_path, ["--connect", router_endpoint], namespace, cloud_every=3)
    try:
        wait_until(clouds.has_subscribers, 60, "the recorder to subscribe to kinect/points", process=recorder)
        # noise does not compress: each kept cloud adds its 3.7 MB chunk to the file as it is written
        points = np.random.default_rng(0).random((480, 640, 3), np.float32)
        for seq in range(1, 8):
            clouds.put(m.PointCloudFrame(stamp=100.0 + seq, seq=seq, scene_seq=1, points=points))
        path = tmp_path / "bus.mcap"
        wait_until(lambda: path.stat().st_size > 3 * points.nbytes, 60, "three kept clouds in the file")
    finally:
        ask_to_stop(recorder)
        summary = recorder_summary(recorder, tmp_path)
        bus.close()
    report = json.loads((tmp_path / "bus-record.json").read_text())
    assert summary.startswith(str(tmp_path / "bus.mcap")) and f"{report['dropped']} dropped" in summary
    recording = fmt.open_recording(tmp_path / "bus.mcap")
    assert recording.info.namespace == namespace
    written = report["per_key"]["kinect/points"]["written"]
    assert recording.info.message_counts.get("kinect/points", 0) == written
    # one reading in three by seq: of 1..7, 1, 4 and 7
    kept = [r.log_time_ns // 1_000_000_000 - 100 for r in recording.messages(topics=["kinect/points"])]
    assert kept == [1, 4, 7] and report["per_key"]["kinect/points"]["decimated"] == 4


def test_the_recorder_ends_its_file_when_the_run_is_gone(router_endpoint: str, tmp_path) -> None:
    # a stand-in for the experiment's process: it lives until its stdin closes
    run = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    path = tmp_path / "orphan.mcap"
    recorder = subprocess.Popen(
        graspling_cmd(
            "record", "icub/right_arm/state", "--out", str(path), "--connect", router_endpoint,
            "--parent-pid", str(run.pid), "--json",
        ),
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    bus = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    try:
        states = bus.publisher(keys.ARM_STATE)
        wait_until(states.has_subscribers, 30, "the recorder to subscribe", process=recorder)
        run.communicate(b"", timeout=10)
        recorder.wait(30)
    finally:
        bus.close()
        stop_process(recorder)
        stop_process(run)
    assert recorder.returncode == 1  # nothing was published: "no sample arrived", and the file is whole
    assert json.loads(recorder.stdout.read() if recorder.stdout else "{}")["samples"] == 0
    assert fmt.open_recording(path).info.message_counts == {}
