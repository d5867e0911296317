"""Only the owner speaks for a key, and a lost router is named as such (issue 20, points 2 and 7).

The first call of each key per bus asks every server (``QueryTarget.ALL``): two repliers stop the caller
with :class:`DuplicateServer` naming both; one replier costs no wait. A call that gets no answer because
the session lost its router says so (:class:`RouterLost`) instead of blaming the key's owner.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.errors import DuplicateServer, RouterLost, RpcUnavailable
from tests.conftest import running_router
from tests.waiting import wait_for_server, wait_until


def client_bus(endpoint: str) -> Bus:
    return Bus.open(BusConfig(mode="client", connect=[endpoint]))


CATALOG = m.ObjectCatalog(objects=[])


def impostor_queryable(bus: Bus):  # type: ignore[no-untyped-def]
    """A plain zenoh queryable answering world/objects with a made-up catalog: the impostor."""
    key_expr = keys.WORLD_OBJECTS.under(bus.namespace)
    payload = bytes(codec.encode_payload(CATALOG))
    return bus.session.declare_queryable(key_expr, lambda query: query.reply(key_expr, payload), complete=True)


@pytest.fixture
def three_clients(router_endpoint: str) -> Iterator[tuple[Bus, Bus, Bus]]:
    buses = [client_bus(router_endpoint) for _ in range(3)]
    try:
        yield buses[0], buses[1], buses[2]
    finally:
        for bus in buses:
            bus.close()


def test_two_servers_of_one_key_stop_the_first_call_naming_both(three_clients: tuple[Bus, Bus, Bus]) -> None:
    owner, impostor, caller = three_clients
    owner.serve(keys.WORLD_OBJECTS, lambda _request: CATALOG)
    owner.declare_alive("icub-sim", "1.0")
    declared = impostor_queryable(impostor)
    try:
        wait_for_server(caller, keys.WORLD_OBJECTS)
        wait_until(lambda: len(caller.alive()) == 1, 5, "the owner's token")
        started = time.monotonic()
        with pytest.raises(DuplicateServer) as raised:
            caller.call(keys.WORLD_OBJECTS, m.Empty(), timeout=5)
        assert time.monotonic() - started < 3.0, "the duplicate check waited for its timeout"
        text = str(raised.value)
        assert raised.value.code == "duplicate_server" and raised.value.key == "world/objects"
        assert str(owner.session.zid()) in text and str(impostor.session.zid()) in text
        assert "@graspling/alive/icub-sim/1.0/" in text
    finally:
        declared.undeclare()


def test_one_server_answers_the_first_call_at_once(three_clients: tuple[Bus, Bus, Bus]) -> None:
    owner, _other, caller = three_clients
    owner.serve(keys.WORLD_OBJECTS, lambda _request: CATALOG)
    wait_for_server(caller, keys.WORLD_OBJECTS)
    started = time.monotonic()
    assert caller.call(keys.WORLD_OBJECTS, m.Empty()) == CATALOG
    assert time.monotonic() - started < 1.0, "the first call (every server asked) was not ended by its one reply"


def test_later_calls_go_to_one_server(three_clients: tuple[Bus, Bus, Bus]) -> None:
    owner, impostor, caller = three_clients
    owner.serve(keys.WORLD_OBJECTS, lambda _request: CATALOG)
    wait_for_server(caller, keys.WORLD_OBJECTS)
    assert caller.call(keys.WORLD_OBJECTS, m.Empty()) == CATALOG
    declared = impostor_queryable(impostor)
    try:
        for _ in range(3):  # best-matching: one answer each, no refusal once the key was checked
            assert caller.call(keys.WORLD_OBJECTS, m.Empty()) == CATALOG
    finally:
        declared.undeclare()


@pytest.fixture
def killable_router() -> Iterator[tuple[str, subprocess.Popen]]:  # type: ignore[type-arg]
    with running_router() as router:
        yield router


def test_a_call_after_the_router_died_names_the_router(killable_router: tuple[str, subprocess.Popen]) -> None:  # type: ignore[type-arg]
    endpoint, router = killable_router
    server, caller = client_bus(endpoint), client_bus(endpoint)
    try:
        server.serve(keys.WORLD_PLACE, lambda _r: m.PlaceReply(1, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])))
        wait_for_server(caller, keys.WORLD_PLACE)
        assert caller.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1)).scene_seq == 1
        router.send_signal(signal.SIGKILL)
        router.wait(5)
        wait_until(lambda: not list(caller.session.info.routers_zid()), 10, "the client to see its router gone")
        with pytest.raises(RouterLost) as raised:
            caller.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=2)
        assert str(raised.value) == f"the router at {endpoint} is lost during world/place"
        assert raised.value.endpoint == endpoint
    finally:
        caller.close()
        server.close()


def test_a_key_nobody_serves_is_still_unavailable_with_the_router_up(router_endpoint: str) -> None:
    caller = client_bus(router_endpoint)
    try:
        wait_until(lambda: list(caller.session.info.routers_zid()), 5, "the router")
        with pytest.raises(RpcUnavailable):
            caller.call(keys.WORLD_PLACE, m.PlaceRequest(object="cup", x=-0.3, y=0.1), timeout=2)
    finally:
        caller.close()
