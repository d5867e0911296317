"""The newest message of a subscription, and waiting for one that fits (``Bus.latest``'s holder)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Latest(Generic[T]):
    """Keeps the newest message of a subscription and lets a thread wait for one that fits."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._message: T | None = None
        self._received_at = 0.0

    def __call__(self, message: T) -> None:
        with self._condition:
            self._message = message
            self._received_at = time.monotonic()
            self._condition.notify_all()

    def get(self, max_age_s: float | None = None) -> T | None:
        """The newest message, or None if none arrived (or it is older than ``max_age_s``)."""
        with self._condition:
            if max_age_s is not None and time.monotonic() - self._received_at > max_age_s:
                return None
            return self._message

    def wait_for(self, predicate: Callable[[T], bool], timeout_s: float) -> T | None:
        """Block until the newest message satisfies ``predicate``; None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._condition:
            while self._message is None or not predicate(self._message):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._condition.wait(remaining)
            return self._message
