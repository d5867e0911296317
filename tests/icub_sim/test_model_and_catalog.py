"""The generated iCub arm: DH model against the physics, IK, joint offsets; the object catalog."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspling.services.icub_sim import robot_model as model
from graspling.services.icub_sim.catalog import DEFAULT_CATALOG, scaled_mesh
from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.controller_core import STYLE_ROTATIONS
from graspling.services.icub_sim.world import World, WorldConfig
from graspling.shared.catalog import load_catalog


@pytest.fixture(scope="module")
def perfect_world():
    world = World(WorldConfig(seed=0, joint_offset_std_deg=0.0, position_loop_error=0.0, encoder_quantisation=False))
    yield world
    world.close()


def test_generated_body_has_the_icub_joints(perfect_world) -> None:
    assert len(perfect_world.chain_joints) == 10  # torso pitch, roll, yaw + 7 arm joints
    assert len(perfect_world.hand_joints) == len(model.HAND_JOINT_NAMES) == 16
    assert set(model.fingertip_links()) == {"index", "middle", "ring", "little", "thumb"}


def test_dh_model_matches_the_physics(perfect_world) -> None:
    rng = np.random.default_rng(4)
    kinematics = model.ArmKinematics()
    for _ in range(5):
        q = rng.uniform(model.CHAIN_LOWER, model.CHAIN_UPPER)
        perfect_world.reset_robot(q, np.zeros(16))
        np.testing.assert_allclose(perfect_world.true_palm(), kinematics.palm(q), atol=1e-5)


def test_finger_model_matches_the_physics(perfect_world) -> None:
    # every finger flexes in the model's plane: each distal joint sits where the model puts it
    rng = np.random.default_rng(5)
    lows = np.array([link.low for link in perfect_world.links if link.joint in model.HAND_JOINT_NAMES])
    highs = np.array([link.high for link in perfect_world.links if link.joint in model.HAND_JOINT_NAMES])
    for _ in range(3):
        hand = rng.uniform(lows, highs)
        perfect_world.reset_robot(np.radians([20.0, 0.0, 10.0, -30.0, 40.0, 20.0, 70.0, 0.0, -10.0, 0.0]), hand)
        palm_inverse = np.linalg.inv(perfect_world.true_palm())
        points = model.finger_points(hand)
        first = 0
        for finger in model.FINGERS:
            link = perfect_world.link_index[model.fingertip_links()[finger.name]]
            distal_joint = (palm_inverse @ perfect_world.link_pose(link))[:3, 3]
            np.testing.assert_allclose(
                distal_joint, points[first + len(finger.links) - 2], atol=1e-5, err_msg=finger.name
            )
            first += len(finger.links)


def test_joint_offsets_move_the_true_palm_but_not_the_encoders() -> None:
    offsets_deg = (0.5, 0.3, -0.5, 1.5, -1.0, 1.0, 2.0, -1.5, 1.0, -1.0)  # torso pitch, roll, yaw, arm
    world = World(
        WorldConfig(seed=7, joint_offsets_deg=offsets_deg, position_loop_error=0.0, encoder_quantisation=False)
    )
    try:
        q = np.radians([25.0, 0.0, -10.0, -30.0, 40.0, 20.0, 70.0, 0.0, -10.0, 0.0])
        world.reset_robot(q, np.zeros(16))
        np.testing.assert_allclose(world.chain_encoders(), q, atol=1e-9)
        believed = model.ArmKinematics().palm(q)[:3, 3]
        error = np.linalg.norm(world.true_palm()[:3, 3] - believed)
        assert 0.003 < error < 0.03  # iCub's reach error is near a centimetre
        np.testing.assert_allclose(world.kinematics_truth.palm(q), world.true_palm(), atol=1e-5)
    finally:
        world.close()


def test_seeded_offsets_are_reproducible_and_bounded() -> None:
    first = World.joint_offsets_from(WorldConfig(seed=3, joint_offset_std_deg=1.0, joint_offset_max_deg=2.0))
    np.testing.assert_array_equal(
        first, World.joint_offsets_from(WorldConfig(seed=3, joint_offset_std_deg=1.0, joint_offset_max_deg=2.0))
    )
    assert not np.allclose(first, World.joint_offsets_from(WorldConfig(seed=4, joint_offset_std_deg=1.0)))
    assert np.abs(np.degrees(first)).max() <= 2.0 + 1e-9


@pytest.mark.parametrize("style", ["side", "top"])
def test_ik_reaches_a_table_target_with_the_style_orientation(perfect_world, style) -> None:
    controller = Controller(perfect_world)
    target = np.array([-0.37, 0.17 if style == "side" else 0.14, 0.0 if style == "side" else 0.06])
    q, position_error, tilt = controller.solve(target, STYLE_ROTATIONS[style])
    assert position_error < 0.003 and tilt < 0.1
    np.testing.assert_allclose(controller.kinematics.palm(q)[:3, 3], target, atol=0.003)


def test_shipped_catalog_has_ten_training_and_five_novel_objects() -> None:
    catalog = load_catalog(DEFAULT_CATALOG)
    assert len(catalog) == 15
    assert sum(spec.set == "training" for spec in catalog.values()) == 10
    assert sum(spec.set == "novel" for spec in catalog.values()) == 5
    for spec in catalog.values():
        assert min(spec.size[:2]) >= 0.04 and max(spec.size[:2]) <= 0.08, spec.name
        if spec.shape == "mesh":
            vertices, triangles = scaled_mesh(spec)
            np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0), spec.size, atol=1e-6)
            assert triangles.max() < len(vertices)


def test_user_catalog_with_its_own_mesh(tmp_path: Path) -> None:
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    (tmp_path / "mine.yaml").write_text(
        "objects:\n  - {name: wedge, set: novel, shape: mesh, size: [0.05, 0.05, 0.06], mesh: tri.obj}\n"
    )
    catalog = load_catalog(tmp_path / "mine.yaml")
    vertices, _ = scaled_mesh(catalog["wedge"])
    np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0), (0.05, 0.05, 0.06))


def test_the_torso_reaches_with_the_arm_across_the_workspace_within_icubs_limits(perfect_world) -> None:
    from graspling.services.icub_sim.trial import true_surface_centre
    from graspling.shared import workspace
    from graspling.tools.reliability import good_offset

    controller = Controller(perfect_world)
    can = load_catalog(DEFAULT_CATALOG)["soup_can"]
    torsos = []
    # the random-pose region's corners, edges' middles and centre, the soup can (the workspace map's object)
    # at its good offsets, both styles
    for x in np.linspace(*workspace.RANDOM_X_M, 3):
        for y in np.linspace(*workspace.RANDOM_Y_M, 3):
            centre = np.array([x, y, perfect_world.config.table_top_z + can.size[2] / 2])
            for style in ("side", "top"):
                target = true_surface_centre(can, centre, 0.0, style) + np.asarray(good_offset(can.name, style))
                goal, *_ = controller.plan_reach(target, style)  # refuses (raises) if out of reach
                np.testing.assert_allclose(controller.kinematics.palm(goal)[:3, 3], target, atol=0.003)
                torsos.append(np.degrees(goal[: model.N_TORSO]))
    torsos = np.array(torsos)
    pitch, roll, yaw = torsos.T
    assert np.all(roll == 0.0)  # blocked, as iCub's Cartesian controller is set up for grasping
    assert np.all((pitch >= -18.0 - 1e-9) & (pitch <= 30.0 + 1e-9)) and np.all(np.abs(yaw) <= 43.0 + 1e-9)
    # the torso takes part: it leans and turns differently for different targets
    assert np.ptp(yaw) > 10.0 and np.ptp(pitch) > 5.0


def test_the_true_surface_centre_is_the_shared_rule_on_the_footprints_box() -> None:
    from graspling.services.icub_sim.trial import true_surface_centre

    catalog = load_catalog(DEFAULT_CATALOG)
    boxy = next(spec for spec in catalog.values() if spec.shape == "box" and spec.size[0] != spec.size[1])
    round_one = next(spec for spec in catalog.values() if spec.shape == "cylinder")
    centre = np.array([-0.35, 0.05, 0.1])
    sx, sy, sz = boxy.size
    # turned a quarter, a box shows its length to the side; the top face is the box's top either way
    np.testing.assert_allclose(true_surface_centre(boxy, centre, np.pi / 2, "side"), centre + [0, sx / 2, 0])
    np.testing.assert_allclose(true_surface_centre(boxy, centre, 0.0, "side"), centre + [0, sy / 2, 0])
    np.testing.assert_allclose(true_surface_centre(boxy, centre, 0.3, "top"), centre + [0, 0, sz / 2])
    # a round footprint does not turn with the yaw
    np.testing.assert_allclose(
        true_surface_centre(round_one, centre, 1.0, "side"), centre + [0, round_one.size[1] / 2, 0]
    )
