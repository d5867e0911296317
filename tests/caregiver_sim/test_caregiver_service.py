"""caregiver-sim on a real bus against a stand-in robot: it pushes the hand under the caller's owner id.

The caregiver moves the arm on behalf of whoever called ``caregiver/correct``: every reach it makes
carries the request's ``owner``, so the caller's lease on the arm covers the correction; a request
naming no owner is refused before anything moves.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from graspling.services.caregiver_sim.caregiver import Caregiver
from graspling.services.caregiver_sim.service import Config, serve
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.errors import RpcError, RpcUnavailable
from tests.caregiver_sim.test_caregiver import RULES, ToyArm
from tests.waiting import wait_until

pytestmark = pytest.mark.timeout(60)


class StandInRobot:
    """world/objects, world/truth, icub/right_arm/reach and the arm state of a robot whose palm goes where
    it is sent (truth = belief), recording the owner of every reach."""

    def __init__(self, bus: Bus, stopping: threading.Event) -> None:
        self.palm = np.array([-0.30, 0.24, 0.05])
        self.reach_owners: list[str] = []
        bus.serve(keys.WORLD_OBJECTS, lambda _r: m.ObjectCatalog(objects=[self._can()]))
        bus.serve(keys.WORLD_TRUTH, lambda _r: self._truth())
        bus.serve(keys.ARM_REACH, self._reach)
        publisher = bus.publisher(keys.ARM_STATE)
        self.thread = threading.Thread(target=self._publish, args=(publisher, stopping), daemon=True)
        self.thread.start()

    @staticmethod
    def _can() -> m.CatalogObject:
        return m.CatalogObject("soup_can", "training", "cylinder", 0.3, 1.0, np.array([0.066] * 2 + [0.1]), np.ones(3))

    def _truth(self) -> m.WorldTruth:
        return m.WorldTruth(
            scene_seq=1,
            object="soup_can",
            object_height_m=0.0,
            joint_offsets=np.zeros(7),
            torso_offsets=np.zeros(3),
            object_position=np.array([-0.33, 0.14, 0.0]),
            object_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
            object_size=np.array([0.066, 0.066, 0.1]),
            palm_position=self.palm.copy(),
        )

    def _reach(self, request: m.ReachRequest) -> m.ReachReply:
        self.reach_owners.append(request.owner)
        self.palm = np.array(request.target, dtype=float)
        return m.ReachReply(True, 0.0, self.palm.copy(), np.array([0.0, 0.0, 0.0, 1.0]))

    def _publish(self, publisher, stopping: threading.Event) -> None:  # type: ignore[no-untyped-def]
        seq = 0
        while not stopping.wait(0.01):
            seq += 1
            publisher.put(
                m.ArmState(
                    stamp=time.time(),
                    seq=seq,
                    arm_joints=np.zeros(7),
                    hand_joints=np.zeros(16),
                    palm_position=self.palm.copy(),
                    palm_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
                )
            )


@pytest.fixture
def caregiver(peer_pair: tuple[Bus, Bus]) -> Iterator[tuple[Bus, StandInRobot]]:
    robot_bus, caregiver_bus = peer_pair
    stopping = threading.Event()
    robot = StandInRobot(robot_bus, stopping)
    config = Config()
    config.person.noise_m = 0.0
    service = threading.Thread(target=serve, args=(config, caregiver_bus, stopping), daemon=True)
    service.start()
    try:
        yield robot_bus, robot
    finally:
        stopping.set()
        service.join(5.0)
        robot.thread.join(5.0)


def correct(bus: Bus, owner: str) -> m.CorrectReply | RpcError | None:
    """The correction's reply, its structured refusal, or None while caregiver-sim is not reachable yet."""
    request = m.CorrectRequest(style="side", placed_position=np.array([-0.33, 0.14, 0.0]), owner=owner)
    try:
        return bus.call(keys.CAREGIVER_CORRECT, request)
    except RpcError as error:
        return error
    except RpcUnavailable:
        return None


def test_every_push_carries_the_callers_owner(caregiver: tuple[Bus, StandInRobot]) -> None:
    bus, robot = caregiver
    reply = wait_until(lambda: correct(bus, "coordinator/run-1@lab"), 20.0, "a correction")
    assert isinstance(reply, m.CorrectReply), reply
    assert robot.reach_owners and set(robot.reach_owners) == {"coordinator/run-1@lab"}
    assert np.linalg.norm(reply.correction) > 0.001


def test_a_correction_naming_no_owner_is_refused_before_any_push(caregiver: tuple[Bus, StandInRobot]) -> None:
    bus, robot = caregiver
    error = wait_until(lambda: correct(bus, ""), 20.0, "the refusal")
    assert isinstance(error, RpcError) and error.code == "bad_request" and error.field == "owner"
    assert robot.reach_owners == []


def test_a_push_refused_busy_refuses_the_correction() -> None:
    class HeldByAnother(ToyArm):
        def reach(self, target, style, duration_s):  # type: ignore[no-untyped-def]
            raise RpcError("busy", "the arm is held by 'someone@else'", "owner")

    with pytest.raises(RpcError) as refused:
        Caregiver(RULES).correct(HeldByAnother(), "side")
    assert refused.value.code == "busy" and "someone@else" in refused.value.message
