"""Bus helpers over real zenoh sessions on loopback: rpc, structured errors, pub/sub, liveliness."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, request_raw
from graspling.shared.errors import RpcError, RpcTimeout, RpcUnavailable
from tests.waiting import wait_for_server, wait_for_subscriber, wait_for_token, wait_until


def place_handler(request: m.PlaceRequest) -> m.PlaceReply:
    if request.object == "unknown":
        raise RpcError("not_found", f"no object {request.object!r}", "object")
    return m.PlaceReply(
        scene_seq=7, position=np.array([request.x, request.y, 0.0]), orientation=np.array([0.0, 0.0, 0.0, 1.0])
    )


def test_rpc_answers_results_and_structured_errors(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    server.serve(keys.WORLD_PLACE, place_handler)
    wait_for_server(client, keys.WORLD_PLACE)
    reply = client.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=5)
    assert isinstance(reply, m.PlaceReply) and reply.scene_seq == 7
    np.testing.assert_allclose(reply.position, [-0.3, 0.1, 0.0])
    with pytest.raises(RpcError) as raised:
        client.call(keys.WORLD_PLACE, m.PlaceRequest(object="unknown", x=-0.3, y=0.1), timeout=5)
    assert (raised.value.code, raised.value.field) == ("not_found", "object")


def test_a_crashing_handler_answers_internal_and_the_server_lives(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    calls = []

    def flaky(request: m.Empty) -> m.ObjectCatalog:
        calls.append(request)
        if len(calls) == 1:
            raise ZeroDivisionError("boom")
        return m.ObjectCatalog(objects=[])

    server.serve(keys.WORLD_OBJECTS, flaky)
    wait_for_server(client, keys.WORLD_OBJECTS)
    with pytest.raises(RpcError) as raised:
        client.call(keys.WORLD_OBJECTS, m.Empty(), timeout=5)
    assert raised.value.code == "internal" and "boom" in raised.value.message
    assert client.call(keys.WORLD_OBJECTS, m.Empty(), timeout=5) == m.ObjectCatalog(objects=[])


def test_ten_thousand_malformed_payloads_each_get_a_structured_error(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    server.serve(keys.WORLD_PLACE, place_handler)
    wait_for_server(client, keys.WORLD_PLACE)
    rng = np.random.default_rng(0)
    shapes = [
        lambda i: rng.bytes(int(rng.integers(0, 200))),  # random bytes
        lambda i: codec.pack({"_schema": "PlaceRequest", "_v": 1, "object": i, "x": "far", "y": None}),
        lambda i: codec.pack({"_schema": "PlaceRequest", "_v": 1, "object": "cup", "x": float("nan"), "y": 0.0}),
        lambda i: codec.pack({"_schema": "Empty", "_v": 1}),
        lambda i: codec.pack([1, 2, 3]),
        lambda i: b"",
    ]
    codes: dict[str, int] = {}
    for i in range(10_000):
        payload = shapes[i % len(shapes)](i)
        with pytest.raises(RpcError) as raised:
            request_raw(client.session, keys.WORLD_PLACE, client.namespace, payload, timeout=5)
        codes[raised.value.code] = codes.get(raised.value.code, 0) + 1
    assert codes == {"bad_request": 10_000}
    reply = client.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=5)
    assert reply.scene_seq == 7


def test_no_responder_and_a_slow_responder_are_told_apart(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    started = time.monotonic()
    with pytest.raises(RpcUnavailable):
        client.call(keys.WORLD_OBJECTS, m.Empty(), timeout=3)
    assert time.monotonic() - started < 2.5

    release = threading.Event()

    def slow(request: m.Empty) -> m.Transform:
        release.wait(5)
        return m.Transform(
            source_frame="kinect", target_frame="robot", stated_error_m=0.0, stated_error_deg=0.0, matrix=np.eye(4)
        )

    server.serve(keys.KINECT_TF, slow)
    wait_for_server(client, keys.KINECT_TF)
    with pytest.raises(RpcTimeout):
        client.call(keys.KINECT_TF, m.Empty(), timeout=0.5)
    release.set()


def test_pub_sub_delivers_validated_messages_and_counts_drops(peer_pair: tuple[Bus, Bus]) -> None:
    publisher_bus, subscriber_bus = peer_pair
    got: list[m.SkinFrame] = []
    subscription = subscriber_bus.subscribe(keys.SKIN, got.append)
    publisher = publisher_bus.publisher(keys.SKIN)
    wait_for_subscriber(publisher)
    for seq in (0, 1, 2, 5, 6):  # the publisher skips 3 and 4
        publisher.put(m.SkinFrame(stamp=time.time(), seq=seq, taxels=np.full(192, seq, np.uint8)))
    wait_until(lambda: len(got) >= 5, 5, "five skin frames")
    assert [frame.seq for frame in got] == [0, 1, 2, 5, 6]
    assert subscription.stats.dropped == 2 and subscription.stats.malformed == 0
    # Garbage on the key is counted, never handed to the callback.
    publisher_bus.session.put(keys.SKIN.under(publisher_bus.namespace), b"\x00junk")
    wait_until(lambda: subscription.stats.malformed, 5, "the garbage sample to be counted")
    assert subscription.stats.malformed == 1 and len(got) == 5
    with pytest.raises(codec.DecodeError):
        publisher.put(m.SkinFrame(stamp=float("nan"), seq=7, taxels=np.zeros(192, np.uint8)))


def test_liveliness_tokens_name_service_version_and_contract(peer_pair: tuple[Bus, Bus]) -> None:
    service_bus, observer = peer_pair
    service_bus.declare_alive("icub-sim", "9.9.9")
    wait_for_token(observer, "icub-sim", 5)
    alive = observer.alive()
    assert [(a["service"], a["version"], a["contract"]) for a in alive] == [
        ("icub-sim", "9.9.9", str(keys.CONTRACT_VERSION))
    ]


def test_namespaces_keep_two_robots_apart(peer_pair: tuple[Bus, Bus]) -> None:
    listener, connector = peer_pair
    robot2 = listener.view("graspling/sim2")
    robot2.serve(keys.WORLD_PLACE, place_handler)
    caller2 = connector.view("graspling/sim2")
    wait_for_server(caller2, keys.WORLD_PLACE)
    with pytest.raises(RpcUnavailable):
        connector.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=2)
    assert caller2.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=5).scene_seq == 7
    robot2.close()


def test_zenoh_config_turns_multicast_off_and_sets_endpoints() -> None:
    from graspling.shared.bus import BusConfig, zenoh_config

    conf = zenoh_config(BusConfig(mode="client", connect=["tcp/127.0.0.1:1"]))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert "tcp/127.0.0.1:1" in conf.get_json("connect/endpoints")
    assert isinstance(conf, zenoh.Config)
