"""When a replayed sample goes out, and the stamp and ``seq`` it goes out with: plain logic, no bus.

A replay keeps the recording's timing (or runs it ``rate`` times faster) from the moment it starts, and
stamps every sample with the wall-clock time it is due, so consumers that refuse stale frames (the
featurizer refuses frames older than 2 s) take it. With ``--loop`` every pass starts one sample period
after the last one ended and shifts each key's ``seq`` by the number of samples the key had, so a
consumer that drops duplicate or older frames (by ``seq`` or stamp) sees a stream that never goes
back. ``scene_seq`` is kept: the frames show the same scenes again.

    timeline = Timeline(start_ns=first_ns, end_ns=last_ns, samples_per_key=counts, rate=1.0, wall_start_s=time.time())
    due = timeline.due_s(pass_index, log_time_ns)  # when to publish
    changes = timeline.restamped(pass_index, path, log_time_ns, message.stamp, message.seq)  # stamp, seq
    message = dataclasses.replace(message, **changes)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Timeline:
    """The schedule of a replay: recorded times mapped onto the wall clock, pass after pass."""

    start_ns: int  # the first replayed sample's log time
    end_ns: int  # the last one's
    samples_per_key: dict[str, int]  # each replayed key's sample count in one pass
    rate: float = 1.0  # replay speed: 2.0 is twice as fast
    wall_start_s: float = 0.0  # when the first pass starts, s since the epoch
    _first_seq: dict[str, int] = field(default_factory=dict)
    _seq_span: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"the replay rate must be > 0, got {self.rate}")

    @property
    def pass_s(self) -> float:
        """Wall-clock seconds one pass takes: the recording's span and one period of its busiest key."""
        span_s = (self.end_ns - self.start_ns) / 1e9
        busiest = max(self.samples_per_key.values(), default=1)
        period_s = span_s / (busiest - 1) if busiest > 1 else 0.0
        return (span_s + period_s) / self.rate

    def due_s(self, pass_index: int, log_time_ns: int) -> float:
        """The wall-clock time (s since the epoch) a sample logged at ``log_time_ns`` is due in a pass."""
        return self.wall_start_s + pass_index * self.pass_s + (log_time_ns - self.start_ns) / 1e9 / self.rate

    def restamped(self, pass_index: int, key_path: str, log_time_ns: int, stamp: Any, seq: Any) -> dict[str, Any]:
        """The new ``stamp`` and ``seq`` of a sample (only the fields it has), for ``dataclasses.replace``."""
        changes: dict[str, Any] = {}
        if isinstance(stamp, float):
            # the stamp moves with the sample: a stamp a little off its log time stays as far off
            changes["stamp"] = self.due_s(pass_index, log_time_ns) + (stamp - log_time_ns / 1e9) / self.rate
        if isinstance(seq, int) and not isinstance(seq, bool):
            first = self._first_seq.setdefault(key_path, seq)
            span = self._seq_span.get(key_path)
            if pass_index == 0:
                self._seq_span[key_path] = max(span or 0, seq - first + 1)
            changes["seq"] = seq + pass_index * (self._seq_span.get(key_path) or 0)
        return changes
