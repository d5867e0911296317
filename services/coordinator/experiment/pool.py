"""Run independent units of work on several robots at once, one thread per robot.

With one robot the jobs run inline on the caller's thread (so Ctrl-C lands where it is expected and a
run is exactly reproducible); with more, each robot's thread takes the next job from a shared queue.
Results come back in job order. The first job that raises stops the others from taking new jobs; once
the running ones finished, the error is raised on the caller's thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

R = TypeVar("R")  # a robot
T = TypeVar("T")


class RobotPool(Generic[R]):
    """Robots that take jobs; ``stop()`` lets each finish its current job and take no more."""

    def __init__(self, robots: Sequence[R], stopping: threading.Event | None = None) -> None:
        """``stopping``: an event someone else may set to stop the pool (a signal handler, say)."""
        if not robots:
            raise ValueError("a pool needs at least one robot")
        self.robots = list(robots)
        self.stopping = stopping or threading.Event()

    def stop(self) -> None:
        self.stopping.set()

    def map(self, jobs: Sequence[Callable[[R], T]]) -> list[T]:
        """Run every job on some robot; the results in job order."""
        if len(self.robots) == 1:
            results = []
            for job in jobs:
                if self.stopping.is_set():
                    raise Interrupted("stopped before every job ran")
                results.append(job(self.robots[0]))
            return results
        pending: queue.Queue[int] = queue.Queue()
        for index in range(len(jobs)):
            pending.put(index)
        results_by_index: dict[int, T] = {}
        errors: list[BaseException] = []
        lock = threading.Lock()

        def work(robot: R) -> None:
            while not self.stopping.is_set():
                with lock:
                    if errors:
                        return
                try:
                    index = pending.get_nowait()
                except queue.Empty:
                    return
                try:
                    result = jobs[index](robot)
                except BaseException as error:  # carried to the caller's thread
                    with lock:
                        errors.append(error)
                    return
                with lock:
                    results_by_index[index] = result

        threads = [
            threading.Thread(target=work, args=(robot,), name=f"robot-{i}", daemon=True)
            for i, robot in enumerate(self.robots)
        ]
        for thread in threads:
            thread.start()
        try:
            for thread in threads:
                while thread.is_alive():
                    thread.join(0.2)
        except KeyboardInterrupt:
            self.stop()  # the robots finish the trial they are in, so the journal stays whole
            for thread in threads:
                thread.join(60.0)
            raise
        if errors:
            raise errors[0]
        if len(results_by_index) < len(jobs):
            raise Interrupted("stopped before every job ran")
        return [results_by_index[i] for i in range(len(jobs))]


class Interrupted(Exception):
    """The pool was stopped before every job ran."""
