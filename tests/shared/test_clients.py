"""The typed clients over real zenoh sessions on loopback, and a bus's view of another namespace."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from graspling.shared import clients, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.clients import IcubClient, WorldClient
from graspling.shared.errors import CallFailed, RpcError, RpcUnavailable
from graspling.shared.keys import Kind
from tests.waiting import wait_until

SECOND_ROBOT = "graspling/sim2"


def answered(call):  # type: ignore[no-untyped-def]
    """``call()``'s reply once the route to the server is known, None until then."""
    try:
        return call()
    except RpcUnavailable:
        return None


def test_a_client_sends_its_keys_request_and_returns_the_reply(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    reaches: list[m.ReachRequest] = []

    def reach(request: m.ReachRequest) -> m.ReachReply:
        reaches.append(request)
        return m.ReachReply(
            reached=True, error_m=0.0, palm_position=request.target, palm_orientation=np.array([0.0, 0.0, 0.0, 1.0])
        )

    server.serve(keys.ARM_REACH, reach)
    icub = IcubClient(client)
    reply = wait_until(
        lambda: answered(lambda: icub.reach(np.array([-0.3, 0.1, 0.05]), "top", 1.0)), 5.0, "a reach reply"
    )
    assert isinstance(reply, m.ReachReply) and reply.reached
    assert reaches[-1].style == "top" and reaches[-1].duration_s == 1.0 and reaches[-1].owner == icub.owner
    np.testing.assert_allclose(reaches[-1].target, [-0.3, 0.1, 0.05])


def test_silence_raises_call_failed_or_what_the_callers_policy_makes_of_it(peer_pair: tuple[Bus, Bus]) -> None:
    _, client = peer_pair
    with pytest.raises(CallFailed):
        WorldClient(client).objects(timeout_s=0.5)

    class Lost(Exception):
        pass

    def lost(key: keys.AnyKey, error: CallFailed) -> Exception:
        return Lost(key.owner, key.path)

    with pytest.raises(Lost) as raised:
        WorldClient(client, on_silence=lost).objects(timeout_s=0.5)
    assert raised.value.args == ("icub-sim", "world/objects")


def test_structured_errors_pass_through_any_silence_policy(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair

    def refuse(request: m.PlaceRequest) -> m.PlaceReply:
        raise RpcError("not_found", f"no object {request.object!r}", "object")

    server.serve(keys.WORLD_PLACE, refuse)
    world = WorldClient(client, on_silence=lambda key, error: AssertionError("answered, not silent"))

    def place() -> RpcError | None:
        try:
            world.place("mystery", -0.3, 0.1)
        except RpcError as error:
            return error
        except AssertionError:
            return None
        return None

    error = wait_until(place, 5.0, "the structured refusal")
    assert error is not None and (error.code, error.field) == ("not_found", "object")


def test_a_view_shares_the_session_under_another_namespace(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    server.view(SECOND_ROBOT).serve(keys.WORLD_OBJECTS, lambda request: m.ObjectCatalog(objects=[]))
    view = client.view(SECOND_ROBOT)
    assert view.session is client.session and view.namespace == SECOND_ROBOT
    assert client.view(SECOND_ROBOT) is view and client.view(client.namespace) is client
    reply = wait_until(
        lambda: answered(lambda: WorldClient(view).objects(timeout_s=2.0)), 5.0, "the catalog in the view"
    )
    assert isinstance(reply, m.ObjectCatalog)
    with pytest.raises(CallFailed):
        WorldClient(client).objects(timeout_s=0.5)  # nothing answers in the first robot's namespace


def test_every_rpc_a_service_answers_has_a_client() -> None:
    source = inspect.getsource(clients)
    served = [key for key in keys.ALL if key.kind is Kind.RPC and key.owner != "bench"]
    names = [name for name, value in vars(keys).items() if any(value is key for key in served)]
    missing = [name for name in names if f"keys.{name}" not in source]
    assert not missing, f"rpc keys without a client method: {missing}"
