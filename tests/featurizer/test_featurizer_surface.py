"""Per-point surface estimates on analytic surfaces: normals face the camera, curvatures are signed
(convex positive) and match 1/R, the shape index lands on cap / ridge / saddle / rut / cup, and the depth
smoothing removes noise without biasing a slanted plane."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.featurizer.geometry import transform_points
from graspling.services.featurizer.surface import SurfaceConfig, estimate_surface, smooth_depth
from tests.featurizer.synthetic_scene import Camera, Primitive, Scene, height_field_mesh, render

CENTRE = (-0.35, 0.15, -0.10)
ABOVE = Camera(eye=(-0.55, 0.15, 0.65), target=CENTRE)  # looking down at about 75 degrees
RADIUS = 0.04  # m, radius of curvature of the test surfaces


def _pixels(points: np.ndarray, transform: np.ndarray, near: np.ndarray, within: float):
    """Robot-frame points, rows and cols of the finite pixels within ``within`` of ``near`` (x-y)."""
    valid = np.isfinite(points).all(axis=2)
    rows, cols = np.nonzero(valid)
    robot = transform_points(points[rows, cols], transform)
    keep = np.linalg.norm(robot[:, :2] - near[:2], axis=1) < within
    return robot[keep], rows[keep], cols[keep]


def _surface_at_apex(height, noise: float = 0.0):
    scene = Scene(table=False, floor=False, extra=[height_field_mesh(height, 0.05, CENTRE)])
    points, transform = render(scene, ABOVE, noise_at_1m=noise, seed=4)
    robot, rows, cols = _pixels(points, transform, np.array(CENTRE), 0.03)
    estimates = estimate_surface(robot, rows, cols, transform[:3, 3], SurfaceConfig())
    apex = np.linalg.norm(robot[estimates.indices, :2] - np.array(CENTRE[:2]), axis=1) < 0.006
    assert apex.sum() > 10
    return estimates, apex


@pytest.mark.parametrize(
    ("name", "height", "k1", "k2", "shape_index"),
    [
        ("dome (cap)", lambda x, y: -(x**2 + y**2) / (2 * RADIUS), 1 / RADIUS, 1 / RADIUS, 1.0),
        ("ridge", lambda x, y: -(x**2) / (2 * RADIUS), 0.0, 1 / RADIUS, 0.5),
        ("saddle", lambda x, y: (x**2 - y**2) / (2 * RADIUS), -1 / RADIUS, 1 / RADIUS, 0.0),
        ("rut", lambda x, y: x**2 / (2 * RADIUS), -1 / RADIUS, 0.0, -0.5),
        ("bowl (cup)", lambda x, y: (x**2 + y**2) / (2 * RADIUS), -1 / RADIUS, -1 / RADIUS, -1.0),
    ],
)
def test_curvatures_are_signed_and_match_the_surface(name, height, k1, k2, shape_index) -> None:
    estimates, apex = _surface_at_apex(height)
    assert np.median(estimates.k1[apex]) == pytest.approx(k1, abs=0.08 / RADIUS), name
    assert np.median(estimates.k2[apex]) == pytest.approx(k2, abs=0.08 / RADIUS), name
    assert np.median(estimates.shape_index[apex]) == pytest.approx(shape_index, abs=0.06), name
    assert (estimates.k1 <= estimates.k2).all()
    # The camera is above: every normal of these upward-facing surfaces points up, towards it.
    assert (estimates.normals[:, 2] > 0.8).all()


def test_sign_survives_kinect_noise() -> None:
    dome, apex = _surface_at_apex(lambda x, y: -(x**2 + y**2) / (2 * RADIUS), noise=0.0015)
    bowl, bowl_apex = _surface_at_apex(lambda x, y: (x**2 + y**2) / (2 * RADIUS), noise=0.0015)
    assert np.median(dome.shape_index[apex]) > 0.6
    assert np.median(bowl.shape_index[bowl_apex]) < -0.6


def test_a_plane_is_flat_and_its_shape_index_is_zero() -> None:
    # As in the pipeline: depth smoothed first, then the estimates.
    plane = height_field_mesh(lambda x, y: 0.3 * x, 0.05, CENTRE)
    points, transform = render(Scene(table=False, floor=False, extra=[plane]), ABOVE, noise_at_1m=0.0015, seed=4)
    rows, cols = np.nonzero(np.isfinite(points).all(axis=2))
    robot = transform_points(smooth_depth(points, rows, cols, half_window=2), transform)
    estimates = estimate_surface(robot, rows, cols, transform[:3, 3], SurfaceConfig())
    assert abs(np.median(estimates.k1)) < 4 and abs(np.median(estimates.k2)) < 4
    assert np.mean(estimates.shape_index == 0.0) > 0.85
    expected_normal = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    assert np.median(estimates.normals @ expected_normal) > 0.995


def test_sphere_normals_point_outwards_towards_the_camera() -> None:
    sphere = Primitive("sphere", (2 * RADIUS,) * 3)
    points, transform = render(Scene([sphere], table=False, floor=False), Camera(), noise_at_1m=0.0, seed=1)
    robot, rows, cols = _pixels(points, transform, sphere.center, 1.0)
    estimates = estimate_surface(robot, rows, cols, transform[:3, 3], SurfaceConfig())
    radial = robot[estimates.indices] - sphere.center
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.median(np.einsum("nd,nd->n", radial, estimates.normals)) > 0.99
    assert np.median(estimates.k1) == pytest.approx(1 / RADIUS, rel=0.1)
    assert np.median(estimates.shape_index) > 0.95
    # Estimates stay within the budget on any object: every 2nd pixel or sparser when needed.
    assert len(estimates.indices) <= SurfaceConfig().max_estimates


def test_depth_smoothing_removes_noise_and_keeps_a_slanted_plane_in_place() -> None:
    plane = height_field_mesh(lambda x, y: 0.5 * x, 0.06, CENTRE)
    scene = Scene(table=False, floor=False, extra=[plane])
    clean, transform = render(scene, Camera(), noise_at_1m=0.0, seed=2)
    noisy, _ = render(scene, Camera(), noise_at_1m=0.0015, seed=2)
    valid = np.isfinite(clean).all(axis=2) & np.isfinite(noisy).all(axis=2)
    rows, cols = np.nonzero(valid)
    smoothed = smooth_depth(noisy, rows, cols, half_window=2)
    raw_error = noisy[rows, cols, 2] - clean[rows, cols, 2]
    smooth_error = smoothed[:, 2] - clean[rows, cols, 2]
    assert np.std(smooth_error) < 0.45 * np.std(raw_error)
    assert abs(np.mean(smooth_error)) < 2e-4  # no bias, rim pixels included
    # Points move along their rays only.
    rays = noisy[rows, cols] / noisy[rows, cols, 2:3]
    np.testing.assert_allclose(smoothed / smoothed[:, 2:3], rays, atol=1e-5)
