"""The arm's lease over a real bus: icub-sim in its own process with a 2 s lease, two clients.

A second owner's motion while another holds the arm is refused ``busy`` naming the holder and moves
nothing; the holder's motions go on, its keeper holds the arm through a pause longer than the ttl;
a release lets the other in; a holder gone silent loses the arm, which opens the hand and goes home.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, request_raw
from graspling.shared.clients import IcubClient
from graspling.shared.errors import RpcError
from tests.conftest import service_beside
from tests.waiting import wait_for_answer, wait_until

pytestmark = pytest.mark.timeout(300)

TTL_S = 2.0
AWAY = np.array([-0.30, 0.25, 0.10])  # a top reach in free space, well away from home
ELSEWHERE = np.array([-0.32, 0.22, 0.12])


@pytest.fixture(scope="module")
def running() -> Iterator[Bus]:
    flags = ("--seed", "0", "--lease-ttl-s", str(TTL_S))
    with service_beside("graspling.services.icub_sim.service", *flags) as (test_bus, service):
        wait_for_answer(
            lambda: test_bus.call(keys.ARM_LEASE, m.LeaseRequest(action="status"), timeout=5.0),
            90.0,
            "icub-sim to answer the lease",
            interval_s=0.3,
            process=service,
        )
        yield test_bus
    assert service.returncode == 0


class LatestArm:
    """The newest arm state, and how many have come."""

    def __init__(self) -> None:
        self.state: m.ArmState | None = None
        self.count = 0
        self.lock = threading.Lock()

    def __call__(self, state: m.ArmState) -> None:
        with self.lock:
            self.state, self.count = state, self.count + 1

    def fresh(self) -> m.ArmState:
        """A state published after this call (the arm at rest, as it stands now)."""
        with self.lock:
            seen = self.count
        return wait_until(lambda: self.count > seen + 2 and self.state, 10.0, "fresh arm states")


def status(bus: Bus) -> m.LeaseReply:
    return bus.call(keys.ARM_LEASE, m.LeaseRequest(action="status"))


def busy(call) -> RpcError:  # type: ignore[no-untyped-def]
    with pytest.raises(RpcError) as refused:
        call()
    assert refused.value.code == "busy", refused.value
    return refused.value


def test_one_owner_at_a_time_and_the_holder_keeps_the_arm_through_a_pause(running: Bus) -> None:
    bus = running
    arm = LatestArm()
    subscription = bus.subscribe(keys.ARM_STATE, arm)
    alice = IcubClient(bus, owner="alice@test")
    bob = IcubClient(bus, owner="bob@test")
    try:
        assert alice.reach(AWAY, "top", 1.0).error_m < 0.03
        held = status(bus)
        assert held.holder == "alice@test" and held.ttl_s == TTL_S
        before = arm.fresh().arm_joints.copy()
        for motion in (
            lambda: bob.reach(ELSEWHERE, "top", 1.0),
            bob.grasp,
            lambda: bob.lift(0.05),
            bob.open_hand,
            bob.home,
            bob.claim,
        ):
            refused = busy(motion)
            assert "alice@test" in refused.message and refused.field == "owner"
        assert not bob.keeper.running  # busy: bob holds nothing to keep
        np.testing.assert_allclose(arm.fresh().arm_joints, before, atol=1e-9)  # 0 rad moved
        # alice pauses (training, say) for longer than the ttl: her keeper holds the arm meanwhile
        renewed = alice.keeper.renewals
        wait_until(lambda: alice.keeper.renewals >= renewed + 6, 20.0, "alice's keeper to renew six times")
        assert status(bus).holder == "alice@test"
        np.testing.assert_allclose(arm.fresh().arm_joints, before, atol=1e-9)  # nobody put the arm away
        assert alice.reach(ELSEWHERE, "top", 1.0).error_m < 0.03  # the holder's own motions go on
        alice.release()
        assert status(bus).holder is None and not alice.keeper.running
        assert bob.reach(AWAY, "top", 1.0).error_m < 0.03  # the release let bob in
        assert status(bus).holder == "bob@test"
        bob.home()
    finally:
        alice.close()
        bob.close()
        subscription.close()
    assert status(bus).holder is None


def test_a_motion_without_an_owner_is_a_bad_request_that_moves_nothing(running: Bus) -> None:
    bus = running
    for key, request in (
        (keys.ARM_REACH, m.ReachRequest(target=AWAY, style="top", duration_s=1.0)),
        (keys.ARM_HOME, m.MotionRequest()),
        (keys.HAND_GRASP, m.GraspRequest()),
    ):
        with pytest.raises(RpcError) as refused:
            request_raw(bus.session, key, bus.namespace, codec.encode(request), timeout=10.0)
        assert refused.value.code == "bad_request" and refused.value.field == "owner"
        assert "must name its owner" in refused.value.message
    assert status(bus).holder is None


def test_a_silent_holder_loses_the_arm_which_opens_the_hand_and_goes_home(running: Bus) -> None:
    bus = running
    arm = LatestArm()
    subscription = bus.subscribe(keys.ARM_STATE, arm)
    try:
        # raw calls: no keeper, as a client that crashed after its motion
        home = bus.call(keys.ARM_HOME, m.MotionRequest(owner="carol@test"), timeout=60.0)
        at_home = arm.fresh()
        bus.call(keys.ARM_REACH, m.ReachRequest(target=AWAY, style="top", duration_s=1.0, owner="carol@test"))
        bus.call(keys.HAND_GRASP, m.GraspRequest(owner="carol@test"))  # closes on nothing: the hand shuts
        closed = arm.fresh()
        assert np.linalg.norm(closed.palm_position - home.palm_position) > 0.05
        assert np.abs(closed.hand_joints - at_home.hand_joints).max() > 0.3
        assert status(bus).holder == "carol@test"
        wait_until(lambda: status(bus).holder is None, 30.0, "carol's lease to lapse")

        def home_again() -> m.ArmState | None:
            state = arm.fresh()
            away_m = float(np.linalg.norm(state.palm_position - home.palm_position))
            return state if not state.moving and away_m < 0.01 else None

        put_away = wait_until(home_again, 60.0, "the arm home")
        np.testing.assert_allclose(put_away.hand_joints, at_home.hand_joints, atol=0.05)  # the hand opened
        # the arm is free for the next owner
        dave = IcubClient(bus, owner="dave@test")
        try:
            assert dave.claim().holder == "dave@test"
        finally:
            dave.close()
    finally:
        subscription.close()
