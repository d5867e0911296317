"""The body's errors of iCub's order: calibration offsets, the position loop under gravity, link sag, encoder
steps; each moves the true palm, each is seen or not seen by the encoders as on iCub, each switches off."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.icub_sim import robot_body
from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim import world as world_module
from graspling.services.icub_sim.world import World, WorldConfig

OFF = {"joint_offset_std_deg": 0.0, "position_loop_error": 0.0, "encoder_quantisation": False}
# torso upright (leaning over the table the stretched arm would hit it); arm forward and level (stretched),
# with the elbow bent up (folded), or held out sideways
STRETCHED = np.radians([0.0, 0.0, 0.0, -90.0, 20.0, 0.0, 15.0, 0.0, 0.0, 0.0])
FOLDED = np.radians([0.0, 0.0, 0.0, -90.0, 20.0, 0.0, 106.0, 0.0, 0.0, 0.0])
ARM_OUT_SIDEWAYS = np.radians([0.0, 0.0, 0.0, 0.0, 90.0, 0.0, 15.0, 0.0, 0.0, 0.0])


def settled(config: WorldConfig, q: np.ndarray) -> World:
    """A world whose torso and arm were commanded to ``q`` and came to rest (1 s)."""
    world = World(config)
    world.reset_robot(q, np.zeros(len(model.HAND_JOINT_NAMES)))
    world.step(240)
    return world


def believed_palm(world: World) -> np.ndarray:
    return np.asarray(model.ArmKinematics().palm(world.chain_encoders())[:3, 3])


def test_calibration_offsets_follow_the_seed_and_icubs_spread() -> None:
    first = World.joint_offsets_from(WorldConfig(seed=3, joint_offset_scale=1.0))
    np.testing.assert_array_equal(first, World.joint_offsets_from(WorldConfig(seed=3, joint_offset_scale=1.0)))
    assert not np.allclose(first, World.joint_offsets_from(WorldConfig(seed=4, joint_offset_scale=1.0)))
    spread = np.radians(world_module.CALIBRATION_SPREAD_DEG)
    draws = np.array([World.joint_offsets_from(WorldConfig(seed=seed, joint_offset_scale=1.0)) for seed in range(300)])
    assert np.all(np.abs(draws) <= 2.0 * spread + 1e-12)  # clipped at 2 std of each joint
    np.testing.assert_allclose(draws.std(axis=0), spread, rtol=0.2)  # each joint's own spread
    default = World.joint_offsets_from(WorldConfig(seed=3))  # a corrected robot: half the uncorrected spread
    np.testing.assert_allclose(default, first / 2)
    assert not World.joint_offsets_from(WorldConfig(seed=3, joint_offset_std_deg=0.0)).any()
    uniform = World.joint_offsets_from(WorldConfig(seed=3, joint_offset_std_deg=1.0, joint_offset_max_deg=1.5))
    assert np.abs(np.degrees(uniform)).max() <= 1.5 + 1e-9


def test_position_loop_error_is_seen_by_the_encoders_and_moves_the_palm() -> None:
    world = settled(WorldConfig(**{**OFF, "position_loop_error": 1.0}), STRETCHED)
    try:
        assert np.abs(world.loop_error).max() > np.radians(0.3)  # the loaded shoulder and torso give way
        # iCub's encoders sit on the joints: they read the shortfall, so the model palm is the true one
        stiff = settled(WorldConfig(**OFF), STRETCHED)
        try:
            shortfall = stiff.chain_encoders() - world.chain_encoders()
            np.testing.assert_allclose(shortfall, world.loop_error, atol=np.radians(0.05))
        finally:
            stiff.close()
        np.testing.assert_allclose(believed_palm(world), world.true_palm()[:3, 3], atol=1e-6)
        commanded = model.ArmKinematics().palm(STRETCHED)[:3, 3]
        assert np.linalg.norm(world.true_palm()[:3, 3] - commanded) > 0.003  # short of the command
    finally:
        world.close()


def test_position_loop_error_grows_with_the_load() -> None:
    errors = {}
    loads = {}
    for name, q in {"stretched": STRETCHED, "folded": FOLDED}.items():
        world = settled(WorldConfig(**{**OFF, "position_loop_error": 1.0}), q)
        try:
            errors[name] = np.abs(world.loop_error[3])  # shoulder pitch holds the arm up
            loads[name] = abs(world.gravity_torques(world.body_targets())[3])
        finally:
            world.close()
    assert loads["stretched"] > loads["folded"]
    assert errors["stretched"] > errors["folded"] > 0.0
    # below the integral's cap there is no error at all
    assert abs(loads["folded"]) > world_module.POSITION_LOOP_INTEGRAL_NM[3]


def test_the_loop_sags_the_way_gravity_pulls() -> None:
    world = settled(WorldConfig(**{**OFF, "position_loop_error": 1.0}), ARM_OUT_SIDEWAYS)
    try:
        stiff = settled(WorldConfig(**OFF), ARM_OUT_SIDEWAYS)
        try:
            # the arm held out sideways drops: the palm ends lower than with a stiff loop
            assert world.true_palm()[2, 3] < stiff.true_palm()[2, 3] - 0.003
        finally:
            stiff.close()
    finally:
        world.close()


def test_link_sag_moves_the_palm_but_not_the_encoders() -> None:
    world = settled(WorldConfig(**{**OFF, "link_compliance_deg_per_nm": 0.3}), STRETCHED)
    try:
        assert np.abs(world.link_sag).max() > np.radians(0.5)
        np.testing.assert_allclose(world.chain_encoders(), STRETCHED, atol=np.radians(0.15))
        assert np.linalg.norm(believed_palm(world) - world.true_palm()[:3, 3]) > 0.003
    finally:
        world.close()


def test_encoders_read_in_icubs_steps() -> None:
    world = settled(WorldConfig(**{**OFF, "encoder_quantisation": True}), STRETCHED)
    try:
        steps = (world.chain_encoders() + world.joint_offsets) / (
            2 * np.pi / np.array(world_module.ENCODER_COUNTS_PER_TURN)
        )
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        # the palm the model computes from them is off by at most a millimetre or so
        assert np.linalg.norm(believed_palm(world) - world.true_palm()[:3, 3]) < 0.0015
    finally:
        world.close()


@pytest.mark.parametrize("q", [STRETCHED, ARM_OUT_SIDEWAYS])
def test_every_source_switched_off_is_the_model(q: np.ndarray) -> None:
    world = settled(WorldConfig(**OFF), q)
    try:
        assert not world.loop_error.any() and not world.link_sag.any() and not world.joint_offsets.any()
        np.testing.assert_allclose(world.chain_encoders(), q, atol=np.radians(1.0))  # PyBullet's own motors
        np.testing.assert_allclose(believed_palm(world), world.true_palm()[:3, 3], atol=1e-6)
    finally:
        world.close()


def test_motor_caps_are_icubs_and_hold_the_arm() -> None:
    world = settled(WorldConfig(**OFF), ARM_OUT_SIDEWAYS)
    try:
        caps = np.array([link.effort for link in world.links if link.joint in model.CHAIN_JOINT_NAMES])
        np.testing.assert_array_equal(caps, robot_body.CHAIN_EFFORTS)
        assert np.all(np.abs(world.gravity_torques(world.body_targets())) < caps)
    finally:
        world.close()
