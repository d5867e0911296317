"""Waits for tests: each polls a condition until it holds and fails the test, naming what it waited
for, once its timeout has passed. Tests wait on these, never on a fixed sleep.

    from tests.waiting import wait_until, wait_for_port
    wait_for_port("127.0.0.1", 7447, timeout_s=10, what="the router to listen")
    received = wait_until(lambda: len(frames) >= 5 and frames, timeout_s=30, what="five frames")
"""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Callable
from typing import TypeVar

from graspling.shared.bus import Bus, Publisher
from graspling.shared.keys import AnyKey

T = TypeVar("T")

POLL_INTERVAL_S = 0.02  # short against every timeout here, long enough not to load a busy machine


class WaitTimeout(AssertionError):
    """A condition did not hold within its timeout: the test fails with what it waited for."""


def wait_until(
    predicate: Callable[[], T],
    timeout_s: float,
    what: str,
    interval_s: float = POLL_INTERVAL_S,
    process: subprocess.Popen | None = None,  # type: ignore[type-arg]
) -> T:
    """Poll ``predicate`` until it returns something truthy and return that value.

    Fails with :class:`WaitTimeout` naming ``what`` after ``timeout_s``, or at once when ``process``
    (the program the condition depends on) has exited.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if process is not None and process.poll() is not None:
            raise WaitTimeout(f"waiting for {what}: the process exited with code {process.returncode}")
        if time.monotonic() >= deadline:
            raise WaitTimeout(f"waited {timeout_s:g} s for {what}")
        time.sleep(interval_s)  # not a wait: the poll interval of a wait that has a deadline


def wait_for_answer(
    call: Callable[[], T],
    timeout_s: float,
    what: str,
    retry_on: tuple[type[BaseException], ...] = (Exception,),
    interval_s: float = 0.1,
    process: subprocess.Popen | None = None,  # type: ignore[type-arg]
) -> T:
    """Repeat ``call`` while it raises one of ``retry_on`` (a service still starting); its first result.

    Fails naming ``what`` and the last error after ``timeout_s``, or when ``process`` exited.
    """
    errors: list[BaseException] = []

    def attempt() -> tuple[T] | None:
        try:
            return (call(),)  # wrapped: a falsy reply is an answer too
        except retry_on as error:
            errors[:] = [error]
            return None

    try:
        return wait_until(attempt, timeout_s, what, interval_s, process)[0]
    except WaitTimeout as timeout:
        last = f"; last error: {type(errors[0]).__name__}: {errors[0]}" if errors else ""
        raise WaitTimeout(f"{timeout}{last}") from None


def wait_for_port(host: str, port: int, timeout_s: float, what: str, process: subprocess.Popen | None = None) -> None:  # type: ignore[type-arg]
    """Wait until a TCP connection to ``host:port`` is accepted (a server listens there)."""

    def accepts() -> bool:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return True
        except OSError:
            return False

    wait_until(accepts, timeout_s, f"{what} ({host}:{port} to accept connections)", process=process)


def wait_for_peers(listener: Bus, connector: Bus, timeout_s: float = 5.0) -> None:
    """Wait until two sessions see each other as connected peers."""

    def connected() -> bool:
        return str(listener.session.zid()) in {str(zid) for zid in connector.session.info.peers_zid()}

    wait_until(connected, timeout_s, "the two peer sessions to connect")


def wait_for_server(client: Bus, key: AnyKey, timeout_s: float = 5.0) -> None:
    """Wait until ``client`` sees a queryable answering ``key`` (zenoh's matching status of a querier)."""
    querier = client.session.declare_querier(key.under(client.namespace))
    try:
        wait_until(lambda: querier.matching_status.matching, timeout_s, f"a server for {key.path} to be visible")
    finally:
        querier.undeclare()


def wait_for_subscriber(publisher: Publisher, timeout_s: float = 5.0) -> None:  # type: ignore[type-arg]
    """Wait until a subscriber matches ``publisher``'s key."""
    wait_until(publisher.has_subscribers, timeout_s, f"a subscriber to {publisher.key.path}")


def wait_for_token(observer: Bus, service: str, timeout_s: float, process: subprocess.Popen | None = None) -> dict:  # type: ignore[type-arg]
    """Wait until ``service``'s liveliness token is visible to ``observer``; return the parsed token."""

    def token() -> dict[str, str] | None:
        return next((entry for entry in observer.alive(timeout_s=0.2) if entry["service"] == service), None)

    return wait_until(token, timeout_s, f"{service}'s liveliness token", process=process)
