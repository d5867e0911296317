"""The wire codec: round trips, validation, structured decode errors, and plain-msgpack readability."""

from __future__ import annotations

import struct

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from graspling.shared import codec
from graspling.shared import messages as m

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def vec(n: int):  # type: ignore[no-untyped-def]
    return hnp.arrays(np.float64, (n,), elements=st.floats(-1e6, 1e6, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(
    stamp=finite,
    seq=st.integers(0, 2**62),
    joints=vec(7),
    hand=hnp.arrays(np.float64, st.integers(0, 20), elements=st.floats(-10, 10)),
    palm=vec(3),
    quat=vec(4),
    moving=st.booleans(),
)
def test_arm_state_round_trips(stamp, seq, joints, hand, palm, quat, moving):  # type: ignore[no-untyped-def]
    message = m.ArmState(
        stamp=stamp,
        seq=seq,
        arm_joints=joints,
        hand_joints=hand,
        palm_position=palm,
        palm_orientation=quat,
        moving=moving,
    )
    decoded = codec.decode(codec.encode(message), m.ArmState)
    assert decoded.stamp == stamp and decoded.seq == seq and decoded.moving == moving
    for name in ("arm_joints", "hand_joints", "palm_position", "palm_orientation"):
        np.testing.assert_array_equal(getattr(decoded, name), getattr(message, name))
        assert getattr(decoded, name).dtype == np.float64


@settings(max_examples=40, deadline=None)
@given(
    fingers=st.lists(
        st.builds(
            m.FingerContact,
            finger=st.sampled_from(["index", "thumb"]),
            contact=st.booleans(),
            taxel_sum=st.floats(0, 1e4),
            stopped_by=st.sampled_from(["threshold", "limit"]),
        ),
        max_size=5,
    ),
    contact=st.booleans(),
)
def test_nested_messages_round_trip(fingers, contact):  # type: ignore[no-untyped-def]
    message = m.GraspReply(fingers=fingers, contact=contact)
    assert codec.decode(codec.encode(message), m.GraspReply) == message


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nan_fraction=st.floats(0.0, 1.0))
def test_point_cloud_round_trips_with_nan_and_without_copy(seed, nan_fraction):  # type: ignore[no-untyped-def]
    # Full frames are too big for hypothesis to draw element by element: draw the seed and NaN share.
    rng = np.random.default_rng(seed)
    points = rng.normal(0.0, 2.0, (480, 640, 3)).astype(np.float32)
    points[rng.random((480, 640)) < nan_fraction] = np.nan
    message = m.PointCloudFrame(stamp=1.0, seq=2, scene_seq=3, points=points)
    payload = bytes(codec.encode(message))  # as a subscriber gets it from zenoh
    decoded = codec.decode(payload, m.PointCloudFrame)
    np.testing.assert_array_equal(decoded.points, points)
    # Decoded without a copy: the array is a read-only view into the payload itself.
    assert not decoded.points.flags.writeable
    assert not decoded.points.flags.owndata


def test_large_and_small_encoders_write_identical_bytes() -> None:
    rng = np.random.default_rng(0)
    message = m.PointCloudFrame(stamp=1.5, seq=7, scene_seq=9, points=rng.random((480, 640, 3), dtype=np.float32))
    body = codec.to_builtins(message) | {"_schema": "PointCloudFrame", "_v": 1}
    assert bytes(codec.encode(message)) == codec.pack(body)


def _plain_array(code: int, data: bytes) -> np.ndarray:
    """What a client with nothing but msgpack and numpy does with graspling's array extension."""
    assert code == 1
    dtype_len = data[0]
    dtype = data[1 : 1 + dtype_len].decode()
    ndim = data[1 + dtype_len]
    shape = struct.unpack_from(f"<{ndim}I", data, 2 + dtype_len)
    return np.frombuffer(data, dtype=dtype, offset=2 + dtype_len + 4 * ndim).reshape(shape)


@pytest.mark.parametrize(
    "message",
    [
        m.ArmState(
            stamp=1.0,
            seq=1,
            arm_joints=np.arange(7.0),
            hand_joints=np.zeros(9),
            palm_position=np.ones(3),
            palm_orientation=np.array([0, 0, 0, 1.0]),
        ),
        m.SkinFrame(stamp=2.0, seq=5, taxels=np.arange(192, dtype=np.uint8)),
        m.PointCloudFrame(stamp=3.0, seq=1, scene_seq=4, points=np.full((480, 640, 3), np.nan, np.float32)),
        m.GraspReply(
            fingers=[m.FingerContact(finger="thumb", contact=True, taxel_sum=12.5, stopped_by="threshold")],
            contact=True,
        ),
        m.ErrorReply(code="bad_request", message="no", field="$.target"),
    ],
)
def test_plain_msgpack_client_decodes_every_field(message) -> None:  # type: ignore[no-untyped-def]
    plain = msgpack.unpackb(bytes(codec.encode(message)), ext_hook=lambda code, data: _plain_array(code, data))
    assert plain["_schema"] == type(message).SCHEMA and plain["_v"] == type(message).VERSION
    for name, value in codec.to_builtins(message).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(plain[name], value)
            assert plain[name].dtype == value.dtype
        elif isinstance(value, list):
            assert plain[name] == [codec.to_builtins(item) for item in value]
        else:
            assert plain[name] == value


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (b"", None),
        (b"\xc1garbage", None),
        (codec.encode(m.SkinFrame(stamp=1.0, seq=1, taxels=np.zeros(192, np.uint8))), "_schema"),
        (codec.pack({"_schema": "ReachRequest", "_v": 1, "target": np.zeros(3)}), "_schema"),  # the old version
        (codec.pack({"_schema": "ReachRequest", "_v": 2, "target": np.zeros(4)}), "$.target"),
        (codec.pack({"_schema": "ReachRequest", "_v": 2, "target": np.zeros(3, np.float32)}), "$.target"),
        (codec.pack({"_schema": "ReachRequest", "_v": 2, "target": np.array([0.0, np.nan, 0.0])}), "$.target"),
        (codec.pack({"_schema": "ReachRequest", "_v": 2, "target": np.zeros(3), "style": "sideways"}), "$.style"),
        (codec.pack({"_schema": "ReachRequest", "_v": 2, "target": [0.0, 0.0, 0.0]}), "$.target"),
        (codec.pack({"_schema": "ReachRequest", "_v": 2}), None),
        (
            codec.pack({"_schema": "ReachRequest", "_v": 2, "target": np.zeros(3), "duration_s": float("inf")}),
            "$.duration_s",
        ),
    ],
)
def test_invalid_payloads_raise_structured_errors(payload: bytes, field: str | None) -> None:
    with pytest.raises(codec.DecodeError) as raised:
        codec.decode(payload, m.ReachRequest)
    assert raised.value.reason
    if field is not None:
        assert raised.value.field == field


