"""Process replay: the test recording's frames through the featurizer match their references; a changed
feature computation fails the check and names the feature; bad files end in exit 2 with one line.

    nice -n 10 .venv/bin/python -m pytest -q tests/recording/test_process_replay.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from graspling.recording import check
from graspling.recording.make_test_recording import write_recording
from graspling.recording.process_replay import (
    GROUPS,
    TOLERANCE,
    compare,
    feature_group,
    featurizer_config,
    load_references,
    replay,
)
from graspling.services.featurizer import features
from graspling.shared import codec, keys, workspace
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.feature_schema import FEATURE_NAMES
from tests.conftest import REPO, free_port, graspling_cmd, stop_process
from tests.waiting import wait_for_answer

RECORDING = REPO / "tests" / "data" / "featurizer-replay.mcap"
REFERENCES = REPO / "tests" / "data" / "featurizer-replay.references.json"


@pytest.fixture(scope="module")
def recorded() -> tuple[list[m.PointCloudFrame], m.Transform]:
    recording = check.read_featurizer_input(RECORDING)
    assert recording.frame_count == 8 and recording.namespace == "graspling"
    return list(recording.frames()), recording.transform


def test_the_test_recording_is_small_and_plain_mcap():
    assert RECORDING.stat().st_size <= 5_000_000
    with RECORDING.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "graspling"
        summary = reader.get_summary()
        assert summary is not None
        channels = {channel.topic: channel for channel in summary.channels.values()}
        assert channels["kinect/points"].metadata == {
            "kind": "publication",
            "schema": "PointCloudFrame",
            "schema_version": "1",
        }
        assert channels["tf/kinect/robot"].metadata["kind"] == "rpc-reply"
        assert {chunk.compression for chunk in summary.chunk_indexes} == {"zstd"}
        counts = summary.statistics.channel_message_counts
        by_topic = {channels_topic: counts[channel.id] for channels_topic, channel in channels.items()}
    assert by_topic == {"kinect/points": 8, "tf/kinect/robot": 1}


def test_every_feature_has_a_group_with_a_tolerance():
    assert sorted(index for indices in GROUPS.values() for index in indices) == list(range(len(FEATURE_NAMES)))
    assert set(GROUPS) == set(TOLERANCE)
    assert feature_group("k1_min") == "k1_extremes" and feature_group("zenith_hist_07") == "zenith_hist"


def test_the_recorded_frames_match_their_references(recorded):
    frames, transform = recorded
    results = replay(frames, transform, featurizer_config())
    assert all(result.values is not None for result in results)
    comparison = compare(results, load_references(REFERENCES))
    assert comparison.ok, [move.feature for move in comparison.moved]
    assert check.main([str(RECORDING)]) == 0


def test_a_changed_zenith_fails_the_check_and_names_the_zenith(monkeypatch, capsys):
    computed = features.normal_angles

    def zenith_half_a_degree_off(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        azimuth, zenith = computed(normals)
        return azimuth, zenith + np.radians(0.5)

    monkeypatch.setattr(features, "normal_angles", zenith_half_a_degree_off)
    assert check.main(["--check", str(RECORDING), "--service", "featurizer"]) == 1
    table = capsys.readouterr().out
    assert "zenith_mean" in table and "azimuth" not in table and "bbox" not in table
    assert check.main(["--check", str(RECORDING), "--service", "featurizer", "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    moved = {move["feature"]: move for move in result["moved"]}
    assert moved and all(name.startswith("zenith_") for name in moved)
    assert moved["zenith_mean"]["frames_moved"] == 8
    assert moved["zenith_mean"]["largest_change"] == pytest.approx(np.radians(0.5), rel=1e-6)


def test_update_writes_references_the_check_then_passes(tmp_path, capsys):
    references = tmp_path / "refs.json"
    assert check.main([str(RECORDING), "--references", str(references), "--update"]) == 0
    assert "references of 8 frames" in capsys.readouterr().out
    written = json.loads(references.read_text())
    committed = json.loads(REFERENCES.read_text())["frames"]
    assert [(f["seq"], f["scene_seq"]) for f in committed] == [(f["seq"], f["scene_seq"]) for f in written["frames"]]
    for old, new in zip(committed, written["frames"], strict=True):
        # the same numbers up to another machine's floating point: the curvature features (k1, k2), fitted by
        # BLAS, moved by up to 8e-5 on values of 169 (5e-7 relative) between two CPUs
        assert new["values"] == pytest.approx(old["values"], rel=1e-4, abs=1e-6)
    assert check.main([str(RECORDING), "--references", str(references), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


def _bad_input(capsys, *argv: str) -> str:
    assert check.main(list(argv)) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    return lines[0]


def test_a_truncated_a_garbage_and_a_missing_file_exit_2_with_one_line(tmp_path, capsys):
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(RECORDING.read_bytes()[: RECORDING.stat().st_size // 2])
    assert "not a readable MCAP recording" in _bad_input(capsys, str(truncated))
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(np.random.default_rng(0).bytes(10_000))
    assert "not a readable MCAP recording" in _bad_input(capsys, str(garbage))
    assert "no such file" in _bad_input(capsys, str(tmp_path / "missing.mcap"))
    assert "no recording given" in _bad_input(capsys)
    assert "cannot check service" in _bad_input(capsys, str(RECORDING), "--service", "learner")


def test_references_of_another_recording_or_none_exit_2(tmp_path, capsys, recorded):
    fewer = tmp_path / "fewer.mcap"
    frames, transform = recorded
    write_recording(fewer, frames[:3], transform)
    line = _bad_input(capsys, str(fewer), "--references", str(REFERENCES))
    assert "references of another recording" in line
    assert "no such references file" in _bad_input(capsys, str(fewer))
    broken = tmp_path / "broken.json"
    broken.write_text('{"feature_set": "v1-5c1c94cd", "frames": []}')
    assert "malformed references" in _bad_input(capsys, str(RECORDING), "--references", str(broken))


def test_a_foreign_mcap_or_one_without_the_calibration_exits_2(tmp_path, capsys, recorded):
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="test")
        writer.finish()
    assert "not a graspling recording" in _bad_input(capsys, str(foreign))
    no_tf = tmp_path / "no-tf.mcap"
    with no_tf.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="graspling", library="test")
        schema = writer.register_schema("PointCloudFrame", "graspling-msgpack", b"{}")
        metadata = {"kind": "publication", "schema": "PointCloudFrame", "schema_version": "1"}
        channel = writer.register_channel("kinect/points", "graspling-msgpack", schema, metadata)
        writer.add_message(channel, 1, codec.encode(recorded[0][0]), 1)
        writer.finish()
    assert "no tf/kinect/robot answer" in _bad_input(capsys, str(no_tf))
    wrong = tmp_path / "wrong-schema.mcap"
    with wrong.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="graspling", library="test")
        schema = writer.register_schema("Transform", "graspling-msgpack", b"{}")
        metadata = {"kind": "publication", "schema": "Transform", "schema_version": "1"}
        channel = writer.register_channel("kinect/points", "graspling-msgpack", schema, metadata)
        writer.add_message(channel, 1, codec.encode(m.Empty()), 1)
        writer.finish()
    assert "channel kinect/points holds" in _bad_input(capsys, str(wrong))


def test_json_is_alone_on_stdout_for_a_pass_and_for_bad_input(tmp_path):
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(RECORDING.read_bytes()[:1000])
    for path, code in ((RECORDING, 0), (truncated, 2)):
        done = subprocess.run(
            [sys.executable, "-m", "graspling.recording.check", "--check", str(path), "--json"],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=120,
        )
        assert done.returncode == code, done.stderr
        answer = json.loads(done.stdout)  # the whole of stdout
        assert (answer.get("ok") is True) if code == 0 else set(answer) == {"error"}
        assert "Traceback" not in done.stderr


def test_the_reference_file_is_of_the_thesis_featurizer():
    document = json.loads(Path(REFERENCES).read_text())
    assert document["bbox_kind"] == featurizer_config().features.bbox_kind == "visible"
    assert [frame["seq"] for frame in document["frames"]] == list(range(1, 9))


@pytest.mark.system
@pytest.mark.timeout(240)
def test_the_live_featurizer_answers_what_process_replay_computes_from_the_same_frames(tmp_path):
    """`graspling up` with icub-sim, kinect-sim and the featurizer: each featurizer/features answer equals,
    bit for bit, the process replay of the kinect/points frame it was computed from."""
    port = free_port()
    endpoint, namespace = f"tcp/127.0.0.1:{port}", "graspling-replay-test"
    up = subprocess.Popen(
        graspling_cmd("up", "--only", "icub-sim,kinect-sim,featurizer", "--connect", endpoint, "--ns", namespace),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    frames: dict[int, m.PointCloudFrame] = {}
    lock = threading.Lock()

    def keep(frame: m.PointCloudFrame) -> None:
        with lock:
            frames[frame.seq] = frame
            for old in [seq for seq in frames if seq < frame.seq - 60]:
                del frames[old]

    try:
        bus = wait_for_answer(
            lambda: Bus.open(BusConfig(namespace=namespace, mode="client", connect=[endpoint], open_timeout_s=2.0)),
            60,
            "the router of `graspling up`",
            process=up,
        )
        try:
            subscription = bus.subscribe(keys.KINECT_POINTS, keep)
            transform = wait_for_answer(lambda: bus.call(keys.KINECT_TF, m.Empty(), timeout=3.0), 90, "tf/kinect/robot")
            for name, (x, y) in zip(("juice_box", "tennis_ball"), workspace.FIXED_POSITIONS, strict=True):
                place = m.PlaceRequest(object=name, x=x, y=y, yaw=0.0)
                placed = wait_for_answer(partial(bus.call, keys.WORLD_PLACE, place, timeout=30.0), 90, "world/place")
                request = m.FeaturesRequest(min_scene_seq=placed.scene_seq, timeout_s=8.0)
                answer = wait_for_answer(partial(bus.call, keys.FEATURES, request, timeout=15.0), 90, "features")
                with lock:
                    frame = frames[answer.frame_seq]
                (replayed,) = replay([frame], transform, featurizer_config())
                assert replayed.values is not None
                np.testing.assert_array_equal(replayed.values, answer.values)
            subscription.close()
        finally:
            bus.close()
    finally:
        code = stop_process(up, timeout_s=15)
    assert code == 0, f"graspling up ended with {code}"
