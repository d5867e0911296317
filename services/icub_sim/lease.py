"""The arm's lease: one commander at a time, and the arm put away when its commander goes silent.

Bus-free bookkeeping (``service.py`` binds it to ``icub/right_arm/lease`` and wraps every motion rpc
in :meth:`ArmLease.motion`); the clock is injectable, so the tests step time instead of sleeping:

    nice -n 10 .venv/bin/python -m pytest -q tests/icub_sim/test_lease.py

* A motion request (or a claim) of owner A takes the free lease for A; every motion of A and every
  renew moves its expiry to now + ttl; a release frees it. While A holds it, another owner's motion,
  claim, renew or release is refused ``busy``, naming A, before anything moves.
* A lease never lapses while a motion of its holder runs (or waits for the arm): a motion counts as
  use from its request to its reply, and renews the lease when it ends.
* When the ttl passes with no motion and no renew, the holder is taken to be gone (crashed, hung, cut
  off): :class:`LeaseWatchdog` then opens the hand and sends the arm home, holding the motion lock so
  that no motion runs meanwhile; until it has, the lapsed lease still refuses other owners.

docs/icub-sim.md, "One commander at a time", says why and how this stands to iCub's own practice.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from typing import Protocol, TypeVar

from graspling.services.icub_sim.safety import Refused
from graspling.shared.errors import BAD_REQUEST, BUSY, NOT_FOUND, NOT_READY
from graspling.shared.messages import LeaseReply, LeaseRequest

log = logging.getLogger("graspling.icub_sim")

DEFAULT_TTL_S = 15.0  # s; why this long: docs/icub-sim.md, "One commander at a time"
MAX_TTL_S = 600.0  # s, the longest a claim may ask for (a person typing `graspling bus call`s)
MIN_TTL_S = 0.5  # s, the shortest: below it a lease would lapse between a client's two calls
MAX_OWNER_CHARS = 200

R = TypeVar("R", bound="Owned")
T = TypeVar("T")


class Owned(Protocol):
    """A motion request: it names the owner it commands the arm for."""

    @property
    def owner(self) -> str: ...


def require_owner(owner: str) -> str:
    """The owner id, or ``bad_request`` when there is none (or it is not a short line of text)."""
    if not owner or not owner.strip() or len(owner) > MAX_OWNER_CHARS or not owner.isprintable():
        raise Refused(
            BAD_REQUEST,
            "a motion request must name its owner: the id of the one client commanding the arm, e.g. "
            '"owner": "alice@lab" (up to 200 printable characters); icub/right_arm/lease says who holds it',
            "owner",
        )
    return owner


@dataclass(frozen=True)
class LeaseView:
    """The lease at one moment: who holds it, how long it has left, its ttl, whether a motion runs."""

    holder: str | None
    remaining_s: float  # s until it lapses without a renew; 0 when free or already lapsed
    ttl_s: float
    moving: bool

    def to_reply(self) -> LeaseReply:
        """This view as the reply of ``icub/right_arm/lease``."""
        return LeaseReply(holder=self.holder, remaining_s=self.remaining_s, ttl_s=self.ttl_s, moving=self.moving)


class ArmLease:
    """Who may command the arm, and until when. Thread-safe; ``clock`` is in seconds (monotonic)."""

    def __init__(
        self,
        ttl_s: float = DEFAULT_TTL_S,
        max_ttl_s: float = MAX_TTL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(ttl_s) and math.isfinite(max_ttl_s)) or not 0 < ttl_s <= max_ttl_s:
            raise ValueError(f"the lease's ttl must be positive and at most its max ({ttl_s} s, max {max_ttl_s} s)")
        self.default_ttl_s = ttl_s
        self.max_ttl_s = max_ttl_s
        self.clock = clock
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._ttl_s = ttl_s
        self._expires = 0.0  # clock time at which the holder's lease lapses
        self._moving = 0  # motions of the holder between request and reply

    # ------------------------------------------------------------------------------------ the rpc

    def answer(self, request: LeaseRequest) -> LeaseReply:
        """``icub/right_arm/lease``: claim, renew, release or status; a refusal raises :class:`Refused`."""
        if request.action == "status":
            return self.view().to_reply()
        if request.action == "claim":
            return self.claim(request.owner, request.ttl_s).to_reply()
        if request.action == "renew":
            return self.renew(request.owner, request.ttl_s).to_reply()
        if request.action == "release":
            return self.release(request.owner).to_reply()
        raise Refused(
            BAD_REQUEST, f"unknown lease action {request.action!r}: claim, renew, release or status", "action"
        )

    def view(self) -> LeaseView:
        """Who holds the arm now."""
        with self._lock:
            return self._view()

    def claim(self, owner: str, ttl_s: float = 0.0) -> LeaseView:
        """Take the free lease for ``owner`` (or renew its own); ``ttl_s`` 0 keeps the ttl (new: the default)."""
        with self._lock:
            self._take(owner, ttl_s)
            return self._view()

    def renew(self, owner: str, ttl_s: float = 0.0) -> LeaseView:
        """Keep ``owner``'s lease alive; ``not_found`` when it holds none (it lapsed, or never took one)."""
        require_owner(owner)
        with self._lock:
            if self._holder is None:
                raise Refused(
                    NOT_FOUND,
                    f"{owner!r} holds no lease on the arm (it lapsed, or was never taken): claim it, or move",
                    "owner",
                )
            self._take(owner, ttl_s)
            return self._view()

    def release(self, owner: str) -> LeaseView:
        """Free ``owner``'s lease (nothing to do when the arm is free); ``busy`` when another holds it."""
        require_owner(owner)
        with self._lock:
            if self._holder is None:
                return self._view()
            if self._holder != owner:
                raise self._busy()
            if self._moving:
                raise Refused(NOT_READY, "a motion of yours runs: release the arm once it has answered", "owner")
            self._holder = None
            return self._view()

    # -------------------------------------------------------------------------------- the motions

    def motion(self, owner: str) -> AbstractContextManager[None]:
        """Hold the lease for ``owner`` from a motion's request to its reply (taking it when free).

        ``busy`` (or ``bad_request`` without an owner) is raised on entry, before anything moves; on
        exit the lease is renewed, so its ttl counts from the end of the motion.
        """
        return self._motion(owner)

    @contextmanager
    def _motion(self, owner: str) -> Iterator[None]:
        with self._lock:
            self._take(owner, 0.0)
            self._moving += 1
        try:
            yield
        finally:
            with self._lock:
                if self._holder == owner:
                    self._moving -= 1
                    self._expires = self.clock() + self._ttl_s

    def leased(self, handler: Callable[[R], T]) -> Callable[[R], T]:
        """``handler`` of a motion request, run under its owner's lease (see :meth:`motion`)."""

        def run(request: R) -> T:
            with self.motion(request.owner):
                return handler(request)

        return run

    # ---------------------------------------------------------------------------- the lapse

    def due(self) -> bool:
        """Whether the lease has lapsed: held, no motion of the holder, its ttl passed since the last use."""
        with self._lock:
            return self._lapsed()

    def lapse(self) -> str | None:
        """If the lease has lapsed, free it and return the holder that lost it; else None."""
        with self._lock:
            if not self._lapsed():
                return None
            lost, self._holder = self._holder, None
            return lost

    # ---------------------------------------------------------------------------- inside the lock

    def _lapsed(self) -> bool:
        return self._holder is not None and not self._moving and self.clock() >= self._expires

    def _take(self, owner: str, ttl_s: float) -> None:
        require_owner(owner)
        ttl = self._checked_ttl(ttl_s)
        if self._holder is not None and self._holder != owner:
            raise self._busy()
        if self._holder is None:
            self._holder, self._moving = owner, 0
            self._ttl_s = ttl or self.default_ttl_s
        elif ttl:
            self._ttl_s = ttl
        # a holder that lapsed but is back before the arm was put away keeps it: it was late, not gone
        self._expires = self.clock() + self._ttl_s

    def _checked_ttl(self, ttl_s: float) -> float:
        if ttl_s != 0.0 and not (math.isfinite(ttl_s) and MIN_TTL_S <= ttl_s <= self.max_ttl_s):
            raise Refused(BAD_REQUEST, f"ttl_s must be 0 (as it is) or {MIN_TTL_S} .. {self.max_ttl_s:g} s", "ttl_s")
        return ttl_s

    def _busy(self) -> Refused:
        if self._lapsed():
            return Refused(
                BUSY,
                f"the arm is held by {self._holder!r}, whose lease lapsed: the arm opens the hand and goes "
                "home first; call again in a moment",
                "owner",
            )
        doing = "; a motion of it runs" if self._moving else ""
        return Refused(
            BUSY,
            f"the arm is held by {self._holder!r} (its lease has {self._remaining():.1f} s left{doing}); "
            "wait for its release or for the lease to lapse",
            "owner",
        )

    def _remaining(self) -> float:
        if self._holder is None:
            return 0.0
        if self._moving:
            return self._ttl_s
        return max(0.0, self._expires - self.clock())

    def _view(self) -> LeaseView:
        return LeaseView(self._holder, self._remaining(), self._ttl_s, self._moving > 0)


