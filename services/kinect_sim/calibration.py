"""The camera's pose in the robot frame and the error of its calibration (thesis §6.3).

In the lab a VisualEyez VZ4000 motion-capture system measured markers on the iCub and on the Kinect and
gave the 4x4 camera-to-robot matrix. Such a measurement is a little off, and a small rotation error
becomes a position error that grows with the distance from the camera; that error is what stage 2 of the
thesis corrects. So the published calibration is the true camera pose perturbed, in the camera's own
frame, by a rotation of exactly ``rotation_error_deg`` about a random axis and a translation of exactly
``translation_error_m`` in a random direction, both drawn from ``seed``. The truth is kept for the sim-only
key only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspling.services.kinect_sim.geometry import axis_angle_matrix, look_at


@dataclass(frozen=True)
class CameraPlacement:
    """Where the Kinect stands, in the robot frame (x backward, y right, z up, origin at the waist).

    The default faces the robot across the table, as in the thesis' lab, raised and tilted down at the
    workspace: 0.75 m beyond the workspace centre and 0.5 m above icub-sim's table top (z = -0.05), so
    0.9 m from the objects, looking down at 34 degrees. The robot's torso and arm are in view too.
    """

    eye: tuple[float, float, float] = (-1.10, 0.15, 0.45)  # m, the IR camera's optical centre
    target: tuple[float, float, float] = (-0.35, 0.15, -0.05)  # m, where the optical axis points
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)  # robot-frame direction that is up in the image

    def camera_to_robot(self) -> np.ndarray:
        """The true 4x4 camera-to-robot transform (kinect frame: x right, y down, z forward)."""
        return look_at(np.array(self.eye), np.array(self.target), np.array(self.up))


@dataclass(frozen=True)
class Calibration:
    """The true camera-to-robot transform and the one the calibration procedure reports."""

    true_camera_to_robot: np.ndarray  # 4x4
    published_camera_to_robot: np.ndarray  # 4x4
    rotation_error_deg: float  # the size of the rotation error, degrees
    translation_error_m: float  # the size of the translation error, m


def calibrate(
    true_camera_to_robot: np.ndarray, rotation_error_deg: float, translation_error_m: float, seed: int
) -> Calibration:
    """Draw the calibration error from ``seed``: the published pose is ``true @ error`` where ``error``
    rotates by ``rotation_error_deg`` about a random axis and shifts by ``translation_error_m`` in a
    random direction (both in the kinect frame)."""
    if not 0.0 <= rotation_error_deg <= 45.0:
        raise ValueError("rotation_error_deg must lie in [0, 45]")
    if not 0.0 <= translation_error_m <= 1.0:
        raise ValueError("translation_error_m must lie in [0, 1] m")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7F4A]))  # its own stream of the seed
    axis = _random_unit(rng)
    direction = _random_unit(rng)
    error = np.eye(4)
    error[:3, :3] = axis_angle_matrix(axis, np.radians(rotation_error_deg))
    error[:3, 3] = translation_error_m * direction
    return Calibration(
        true_camera_to_robot=true_camera_to_robot.copy(),
        published_camera_to_robot=true_camera_to_robot @ error,
        rotation_error_deg=rotation_error_deg,
        translation_error_m=translation_error_m,
    )


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    while True:
        vector = rng.standard_normal(3)
        length = np.linalg.norm(vector)
        if length > 1e-6:
            return vector / length
