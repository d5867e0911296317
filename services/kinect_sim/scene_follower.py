"""Following the world's ``scene_seq`` without being frozen by it: the rule, without the bus.

The camera shows the newest scene the world published, and a world never goes back, so a ``world/state``
older than the newest one seen is a late sample to ignore. Taken alone that rule freezes the camera: one
stray sample with a far-future ``scene_seq`` (a test tool, a second simulator, a corrupted message) and
every real state after it looks old; a world that restarts with a lower counter is ignored the same way.
:class:`SceneFollower` keeps the rule and bounds its cost:

* a state is **in line** when its ``scene_seq`` is at least the high mark and no further above it than the
  owner could have counted since the last state in line (``max_rate_hz`` per second, plus ``slack``);
  in-line states are taken;
* a state out of line (below the high mark, or a jump beyond what the owner could have reached) is
  ignored, and counted;
* when states keep coming out of line and none in line for ``resync_after_s`` (at least
  ``min_out_of_line`` of them), the owner is taken to publish that sequence now: the follower resyncs to
  it (:attr:`SceneFollower.resyncs`), and the caller logs it at warning.

A lone stray is ignored at once and costs nothing; a restarted world (or a stray taken as the first
state) is followed again after ``resync_after_s``. ``clock`` is injectable for the tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum


class Verdict(Enum):
    TAKE = "take"  # in line: the newest scene
    IGNORE = "ignore"  # out of line: late, or a jump the owner could not have made
    RESYNC = "resync"  # out of line for long enough: the owner's sequence now; take it


@dataclass(frozen=True)
class FollowerConfig:
    """How long the follower trusts its high mark over what keeps arriving."""

    resync_after_s: float = 1.0  # s of states all out of line (none in line) before resyncing to them
    min_out_of_line: int = 3  # and at least this many of them (world/state comes at 40 Hz)
    # icub-sim bumps scene_seq once per place or settled change, far less than once a millisecond (its
    # counter starts from the wall clock in ms for that reason)
    max_rate_hz: float = 1000.0
    slack: int = 1000  # counts above the high mark always in line, whatever the time since


class SceneFollower:
    """The high mark of a world's ``scene_seq``, and what to do with each new one (not thread-safe: the
    caller holds its own lock)."""

    def __init__(self, config: FollowerConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or FollowerConfig()
        self._clock = clock
        self.high: int | None = None  # the newest scene_seq taken
        self.ignored = 0  # states out of line, ignored
        self.resyncs = 0  # times the follower gave up its high mark for what the owner publishes
        self.last_resync: tuple[int, int] | None = None  # (old high mark, new one) of the last resync
        self._in_line_at = 0.0  # clock time of the last state in line
        self._out_since: float | None = None  # clock time of the first state out of line since then
        self._out_count = 0

    @property
    def pending(self) -> bool:
        """Whether the states since the last one in line were all out of line (a resync may be coming)."""
        return self._out_since is not None

    def offer(self, scene_seq: int) -> Verdict:
        """The verdict on a state showing ``scene_seq``; the high mark follows it."""
        now = self._clock()
        if self.high is None or self._in_line(scene_seq, now):
            self.high = scene_seq if self.high is None else max(self.high, scene_seq)
            self._in_line_at, self._out_since, self._out_count = now, None, 0
            return Verdict.TAKE
        self.ignored += 1
        if self._out_since is None:
            self._out_since = now
        self._out_count += 1
        if now - self._out_since >= self.config.resync_after_s and self._out_count >= self.config.min_out_of_line:
            self.last_resync = (self.high, scene_seq)
            self.resyncs += 1
            self.high = scene_seq
            self._in_line_at, self._out_since, self._out_count = now, None, 0
            return Verdict.RESYNC
        return Verdict.IGNORE

    def _in_line(self, scene_seq: int, now: float) -> bool:
        assert self.high is not None
        reachable = self.high + self.config.slack + self.config.max_rate_hz * max(now - self._in_line_at, 0.0)
        return self.high <= scene_seq <= reachable