class LeaseWatchdog:
    """Puts the arm away when its lease lapses: the hand opens and the arm goes home, then it is free.

    ``motion_lock`` is the lock every motion holds (:attr:`IcubSim.lock`): the watchdog takes it before
    it frees the lease, so the putting-away neither runs during a motion nor lets one in before it ends
    (a motion asked for meanwhile takes the freed lease and waits for the arm).
    """

    def __init__(
        self,
        lease: ArmLease,
        motion_lock: AbstractContextManager[object],
        put_away: Callable[[], None],
        period_s: float | None = None,
    ) -> None:
        self.lease = lease
        self.motion_lock = motion_lock
        self.put_away = put_away
        # a tenth of the ttl, within 0.05 .. 1 s: the arm is put away at most that late
        self.period_s = period_s if period_s is not None else min(1.0, max(0.05, lease.default_ttl_s / 10))
        self.lost: list[str] = []  # the holders whose lease lapsed, oldest first

    def check(self) -> str | None:
        """Put the arm away if the lease lapsed; the holder that lost it, or None."""
        if not self.lease.due():
            return None
        with self.motion_lock:
            lost = self.lease.lapse()
            if lost is None:  # renewed meanwhile
                return None
            log.warning(
                "the arm's lease of %r lapsed (no motion or renew for %.1f s): opening the hand, going home",
                lost,
                self.lease.view().ttl_s,
            )
            try:
                self.put_away()
            except Exception:  # a refused or timed-out home: the arm holds where it is, the lease is free
                log.exception("putting the arm away after the lease of %r lapsed failed", lost)
            self.lost.append(lost)
            return lost

    def run(self, stopping: threading.Event) -> None:
        """Check every ``period_s`` until ``stopping`` is set (the service's watchdog thread)."""
        while not stopping.wait(self.period_s):
            self.check()