def test_malformed_array_extension_is_an_error_not_a_crash() -> None:
    import msgspec

    bad_ext = msgspec.msgpack.Ext(1, b"\x03<f8\x01\x05\x00\x00\x00" + b"\x00" * 8)  # says 5 floats, has 1
    payload = msgspec.msgpack.encode({"_schema": "ReachRequest", "_v": 2, "target": bad_ext})
    with pytest.raises(codec.DecodeError, match="malformed array"):
        codec.decode(payload, m.ReachRequest)
    with pytest.raises(codec.DecodeError):
        codec.decode(
            msgspec.msgpack.encode({"_schema": "ReachRequest", "_v": 2, "target": msgspec.msgpack.Ext(7, b"")}),
            m.ReachRequest,
        )


def test_validate_refuses_nan_before_it_reaches_the_bus() -> None:
    with pytest.raises(codec.DecodeError, match="NaN"):
        codec.validate(m.PlaceRequest(object="cup", x=float("nan"), y=0.1))


def test_a_reused_buffer_holds_the_same_bytes_as_a_fresh_encoding() -> None:
    rng = np.random.default_rng(1)
    buffer = bytearray()
    frames = [
        m.PointCloudFrame(stamp=1.0, seq=1, scene_seq=2, points=rng.random((480, 640, 3), dtype=np.float32)),
        m.PointCloudFrame(stamp=2.0, seq=2, scene_seq=2, points=rng.random((100, 640, 3), dtype=np.float32)),
        m.PointCloudFrame(stamp=3.0, seq=3, scene_seq=2, points=rng.random((2, 2, 3), dtype=np.float32)),
        m.PointCloudFrame(stamp=4.0, seq=4, scene_seq=2, points=rng.random((480, 640, 3), dtype=np.float32)),
    ]
    for frame in frames * 2:  # growing, shrinking, small (not written into the buffer), large again
        payload = codec.encode_reusing(frame, buffer)
        assert bytes(payload) == codec.encode(frame)  # (only full frames would pass decode's shape check)
        if frame.points.shape == (480, 640, 3):
            np.testing.assert_array_equal(codec.decode(bytes(payload), m.PointCloudFrame).points, frame.points)
    assert codec.encode_reusing(frames[0], buffer) is buffer
