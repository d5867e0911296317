"""Payload limits (issue 20, point 5): every key's ``max_bytes`` is checked before decoding, on samples,
recorded samples, requests and replies; zenoh's own reassembly is bounded too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zenoh

from graspling.shared import codec, guards, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig, request_raw, zenoh_config
from graspling.shared.errors import BAD_REQUEST, OVERSIZED, RpcError
from tests.waiting import wait_for_server, wait_until


def world_state(scene_seq: int) -> m.WorldState:
    return m.WorldState(
        stamp=1.0,
        seq=scene_seq,
        scene_seq=scene_seq,
        names=["table"],
        positions=np.zeros((1, 3)),
        orientations=np.array([[0.0, 0.0, 0.0, 1.0]]),
    )


def test_an_oversized_sample_is_dropped_unread_and_counted(peer_pair: tuple[Bus, Bus]) -> None:
    listener, talker = peer_pair
    got: list[m.WorldState] = []
    recorded: list[bytes] = []
    subscription = listener.subscribe(keys.WORLD_STATE, got.append)
    raw = listener.subscribe_raw(keys.WORLD_STATE, lambda payload, _ns: recorded.append(payload))
    publisher = talker.publisher(keys.WORLD_STATE)
    wait_until(publisher.has_subscribers, 5, "the subscribers")
    key_expr = keys.WORLD_STATE.under(talker.namespace)
    talker.session.put(key_expr, b"\x00" * (keys.WORLD_STATE.max_bytes + 1))
    publisher.put(world_state(3))
    wait_until(lambda: got and recorded, 5, "the legal sample after the oversized one")
    assert [state.scene_seq for state in got] == [3]
    assert subscription.stats.oversized == 1 and subscription.stats.malformed == 0
    assert "exceeds the key's 65536" in (subscription.stats.last_error or "")
    assert raw.oversized == 1 and raw.received == 1 and len(recorded) == 1


def test_an_oversized_request_is_refused_unread_as_a_bad_request(peer_pair: tuple[Bus, Bus]) -> None:
    server_bus, client = peer_pair
    handled: list[m.PlaceRequest] = []

    def place(request: m.PlaceRequest) -> m.PlaceReply:
        handled.append(request)
        return m.PlaceReply(scene_seq=1, position=np.zeros(3), orientation=np.array([0.0, 0.0, 0.0, 1.0]))

    server = server_bus.serve(keys.WORLD_PLACE, place)
    wait_for_server(client, keys.WORLD_PLACE)
    size = keys.WORLD_PLACE.max_bytes + 10
    with pytest.raises(RpcError) as raised:
        request_raw(client.session, keys.WORLD_PLACE, client.namespace, b"\x01" * size, timeout=5)
    assert raised.value.code == BAD_REQUEST
    assert raised.value.message == f"payload of {size} bytes exceeds the key's {keys.WORLD_PLACE.max_bytes}"
    assert not handled and server.oversized == 1
    # the server lives on, and a legal request is answered
    assert client.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=5).scene_seq == 1


def test_an_oversized_reply_is_refused_unread(peer_pair: tuple[Bus, Bus]) -> None:
    server_bus, client = peer_pair
    key_expr = keys.WORLD_TRUTH.under(server_bus.namespace)
    big = b"\x02" * (keys.WORLD_TRUTH.max_bytes + 1)
    queryable = server_bus.session.declare_queryable(key_expr, lambda query: query.reply(key_expr, big), complete=True)
    try:
        wait_for_server(client, keys.WORLD_TRUTH)
        before = guards.OVERSIZED_REPLIES.value
        with pytest.raises(RpcError) as raised:
            client.call(keys.WORLD_TRUTH, m.Empty(), timeout=5)
        assert raised.value.code == OVERSIZED and f"{len(big)} bytes" in raised.value.message
        assert guards.OVERSIZED_REPLIES.value == before + 1
    finally:
        queryable.undeclare()


def test_every_key_fits_under_zenohs_message_limit() -> None:
    assert max(key.max_bytes for key in keys.ALL) * 2 <= guards.MAX_MESSAGE_BYTES
    conf = zenoh_config(BusConfig(mode="peer", connect=[], listen=[]))
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == guards.MAX_MESSAGE_BYTES


def test_a_zenoh_file_that_sets_the_message_limit_keeps_it(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(json.dumps({"transport": {"link": {"rx": {"max_message_size": 16 * guards.MIB}}}}))
    conf = zenoh_config(BusConfig(mode="peer", connect=[], listen=[], zenoh_config=str(path)))
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == 16 * guards.MIB


def test_a_message_beyond_zenohs_limit_is_dropped_and_the_link_lives(peer_pair: tuple[Bus, Bus]) -> None:
    listener, talker = peer_pair
    sizes: list[int] = []
    key_expr = keys.BENCH_FRAMES.under(listener.namespace)
    subscriber = listener.session.declare_subscriber(key_expr, lambda sample: sizes.append(len(sample.payload)))
    try:
        publisher = talker.session.declare_publisher(key_expr, congestion_control=zenoh.CongestionControl.BLOCK)
        wait_until(lambda: publisher.matching_status.matching, 5, "the subscriber")
        publisher.put(b"\x03" * (guards.MAX_MESSAGE_BYTES + guards.MIB))
        frame = codec.encode_payload(
            m.PointCloudFrame(stamp=1.0, seq=1, scene_seq=1, points=np.zeros((480, 640, 3), np.float32))
        )
        publisher.put(bytes(frame))
        wait_until(lambda: sizes, 10, "the full-size frame after the oversized message")
        assert sizes == [len(frame)], "zenoh reassembled the message beyond its limit"
        publisher.undeclare()
    finally:
        subscriber.undeclare()
