"""The clients' side of the arm's lease over real zenoh sessions: owners on every motion, the keeper."""

from __future__ import annotations

import os
import socket
import threading
from typing import TypeVar

import numpy as np

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.clients import CaregiverClient, IcubClient, default_owner
from graspling.shared.errors import RpcError, RpcUnavailable
from tests.waiting import wait_until

T = TypeVar("T")
TTL_S = 0.4  # the fake robot's lease: a renew every 0.1 s


class FakeRobot:
    """icub-sim's motion and lease keys, recording (what, owner) of every request."""

    def __init__(self, bus: Bus, refuse_renew: str | None = None, refuse_motion: str | None = None) -> None:
        self.seen: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.refuse_renew = refuse_renew
        self.refuse_motion = refuse_motion
        palm = {"palm_position": np.zeros(3), "palm_orientation": np.array([0.0, 0.0, 0.0, 1.0])}
        bus.serve(keys.ARM_REACH, lambda r: self._motion("reach", r.owner, m.ReachReply(True, 0.0, **palm)))
        bus.serve(keys.HAND_GRASP, lambda r: self._motion("grasp", r.owner, m.GraspReply(fingers=[], contact=False)))
        bus.serve(keys.ARM_LIFT, lambda r: self._motion("lift", r.owner, m.LiftReply(False, 0, **palm)))
        bus.serve(keys.HAND_OPEN, lambda r: self._motion("open", r.owner, m.MotionReply(True, **palm)))
        bus.serve(keys.ARM_HOME, lambda r: self._motion("home", r.owner, m.MotionReply(True, **palm)))
        bus.serve(keys.ARM_LEASE, self._lease)

    def _motion(self, what: str, owner: str, reply: T) -> T:
        with self.lock:
            self.seen.append((what, owner))
        if self.refuse_motion:
            raise RpcError(self.refuse_motion, "the arm is held by 'someone@else'", "owner")
        return reply

    def _lease(self, request: m.LeaseRequest) -> m.LeaseReply:
        with self.lock:
            self.seen.append((request.action, request.owner))
        if request.action == "renew" and self.refuse_renew:
            raise RpcError(self.refuse_renew, f"{request.owner!r} holds no lease on the arm", "owner")
        holder = None if request.action == "release" else request.owner
        return m.LeaseReply(holder=holder, remaining_s=TTL_S, ttl_s=TTL_S)

    def count(self, what: str) -> int:
        with self.lock:
            return sum(1 for seen, _owner in self.seen if seen == what)


def first_answer(call):  # type: ignore[no-untyped-def]
    """``call()``'s reply once the route to the server is known."""

    def attempt():  # type: ignore[no-untyped-def]
        try:
            return (call(),)
        except RpcUnavailable:
            return None

    return wait_until(attempt, 5.0, "an answer")[0]


def test_every_motion_carries_the_owner_and_the_caregiver_the_callers(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    robot = FakeRobot(server)
    corrections: list[m.CorrectRequest] = []

    def correct(request: m.CorrectRequest) -> m.CorrectReply:
        corrections.append(request)
        return m.CorrectReply(correction=np.zeros(3), palm_before=np.zeros(3), palm_after=np.zeros(3))

    server.serve(keys.CAREGIVER_CORRECT, correct)
    with IcubClient(client, owner="alice@lab") as icub:
        first_answer(lambda: icub.reach(np.array([-0.3, 0.1, 0.05]), "top", 1.0))
        icub.grasp(m.GraspRequest(taxel_threshold=5.0))
        icub.lift(0.1)
        icub.open_hand()
        icub.home()
        first_answer(lambda: CaregiverClient(client, owner=icub.owner).correct("side", 0))
    motions = [(what, owner) for what, owner in robot.seen if what in ("reach", "grasp", "lift", "open", "home")]
    assert motions == [(what, "alice@lab") for what in ("reach", "grasp", "lift", "open", "home")]
    assert corrections[-1].owner == "alice@lab"
    assert robot.seen[-1] == ("release", "alice@lab")  # leaving the block gave the arm up


def test_the_keeper_renews_from_the_first_motion_until_release(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    robot = FakeRobot(server)
    icub = IcubClient(client, owner="alice@lab")
    assert icub.keeper is not None and not icub.keeper.running  # nothing moved: nothing to keep
    first_answer(lambda: icub.reach(np.array([-0.3, 0.1, 0.05]), "top", 1.0))
    assert icub.keeper.running
    wait_until(lambda: robot.count("renew") >= 4, 10.0, "four renews, a quarter of the ttl apart")
    assert icub.release().holder is None
    assert not icub.keeper.running and robot.seen[-1] == ("release", "alice@lab")
    icub.home()  # a motion after the release takes the arm again, and keeps it
    assert icub.keeper.running
    icub.close()
    assert not icub.keeper.running


def test_a_refused_renew_ends_the_keeper_and_a_busy_motion_starts_none(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    FakeRobot(server, refuse_renew="not_found")
    icub = IcubClient(client, owner="alice@lab")
    first_answer(icub.home)
    wait_until(lambda: not icub.keeper.running, 10.0, "the keeper to stop (the lease lapsed)")
    icub.close()


def test_a_busy_motion_starts_no_keeper(peer_pair: tuple[Bus, Bus]) -> None:
    server, client = peer_pair
    FakeRobot(server, refuse_motion="busy")
    icub = IcubClient(client, owner="bob@lab")

    def refused() -> RpcError | None:
        try:
            icub.home()
        except RpcError as error:
            return error
        except RpcUnavailable:
            return None
        return None

    error = wait_until(refused, 5.0, "the busy refusal")
    assert error is not None and error.code == "busy" and "someone@else" in error.message
    assert icub.keeper is not None and not icub.keeper.running


def test_the_default_owner_names_the_program_the_host_and_the_process() -> None:
    assert default_owner("calibrate") == f"calibrate@{socket.gethostname()}:{os.getpid()}"
