"""The grasp verdict reads the fingertips, the palm and the fingers' encoders, as iCub's grasp check does.

On readings (verdict.holding), on a World and Controller (Controller.grasp_check: its encoders against the
commanded closure), and through a lift whose object is taken out of the hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.trial import FIXED_POSITIONS
from graspling.services.icub_sim.verdict import HandReading, holding
from graspling.shared.catalog import load_catalog
from graspling.shared.messages.icub import FINGERS

pytestmark = pytest.mark.timeout(120)

NO_TOUCH = dict.fromkeys(FINGERS, 0.0)
FREE = dict.fromkeys(FINGERS, 0.01)  # the empty hand's sag under gravity (rad)
# the top grasp's hold on the thumb's phalanges and the palm: index and middle stopped by the object
BLOCKED = {**FREE, "index": 1.2, "middle": 0.9}


def _holds(finger_sums: dict[str, float], palm_sum: float, shortfall_rad: dict[str, float]) -> bool:
    return holding(HandReading(finger_sums, palm_sum, shortfall_rad), contact_threshold=10.0, blocked_rad=0.1)[0]


def test_a_hand_holding_on_the_palm_with_blocked_fingers_holds_without_a_fingertip() -> None:
    assert _holds(NO_TOUCH, 300.0, BLOCKED)
    assert _holds({**NO_TOUCH, "ring": 40.0}, 0.0, BLOCKED)  # one fingertip, no thumb pad: not a grip, but held


def test_a_fingertip_grip_holds() -> None:
    assert _holds({**NO_TOUCH, "thumb": 200.0, "index": 150.0}, 0.0, BLOCKED)


def test_an_empty_closed_hand_and_a_drop_do_not_hold() -> None:
    assert not _holds(NO_TOUCH, 0.0, FREE)  # closed on nothing: the fingers reach the empty hand's closure
    assert not _holds(NO_TOUCH, 300.0, FREE)  # the palm pressed on something the fingers do not close on
    assert not _holds(NO_TOUCH, 0.0, BLOCKED)  # just after a drop: fingers still closing, nothing felt
    assert not _holds({**NO_TOUCH, "thumb": 200.0}, 0.0, FREE)  # a thumb alone, nothing blocked


def test_the_controller_compares_its_encoders_with_the_commanded_closure(robot) -> None:
    world, controller = robot
    controller.reset()
    palm_only = np.zeros(192, dtype=np.uint8)
    palm_only[controller.skin.palm_slots[:4]] = 60
    nothing = np.zeros(192, dtype=np.uint8)
    # commanded closed, the fingers still open (as an object would stop them): blocked
    controller.hand.closure = dict.fromkeys(FINGERS, 1.0)
    assert controller.grasp_check(palm_only)[0]
    assert not controller.grasp_check(nothing)[0]
    # the empty hand reaches the command: not blocked, whatever the palm feels
    controller.world.command_hand(controller.hand_targets(controller.hand.closure), controller._hand_forces())
    world.step(120)
    assert not controller.grasp_check(palm_only)[0]
    controller.reset()


def test_an_empty_grasp_and_a_dropped_object_read_not_held(robot) -> None:
    world, controller = robot
    controller.reset()
    controller.reach(np.array([-0.37, 0.12, 0.02]), "side", 1.0)
    controller.grasp()
    assert not controller.lift(height_m=0.05, hold_s=0.3, duration_s=0.5).held
    # a can in a side grasp, taken out of the hand as the lift starts
    controller.reset()
    spec = load_catalog(DEFAULT_CATALOG)["soup_can"]
    position, _ = world.place(spec, *FIXED_POSITIONS[0], 0.0)
    controller.reach(position + np.array([0.035, spec.size[1] / 2 - 0.005, 0.015]), "side", 1.5)
    controller.grasp()
    publish, ticks = controller.on_tick, []

    def drop() -> None:
        ticks.append(1)
        if len(ticks) == 10:
            world.remove_object()

    controller.on_tick = drop
    try:
        assert not controller.lift(hold_s=0.5).held
    finally:
        controller.on_tick = publish
        controller.reset()
