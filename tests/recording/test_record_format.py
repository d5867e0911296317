"""The recording layout: what the writer puts in an MCAP file, read back by graspling's reader and the plain
``mcap`` reader, and the one-line errors for files that are not recordings."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from graspling.recording import mcap_format as fmt
from graspling.shared import codec, keys
from graspling.shared import messages as m


def arm_state(seq: int) -> m.ArmState:
    return m.ArmState(
        stamp=1000.0 + seq * 0.02,
        seq=seq,
        arm_joints=np.zeros(7),
        hand_joints=np.zeros(9),
        palm_position=np.array([-0.3, 0.1, 0.0]),
        palm_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
    )


def transform() -> m.Transform:
    return m.Transform(
        source_frame="kinect", target_frame="robot", stated_error_m=0.01, stated_error_deg=1.5, matrix=np.eye(4)
    )


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / "r.mcap"
    with fmt.RecordingWriter(path, "graspling-test", ["icub/right_arm/state", "tf/kinect/robot"]) as out:
        out.add_rpc_reply(keys.KINECT_TF, codec.encode(m.Empty()), codec.encode(transform()), 999_000_000_000)
        for seq in range(1, 6):
            state = arm_state(seq)
            out.add_publication(keys.ARM_STATE, codec.encode(state), int(state.stamp * 1e9))
    return path


def test_the_layout_is_what_the_format_says(recording):
    with open(recording, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "graspling"
        assert reader.get_header().library == f"graspling {fmt.LIBRARY.split()[-1]}"
        (metadata,) = [record for record in reader.iter_metadata() if record.name == "graspling"]
        assert metadata.metadata == {
            "namespace": "graspling-test",
            "contract_version": str(keys.CONTRACT_VERSION),
            "graspling_version": fmt.LIBRARY.split()[-1],
            "recorded_keys": "icub/right_arm/state,tf/kinect/robot",
        }
        summary = reader.get_summary()
        channels = {channel.topic: channel for channel in summary.channels.values()}
        arm = channels["icub/right_arm/state"]
        assert arm.message_encoding == "graspling-msgpack"
        assert arm.metadata == {"kind": "publication", "schema": "ArmState", "schema_version": "2"}
        schema = summary.schemas[arm.schema_id]
        assert schema.name == "ArmState" and schema.encoding == "graspling-msgpack"
        assert json.loads(schema.data)["fields"][:2] == ["stamp", "seq"]
        tf = channels["tf/kinect/robot"]
        assert tf.metadata["kind"] == "rpc-reply" and tf.metadata["request"] == codec.encode(m.Empty()).hex()
        messages = [(channel.topic, message) for _, channel, message in reader.iter_messages()]
    arm_messages = [message for topic, message in messages if topic == "icub/right_arm/state"]
    assert [message.sequence for message in arm_messages] == [0, 1, 2, 3, 4]
    assert arm_messages[0].log_time == arm_messages[0].publish_time == int(arm_state(1).stamp * 1e9)
    assert codec.decode(arm_messages[2].data, m.ArmState).seq == 3


def test_the_reader_gives_payloads_in_time_order(recording):
    opened = fmt.open_recording(recording)
    assert opened.info.namespace == "graspling-test"
    assert opened.info.message_counts == {"icub/right_arm/state": 5, "tf/kinect/robot": 1}
    read = list(opened.messages())
    assert [message.topic for message in read] == ["tf/kinect/robot"] + ["icub/right_arm/state"] * 5
    assert read[0].kind == "rpc-reply" and read[0].request == codec.encode(m.Empty())
    assert codec.decode(read[0].payload, m.Transform).stated_error_deg == 1.5
    assert [codec.decode(r.payload, m.ArmState).seq for r in read[1:]] == [1, 2, 3, 4, 5]
    assert [r.topic for r in opened.messages(topics=["tf/kinect/robot"])] == ["tf/kinect/robot"]


def test_foxglove_mirrors_are_left_out_unless_asked_for(tmp_path):
    from foxglove.messages import JointStates

    path = tmp_path / "fox.mcap"
    with fmt.RecordingWriter(path, "ns", ["icub/right_arm/state"]) as out:
        out.add_publication(keys.ARM_STATE, codec.encode(arm_state(1)), 1)
        out.add_foxglove("icub/joints", JointStates.get_schema(), JointStates().encode(), 1)
    opened = fmt.open_recording(path)
    assert [r.topic for r in opened.messages()] == ["icub/right_arm/state"]
    assert [r.topic for r in opened.messages(foxglove=True)] == ["icub/right_arm/state", "foxglove/icub/joints"]
    assert opened.info.topics["foxglove/icub/joints"] == "foxglove"


def test_files_that_are_not_recordings_are_refused_in_one_line(tmp_path, recording):
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file at all\n")
    for path, reason in [
        (tmp_path / "missing.mcap", "no such file"),
        (empty, "empty file"),
        (text, "not a readable MCAP"),
        (truncated, ""),
    ]:
        with pytest.raises(fmt.RecordingError) as caught:
            fmt.open_recording(path)
        assert reason in str(caught.value) and "\n" not in str(caught.value)
