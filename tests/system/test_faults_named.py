"""Faults named right (issue 20, points 2 and 7), at the coordinator's bus adapter.

* A robot whose router is SIGKILLed: its next call says the router is lost (not icub-sim), and the retry
  policy's wait is for the router, which returns once a router listens on the endpoint again.
* Two liveliness tokens of one service in one namespace: the stack refuses to go on, naming both.
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from graspling.services.coordinator.buslab import BusRobot
from graspling.services.coordinator.experiment.lab import ROUTER, RouterLost
from graspling.services.coordinator.supervision.stack import DuplicateService, Stack
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import free_port, graspling_cmd, stop_process
from tests.waiting import wait_for_port, wait_for_server, wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(120)]


def router(port: int) -> subprocess.Popen:  # type: ignore[type-arg]
    process = subprocess.Popen(
        graspling_cmd("router", "--listen", f"tcp/127.0.0.1:{port}"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    wait_for_port("127.0.0.1", port, timeout_s=15, what="the router", process=process)
    return process


def grasped(_request: m.GraspRequest) -> m.GraspReply:
    return m.GraspReply(fingers=[], contact=True)


def test_a_lost_router_is_named_and_waited_for() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    first = router(port)
    second = None
    hand = Bus.open(BusConfig(mode="client", connect=[endpoint]))
    coordinator = Bus.open(BusConfig(mode="client", connect=[endpoint]))
    try:
        hand.serve(keys.HAND_GRASP, grasped)
        wait_for_server(coordinator, keys.HAND_GRASP)
        robot = BusRobot(coordinator)
        assert robot.grasp().contact
        first.send_signal(signal.SIGKILL)
        first.wait(5)
        wait_until(lambda: not list(coordinator.session.info.routers_zid()), 10, "the router to be gone")
        with pytest.raises(RouterLost) as raised:
            robot.grasp()
        assert str(raised.value) == f"the router at {endpoint} is lost during icub/right_hand/grasp"
        assert raised.value.service == ROUTER
        assert not robot.wait_for(ROUTER, 0.5), "waited for a router that is not there"
        second = router(port)
        assert robot.wait_for(ROUTER, 30.0), "the client did not find the restarted router"
        wait_for_server(coordinator, keys.HAND_GRASP, timeout_s=30)
        assert robot.grasp().contact
    finally:
        coordinator.close()
        hand.close()
        for process in (first, second):
            if process is not None:
                stop_process(process)


def test_two_tokens_of_one_service_stop_the_stack_naming_both(router_endpoint: str, tmp_path: Path) -> None:
    real = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    second = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    observer = Bus.open(BusConfig(mode="client", connect=[router_endpoint]))
    try:
        real.declare_alive("icub-sim", "0.1.0")
        stack = Stack(BusConfig(connect=[router_endpoint]), ["graspling"], tmp_path)
        wait_until(lambda: "icub-sim" not in stack.missing(observer).get("graspling", []), 10, "the real token")
        second.declare_alive("icub-sim", "9.9.9")
        wait_until(lambda: len(observer.alive()) == 2, 10, "the second token")
        with pytest.raises(DuplicateService) as raised:
            stack.missing(observer)
        text = str(raised.value)
        assert "@graspling/alive/icub-sim/0.1.0/" in text and "@graspling/alive/icub-sim/9.9.9/" in text
        with pytest.raises(DuplicateService):
            stack.ensure(observer, start=False)
    finally:
        for bus in (observer, second, real):
            bus.close()
