"""The arm's lease as plain logic: one owner at a time, renewals, release, the lapse and the putting-away.

Time is a hand-stepped clock, so nothing here sleeps; the watchdog's motion lock is a real lock.
"""

from __future__ import annotations

import threading

import pytest

from graspling.services.icub_sim.lease import ArmLease, LeaseWatchdog
from graspling.services.icub_sim.safety import Refused
from graspling.shared import messages as m


class Clock:
    """A clock the test steps by hand (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def lease(clock: Clock) -> ArmLease:
    return ArmLease(ttl_s=15.0, max_ttl_s=600.0, clock=clock)


def refusal(call) -> Refused:  # type: ignore[no-untyped-def]
    with pytest.raises(Refused) as refused:
        call()
    return refused.value


def test_a_first_motion_takes_the_lease_and_another_owner_is_refused_busy_naming_the_holder(lease: ArmLease) -> None:
    moved: list[str] = []
    with lease.motion("coordinator/run@lab"):
        moved.append("reach")
        busy = refusal(lambda: lease.motion("alice@lab").__enter__())
        assert busy.code == "busy" and "coordinator/run@lab" in str(busy) and "a motion of it runs" in str(busy)
    assert lease.view().holder == "coordinator/run@lab"
    busy = refusal(lambda: lease.motion("alice@lab").__enter__())
    assert busy.code == "busy" and busy.field == "owner" and "'coordinator/run@lab'" in str(busy)
    for action in ("claim", "renew", "release"):
        refused = refusal(lambda action=action: lease.answer(m.LeaseRequest(action=action, owner="alice@lab")))
        assert refused.code == "busy", action
    assert moved == ["reach"]


def test_the_holders_own_motions_go_on_and_each_renews_the_lease(lease: ArmLease, clock: Clock) -> None:
    with lease.motion("bob"):
        pass
    for _ in range(5):
        clock.advance(10.0)  # less than the ttl each time, 50 s in all
        with lease.motion("bob"):
            assert lease.view().moving
    view = lease.view()
    assert view.holder == "bob" and view.remaining_s == pytest.approx(15.0) and not view.moving
    assert not lease.due()


def test_release_lets_another_owner_in(lease: ArmLease) -> None:
    lease.claim("bob")
    assert lease.answer(m.LeaseRequest(action="release", owner="bob")).holder is None
    assert lease.release("bob").holder is None  # releasing a free arm is no error
    with lease.motion("alice"):
        pass
    assert lease.answer(m.LeaseRequest(action="status")) == m.LeaseReply(
        holder="alice", remaining_s=15.0, ttl_s=15.0, moving=False
    )


def test_a_request_without_an_owner_is_a_bad_request(lease: ArmLease) -> None:
    for owner in ("", "   ", "x" * 201, "two\nlines"):
        refused = refusal(lambda owner=owner: lease.motion(owner).__enter__())
        assert refused.code == "bad_request" and refused.field == "owner" and "owner" in str(refused)
    assert lease.view().holder is None


def test_renew_keeps_the_lease_and_is_refused_once_it_lapsed(lease: ArmLease, clock: Clock) -> None:
    refused = refusal(lambda: lease.renew("bob"))
    assert refused.code == "not_found"  # never taken
    lease.claim("bob")
    for _ in range(10):
        clock.advance(14.0)
        assert lease.renew("bob").remaining_s == pytest.approx(15.0)
    clock.advance(15.0)
    assert lease.due() and lease.lapse() == "bob" and lease.view().holder is None
    assert refusal(lambda: lease.renew("bob")).code == "not_found"


def test_a_lease_never_lapses_during_a_motion_and_counts_its_ttl_from_the_end(lease: ArmLease, clock: Clock) -> None:
    with lease.motion("bob"):
        clock.advance(40.0)  # a long motion (a timeout is 30 s of wall time)
        assert not lease.due() and lease.lapse() is None
    clock.advance(14.9)
    assert not lease.due()
    clock.advance(0.2)
    assert lease.due()


def test_a_claim_may_ask_for_its_own_ttl_within_the_max(lease: ArmLease, clock: Clock) -> None:
    assert lease.claim("person@terminal", ttl_s=300.0).ttl_s == 300.0
    clock.advance(200.0)
    with lease.motion("person@terminal"):  # a motion renews by the lease's own ttl
        pass
    clock.advance(299.0)
    assert not lease.due()
    assert refusal(lambda: lease.claim("person@terminal", ttl_s=601.0)).code == "bad_request"
    assert refusal(lambda: lease.claim("person@terminal", ttl_s=0.1)).code == "bad_request"


def test_a_lapsed_lease_refuses_others_until_the_arm_is_put_away_but_its_holder_may_come_back(
    lease: ArmLease, clock: Clock
) -> None:
    lease.claim("bob")
    clock.advance(16.0)
    busy = refusal(lambda: lease.claim("alice"))
    assert busy.code == "busy" and "lapsed" in str(busy) and "'bob'" in str(busy)
    with lease.motion("bob"):  # late, not gone: nothing was put away yet, so bob keeps the arm
        pass
    assert not lease.due() and lease.view().holder == "bob"


def test_the_watchdog_puts_the_arm_away_once_when_the_lease_lapses(lease: ArmLease, clock: Clock) -> None:
    put_away: list[str | None] = []
    watchdog = LeaseWatchdog(lease, threading.Lock(), lambda: put_away.append(lease.view().holder))
    assert watchdog.check() is None  # nobody holds it: nothing to do
    with lease.motion("bob"):
        clock.advance(60.0)
        assert watchdog.check() is None  # never during the holder's motion
    clock.advance(14.0)
    assert watchdog.check() is None and put_away == []
    clock.advance(2.0)
    assert watchdog.check() == "bob"
    assert put_away == [None]  # the lease was freed before the arm was put away
    assert watchdog.check() is None and watchdog.lost == ["bob"]
    with lease.motion("alice"):  # the arm is free again
        pass


class RecordingLock:
    """The motion lock, recording whether it is held (every motion holds it in icub-sim)."""

    def __init__(self) -> None:
        self.held = False
        self.entered = 0

    def __enter__(self) -> RecordingLock:
        self.held, self.entered = True, self.entered + 1
        return self

    def __exit__(self, *exc: object) -> None:
        self.held = False


def test_the_watchdog_frees_the_lease_and_puts_the_arm_away_holding_the_motion_lock(
    lease: ArmLease, clock: Clock
) -> None:
    motion_lock = RecordingLock()
    seen: list[tuple[bool, str | None]] = []
    watchdog = LeaseWatchdog(lease, motion_lock, lambda: seen.append((motion_lock.held, lease.view().holder)))
    lease.claim("bob")
    clock.advance(10.0)
    assert watchdog.check() is None and motion_lock.entered == 0  # not due: the lock is not even taken
    clock.advance(6.0)
    assert watchdog.check() == "bob"
    # no motion can run while the arm is put away, and none can start in the gap between the lapse and
    # the putting-away: a motion asked for meanwhile takes the freed lease and waits for the lock
    assert seen == [(True, None)] and not motion_lock.held


def test_a_failing_put_away_still_frees_the_lease(lease: ArmLease, clock: Clock) -> None:
    def refuse() -> None:
        raise Refused("timeout", "home overran its wall time")

    watchdog = LeaseWatchdog(lease, threading.Lock(), refuse)
    lease.claim("bob")
    clock.advance(15.0)
    assert watchdog.check() == "bob" and lease.view().holder is None


def test_the_watchdog_period_follows_the_ttl(clock: Clock) -> None:
    assert LeaseWatchdog(ArmLease(15.0, clock=clock), threading.Lock(), lambda: None).period_s == 1.0
    assert LeaseWatchdog(ArmLease(1.0, clock=clock), threading.Lock(), lambda: None).period_s == 0.1
    with pytest.raises(ValueError):
        ArmLease(0.0, clock=clock)
