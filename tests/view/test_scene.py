"""What the live view draws, computed from messages without a bus."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from graspling.services.icub_sim.skin import default_layout
from graspling.shared import messages as m
from graspling.view import scene


def _cloud(depth_m: np.ndarray) -> np.ndarray:
    """An organized cloud of a pinhole camera seeing ``depth_m`` (NaN: no return)."""
    rows, cols = np.mgrid[0:480, 0:640]
    return np.stack([(cols - 319.5) * depth_m / 525.0, (rows - 239.5) * depth_m / 525.0, depth_m], axis=-1)


def test_the_depth_image_is_half_size_coloured_near_to_far_and_black_where_nothing_returns() -> None:
    depth = np.full((480, 640), 0.6)
    depth[:, 320:] = 1.9
    depth[:100, :] = np.nan
    depth_mm = scene.depth_mm(_cloud(depth))
    assert depth_mm[200, 10] == 600 and depth_mm[200, 600] == 1900 and depth_mm[50, 50] == 0
    image = np.asarray(Image.open(io.BytesIO(scene.depth_png(depth_mm))).convert("RGB")).astype(int)
    assert image.shape == (240, 320, 3)
    assert (image[:50] == 0).all()  # no return
    near, far = image[150, 50], image[150, 250]
    assert near[2] > near[0] and far[0] > far[2]  # blue near, red far


def test_the_cloud_is_decimated_and_carried_into_the_robot_frame() -> None:
    depth = np.full((480, 640), 1.0)
    depth[:, :320] = np.nan  # half the image returns nothing
    camera_to_robot = np.eye(4)
    camera_to_robot[:3, 3] = [0.5, -0.2, 0.1]
    points = scene.cloud_in_robot(_cloud(depth).astype(np.float32), camera_to_robot)
    assert points.shape == (120 * 80, 3) and points.dtype == np.float32
    assert np.allclose(points[:, 2], 1.1)  # 1 m deep, shifted up 0.1 m
    assert points[:, 0].min() > 0.5  # only the right half of the image, x > principal point


def test_the_object_points_are_those_in_the_box_with_its_margin_and_travel_apart() -> None:
    points = np.array([[0.0, 0.0, 0.0], [0.034, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, -0.1]], dtype=np.float32)
    inside = scene.inside_box(points, np.zeros(3), np.array([0.05, 0.05, 0.05]))
    assert inside.tolist() == [True, True, False, False]  # half size 2.5 cm plus 1 cm
    data = scene.cloud_bytes(points, inside)
    counts = np.frombuffer(data[:8], "<u4")
    assert counts.tolist() == [2, 2]
    xyz = np.frombuffer(data[8:], "<f4").reshape(-1, 3)
    assert np.allclose(xyz[:2], points[~inside]) and np.allclose(xyz[2:], points[inside])


def test_the_hand_map_draws_every_taxel_of_the_skin_once() -> None:
    taxels = scene.hand_map()
    slots = [t["slot"] for t in taxels]
    assert sorted(slots) == sorted(default_layout().slots.tolist())  # the 108 of right_hand_comp
    assert len({(t["x"], t["y"]) for t in taxels}) == len(taxels)  # no two drawn on one spot
    assert all(0 <= t["x"] <= 190 and 0 <= t["y"] <= 250 for t in taxels)  # inside the page's picture


def test_the_learning_curve_puts_each_point_at_the_trials_it_was_trained_on() -> None:
    tallies = [
        m.Tally("side", "stage2", "caregiver", "", 40, 30),
        m.Tally("side", "test", "two-stage", "", 10, 9),
        m.Tally("side", "test", "two-stage", "curve-20", 10, 6),
        m.Tally("side", "test", "control", "curve-20", 10, 5),
        m.Tally("side", "test", "control", "curve-30", 0, 0),
    ]
    curve = scene.learning_curve(tallies)
    assert curve == {
        "side": {"control": [[20.0, 0.5, 10.0]], "two-stage": [[20.0, 0.6, 10.0], [40.0, 0.9, 10.0]]},
    }


def test_a_mesh_body_keeps_its_vertices_and_triangles() -> None:
    shape = m.Shape(
        "mesh",
        np.ones(3),
        np.zeros(3),
        np.array([0.0, 0.0, 0.0, 1.0]),
        np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], dtype=np.float32),
        np.array([[0, 1, 2]], dtype=np.int32),
    )
    box = m.Shape("box", np.array([0.1, 0.2, 0.3]), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), None, None)
    drawn = scene.geometry_json(m.SceneGeometry(3, [m.BodyGeometry("object/can", [shape, box])]))
    mesh, cube = drawn["bodies"][0]["shapes"]
    assert mesh["vertices"] == pytest.approx([0, 0, 0, 0.1, 0, 0, 0, 0.1, 0]) and mesh["triangles"] == [0, 1, 2]
    assert "vertices" not in cube and cube["size"] == pytest.approx([0.1, 0.2, 0.3])


def test_the_skeleton_ends_at_the_palm_the_arm_state_reports() -> None:
    """The kinematic skeleton is iKin's chain on the joint readings: its last point is the palm that
    icub-sim's ArmState gives (the controller's model on the same encoders), whatever the torso does."""
    from graspling.services.icub_sim.sim import IcubSim
    from graspling.services.icub_sim.world import WorldConfig

    simulation = IcubSim(WorldConfig(seed=2), snapshot_period_s=0.0)
    try:
        simulation.reach(m.ReachRequest(target=np.array([-0.30, 0.25, 0.10]), style="top", duration_s=1.0))
        snapshot = simulation.snapshot(max_age_s=0.0)
        arm, torso = simulation.arm_state(snapshot, 1), simulation.torso_state(snapshot, 1)
        assert np.abs(torso.joints).max() > 0.01  # the torso took part in the reach
        skeleton = scene.arm_skeleton(arm, torso)
        assert len(skeleton) == 11
        assert skeleton[-1] == pytest.approx(arm.palm_position.tolist(), abs=1e-4)
    finally:
        simulation.close()
