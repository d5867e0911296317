"""The calibration error: seeded, of the configured size, and the truth relation."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.kinect_sim.calibration import CameraPlacement, calibrate
from graspling.services.kinect_sim.geometry import invert_rigid, rotation_angle
from graspling.services.kinect_sim.sensor import KinectSim


def test_error_has_the_configured_size():
    truth = CameraPlacement().camera_to_robot()
    calibration = calibrate(truth, rotation_error_deg=1.5, translation_error_m=0.01, seed=7)
    error = invert_rigid(calibration.true_camera_to_robot) @ calibration.published_camera_to_robot
    assert np.degrees(rotation_angle(error[:3, :3])) == pytest.approx(1.5, abs=1e-9)
    assert np.linalg.norm(error[:3, 3]) == pytest.approx(0.01, abs=1e-12)
    assert np.allclose(calibration.published_camera_to_robot[3], (0, 0, 0, 1))


def test_error_is_seeded():
    truth = CameraPlacement().camera_to_robot()
    first = calibrate(truth, 1.5, 0.01, seed=3).published_camera_to_robot
    assert np.array_equal(first, calibrate(truth, 1.5, 0.01, seed=3).published_camera_to_robot)
    assert not np.allclose(first, calibrate(truth, 1.5, 0.01, seed=4).published_camera_to_robot)
    assert np.array_equal(calibrate(truth, 0.0, 0.0, seed=3).published_camera_to_robot, truth)


def test_the_error_moves_workspace_points_by_centimetres():
    sim = KinectSim(rotation_error_deg=1.5, translation_error_m=0.01, seed=0)
    published = sim.published_transform().matrix
    truth = sim.true_transform().matrix
    point_robot = np.array([-0.35, 0.15, -0.05, 1.0])
    point_kinect = invert_rigid(truth) @ point_robot
    displacement = np.linalg.norm((published @ point_kinect - point_robot)[:3])
    # At most 1 cm + 0.93 m * 1.5 degrees = 3.4 cm; at least the rotation's share minus the shift.
    assert 0.0 < displacement <= 0.01 + 0.94 * np.radians(1.5) + 1e-9
    assert sim.published_transform().stated_error_deg == 1.5
    assert sim.true_transform().source_frame == "kinect" and sim.true_transform().target_frame == "robot"


def test_truth_is_the_placement_looking_at_its_target():
    placement = CameraPlacement()
    truth = placement.camera_to_robot()
    assert np.allclose(truth[:3, 3], placement.eye)
    forward = truth[:3, 2]
    to_target = np.subtract(placement.target, placement.eye)
    assert np.allclose(forward, to_target / np.linalg.norm(to_target))
    assert truth[:3, 1] @ np.array([0.0, 0.0, 1.0]) < 0  # image "down" points down in the world


def test_absurd_errors_are_refused():
    with pytest.raises(ValueError):
        calibrate(np.eye(4), -1.0, 0.01, 0)
    with pytest.raises(ValueError):
        calibrate(np.eye(4), 1.0, 5.0, 0)
