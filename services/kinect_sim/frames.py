"""The newest frame, and waiting for one that shows a given scene (``kinect/snapshot``).

The store also says whether anyone is waiting (:meth:`FrameStore.waiting`): the camera measures frames
only while someone subscribes to its streams or waits here, so an idle camera costs no CPU.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

# s; the rpc answers snapshot requests one at a time, so one long wait would hold up every other caller;
# callers give up after the key table's 10 s anyway.
MAX_SNAPSHOT_WAIT_S = 10.0


class HasSceneSeq(Protocol):
    @property
    def seq(self) -> int: ...

    @property
    def scene_seq(self) -> int: ...


F = TypeVar("F", bound=HasSceneSeq)


class StoreClosed(RuntimeError):
    """The store was closed (the service is stopping) while a caller waited."""


class FrameStore(Generic[F]):
    """Holds the newest frame; lets callers wait, with a timeout, for one showing scene N or later."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._newest: F | None = None
        self._puts = 0  # how many times a frame was put: a put after a request means "checked since"
        self._closed = False
        self._waiters: list[Callable[[], bool]] = []  # each waiting caller's "is the newest frame mine?"

    def put(self, frame: F) -> None:
        """Replace the newest frame (or put the same one again: it still shows the scene) and wake
        everyone waiting."""
        with self._condition:
            self._newest = frame
            self._puts += 1
            self._condition.notify_all()

    def puts(self) -> int:
        """How many times a frame was put so far: pass it to :meth:`wait_for` as ``after_put``."""
        with self._condition:
            return self._puts

    def forget(self) -> None:
        """Drop the newest frame (the world it shows is gone); waiters wait for the next one."""
        with self._condition:
            self._newest = None

    def newest(self) -> F | None:
        """The newest frame, or None before the first."""
        with self._condition:
            return self._newest

    def waiting(self) -> bool:
        """Whether a caller is waiting for a frame the store does not hold yet. A caller whose frame has
        just been put, but who has not woken up to take it, is not waiting: no frame is made for it."""
        with self._condition:
            return any(not ready() for ready in self._waiters)

    def wait_for(self, min_scene_seq: int, timeout_s: float, after_put: int | None = None) -> F | None:
        """The newest frame with ``scene_seq >= min_scene_seq`` (and put after the ``after_put``-th put,
        when given: a frame the camera confirmed after that moment), waiting up to ``timeout_s`` for one;
        None on timeout. Raises :class:`StoreClosed` if the store closes meanwhile."""

        def ready() -> bool:
            frame = self._newest
            return self._closed or (
                frame is not None and frame.scene_seq >= min_scene_seq and (after_put is None or self._puts > after_put)
            )

        with self._condition:
            self._waiters.append(ready)
            try:
                satisfied = self._condition.wait_for(ready, timeout=max(timeout_s, 0.0))
            finally:
                self._waiters.remove(ready)
            if self._closed:
                raise StoreClosed("the camera is stopping")
            return self._newest if satisfied else None

    def close(self) -> None:
        """Wake every waiter with :class:`StoreClosed`; later waits fail at once."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()


def snapshot_request_problem(min_scene_seq: int, timeout_s: float) -> tuple[str, str] | None:
    """Why a snapshot request makes no sense, as (message, field), or None when it is fine."""
    if min_scene_seq < 0:
        return f"min_scene_seq must be >= 0, got {min_scene_seq}", "min_scene_seq"
    if not math.isfinite(timeout_s) or not 0.0 <= timeout_s <= MAX_SNAPSHOT_WAIT_S:
        return f"timeout_s must lie in [0, {MAX_SNAPSHOT_WAIT_S:g}] s, got {timeout_s}", "timeout_s"
    return None
