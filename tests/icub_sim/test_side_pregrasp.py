"""The side grasp's pre-grasp posture is iCub's: the thumb stays open all the way in (the reach and a nudge
after it) and swings into opposition only when the grasp starts."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.icub_sim import robot_model as model

pytestmark = pytest.mark.timeout(120)

OPPOSE = model.HAND_JOINT_NAMES.index("r_thumb_oppose")
TOLERANCE_RAD = 0.05  # the thumb's position loop settles within this of its command


def test_the_side_reach_keeps_the_thumb_open_and_the_grasp_opposes_it(robot) -> None:
    world, controller = robot
    controller.reset()
    cfg = controller.config
    widest: list[float] = []
    publish = controller.on_tick

    def watch() -> None:
        publish()
        widest.append(float(world.hand_angles()[OPPOSE]))

    controller.on_tick = watch
    try:
        target = np.array([-0.37, 0.12, 0.02])
        controller.reach(target, "side", 1.0)
        controller.reach(target + np.array([0.01, -0.005, 0.005]), "side", 0.4)  # a caregiver's nudge
    finally:
        controller.on_tick = publish
    assert max(widest) < cfg.thumb_open_rad + TOLERANCE_RAD  # open all the way in
    assert abs(world.hand_angles()[OPPOSE] - cfg.thumb_open_rad) < TOLERANCE_RAD
    controller.grasp()
    assert abs(world.hand_angles()[OPPOSE] - cfg.thumb_oppose_rad) < TOLERANCE_RAD
    controller.reset()


def test_the_side_paths_are_checked_with_the_open_hand(robot) -> None:
    _, controller = robot
    open_hand = np.concatenate(
        [model.palm_corners(), model.finger_points(controller.hand_targets(dict.fromkeys(model.FINGER_NAMES, 0.0)))]
    )
    assert np.allclose(controller._open_hand_points["side"], open_hand)
