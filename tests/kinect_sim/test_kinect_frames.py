"""The snapshot store: newest frame, waiting for a scene, timeouts, shutdown."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import pytest

from graspling.services.kinect_sim.frames import FrameStore, StoreClosed, snapshot_request_problem
from tests.waiting import wait_until


@dataclass(frozen=True)
class Frame:
    seq: int
    scene_seq: int


def test_answers_at_once_when_a_new_enough_frame_is_there():
    store: FrameStore[Frame] = FrameStore()
    store.put(Frame(1, 4))
    started = time.monotonic()
    assert store.wait_for(3, timeout_s=5.0) == Frame(1, 4)
    assert store.wait_for(4, timeout_s=5.0) == Frame(1, 4)
    assert time.monotonic() - started < 0.5


def test_waits_for_the_scene_then_answers_the_newest():
    store: FrameStore[Frame] = FrameStore()
    store.put(Frame(1, 1))

    def publish() -> None:
        for seq, scene in ((2, 1), (3, 2), (4, 3)):
            time.sleep(0.05)  # not a wait: frames that come later, as a camera's do
            store.put(Frame(seq, scene))

    thread = threading.Thread(target=publish)
    started = time.monotonic()
    thread.start()
    frame = store.wait_for(2, timeout_s=5.0)
    thread.join(timeout=5.0)
    assert frame is not None and frame.scene_seq >= 2 and frame.seq >= 3
    assert 0.05 < time.monotonic() - started < 2.0


def test_times_out_with_none():
    store: FrameStore[Frame] = FrameStore()
    store.put(Frame(1, 1))
    started = time.monotonic()
    assert store.wait_for(2, timeout_s=0.2) is None
    assert 0.19 < time.monotonic() - started < 2.0
    assert store.wait_for(2, timeout_s=0.0) is None


def test_close_wakes_waiters():
    store: FrameStore[Frame] = FrameStore()
    errors: list[BaseException] = []

    def wait() -> None:
        try:
            store.wait_for(1, timeout_s=10.0)
        except StoreClosed as error:
            errors.append(error)

    thread = threading.Thread(target=wait)
    thread.start()
    wait_until(store.waiting, 5.0, "the thread to wait on the store")
    store.close()
    thread.join(timeout=2.0)
    assert not thread.is_alive() and len(errors) == 1


@pytest.mark.parametrize(
    "scene, timeout, field",
    [
        (-1, 1.0, "min_scene_seq"),
        (0, -0.1, "timeout_s"),
        (0, 1e9, "timeout_s"),
        (0, float("inf"), "timeout_s"),
    ],
)
def test_absurd_requests_are_refused(scene, timeout, field):
    problem = snapshot_request_problem(scene, timeout)
    assert problem is not None and problem[1] == field


def test_sensible_requests_pass():
    assert snapshot_request_problem(0, 0.0) is None
    assert snapshot_request_problem(10**9, 10.0) is None
