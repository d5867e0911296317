"""The render API: exact geometry, the noise model's statistics, missing returns, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.kinect_sim.calibration import CameraPlacement
from graspling.services.kinect_sim.camera import DepthCamera, Intrinsics
from graspling.services.kinect_sim.geometry import axis_angle_matrix, invert_rigid
from graspling.services.kinect_sim.noise import NoiseConfig
from tests.kinect_sim.kinect_scenes import (
    CAMERA_AT_ORIGIN,
    box_surface_distance,
    geometry,
    matrix,
    shape,
    table_top_scene,
)

EXACT = NoiseConfig.exact()
PURE_AXIAL = NoiseConfig(
    disparity_subpixel=0,
    quantise_mm=False,
    projector_shadow=False,
    grazing_start_deg=90.0,
    grazing_max_deg=90.0,
    edge_dropout=0.0,
    speckle_dropout=0.0,
    grazing_sigma=0.0,
)


def _rotated_box_pose() -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = axis_angle_matrix(np.array([0.3, 1.0, 0.2]), 0.6)
    pose[:3, 3] = (0.05, -0.03, 0.9)
    return pose


def test_exact_render_puts_every_point_on_the_box_faces():
    extents = (0.2, 0.15, 0.1)
    pose = _rotated_box_pose()
    camera = DepthCamera(CAMERA_AT_ORIGIN, noise=EXACT)
    points, depth_mm = camera.render(geometry({"box": [shape("box", extents)]}), {"box": pose})
    hit = np.isfinite(points[..., 2])
    # The box (~0.2 m at 0.9 m) covers a patch of roughly 100 x 100 pixels of the image.
    assert 5_000 < hit.sum() < 30_000
    assert box_surface_distance(points[hit].astype(float), pose, extents).max() < 1e-4
    assert np.all(depth_mm[~hit] == 0)
    assert np.allclose(depth_mm[hit], np.round(points[..., 2][hit] * 1000), atol=1)


def test_the_clean_depth_of_a_wall_is_exact_and_fills_the_view():
    camera = DepthCamera(CAMERA_AT_ORIGIN, noise=EXACT)
    wall = geometry({"wall": [shape("box", (10.0, 10.0, 0.1))]})
    clean = camera.render_clean(wall, {"wall": matrix((0.0, 0.0, 1.25))})
    assert np.allclose(clean.depth, 1.2, atol=1e-6)
    assert np.allclose(clean.cosine[240, 320], 1.0, atol=1e-4)
    corner_ray = np.array([-319.5 / 525, -239.5 / 525, 1.0])
    assert np.isclose(clean.cosine[0, 0], 1.0 / np.linalg.norm(corner_ray), atol=1e-4)


def test_noisy_points_stay_near_the_faces_with_depth_squared_noise():
    extents = (0.2, 0.15, 0.1)
    pose = _rotated_box_pose()
    camera = DepthCamera(CAMERA_AT_ORIGIN, seed=3)
    points, _ = camera.render(geometry({"box": [shape("box", extents)]}), {"box": pose})
    hit = np.isfinite(points[..., 2])
    distance = box_surface_distance(points[hit].astype(float), pose, extents)
    # sigma at 0.9 m: 1.425 mm * 0.81 = 1.2 mm, plus a 2.6 mm disparity step: well inside 1 cm.
    assert np.median(distance) < 0.003
    assert np.quantile(distance, 0.99) < 0.01


@pytest.mark.parametrize("config, low, high", [(PURE_AXIAL, 3.6, 4.4), (NoiseConfig(), 3.0, 5.0)])
def test_axial_noise_grows_with_depth_squared(config, low, high):
    camera = DepthCamera(CAMERA_AT_ORIGIN, noise=config, seed=5)
    wall = geometry({"wall": [shape("box", (10.0, 10.0, 0.1))]})
    spread = {}
    for depth in (1.0, 2.0):
        prepared = camera.prepare(camera.render_clean(wall, {"wall": matrix((0.0, 0.0, depth + 0.05))}))
        errors = np.concatenate([camera.measure(prepared).depth[200:280, 280:360].ravel() - depth for _ in range(4)])
        spread[depth] = np.nanstd(errors)
    if config is PURE_AXIAL:
        assert spread[1.0] == pytest.approx(config.axial_sigma_at_1m, rel=0.05)
    assert low < spread[2.0] / spread[1.0] < high


def test_noise_differs_per_frame_and_repeats_with_the_seed():
    geo, state = table_top_scene()
    camera = DepthCamera(CameraPlacement().camera_to_robot(), seed=11)
    prepared = camera.prepare(camera.render_clean(geo, state))
    first, second = camera.measure(prepared), camera.measure(prepared)
    assert not np.array_equal(first.depth_mm, second.depth_mm)
    twin = DepthCamera(CameraPlacement().camera_to_robot(), seed=11)
    again = twin.measure(twin.prepare(twin.render_clean(geo, state)))
    assert np.array_equal(first.depth_mm, again.depth_mm)
    np.testing.assert_array_equal(first.points, again.points)


def test_a_warmed_up_camera_measures_what_a_cold_one_does():
    # the service warms its camera up before it serves; that must change no frame, and it must really
    # render (it sees its box), or the first real frame would still pay for the compilation
    geo, state = table_top_scene()
    cold = DepthCamera(CameraPlacement().camera_to_robot(), seed=11)
    warm = DepthCamera(CameraPlacement().camera_to_robot(), seed=11)
    warm.warm_up()
    cold_frames = [cold.measure(cold.prepare(cold.render_clean(geo, state))) for _ in range(2)]
    warm_frames = [warm.measure(warm.prepare(warm.render_clean(geo, state))) for _ in range(2)]
    for a, b in zip(cold_frames, warm_frames, strict=True):
        assert np.array_equal(a.depth_mm, b.depth_mm)
        np.testing.assert_array_equal(a.points, b.points)
    # a 10 cm box 1 m away spans ~52 px at a 525 px focal length: ~2,700 pixels a face, and the default
    # placement looks down at it slant, so one or two more faces show
    assert 2000 < warm.warm_up() < 8000


def test_no_surface_out_of_range_and_grazing_surfaces_give_nan():
    camera = DepthCamera(CAMERA_AT_ORIGIN, seed=1)
    near = geometry({"card": [shape("box", (0.05, 0.05, 0.01))]})
    points, depth_mm = camera.render(near, {"card": matrix((0.0, 0.0, 0.3))})  # inside the 0.5 m minimum
    assert np.isnan(points).all() and not depth_mm.any()
    far_wall = geometry({"wall": [shape("box", (20.0, 20.0, 0.1))]})
    points, _ = camera.render(far_wall, {"wall": matrix((0.0, 0.0, 4.5))})  # beyond the 4 m maximum
    assert np.isnan(points).all()
    # A floor 0.5 m below the camera is seen at 85 degrees incidence or more at the image's top half rows.
    floor = geometry({"floor": [shape("box", (20.0, 0.02, 20.0))]})
    points, _ = camera.render(floor, {"floor": matrix((0.0, 0.51, 5.0))})
    incidence = np.degrees(np.arctan2(np.arange(480) - 239.5, 525.0))  # per row: 90 - angle to the floor
    grazing_rows = (90.0 - incidence) > 81.0
    assert np.isnan(points[grazing_rows & (np.arange(480) > 240)]).all()
    assert np.isfinite(points[479, 300:340, 2]).mean() > 0.9  # steep enough at the bottom to return


def test_projector_shadow_falls_left_of_a_near_object_with_the_expected_width():
    noise = NoiseConfig(speckle_dropout=0.0, edge_dropout=0.0)
    camera = DepthCamera(CAMERA_AT_ORIGIN, noise=noise, seed=2)
    scene = geometry({"wall": [shape("box", (10.0, 10.0, 0.1))], "post": [shape("box", (0.1, 1.0, 0.1))]})
    points, _ = camera.render(scene, {"wall": matrix((0.0, 0.0, 2.05)), "post": matrix((0.0, 0.0, 0.95))})
    row = np.isfinite(points[240, :, 2])
    post_left = 319.5 - 525 * 0.05 / 0.9  # the post's front face spans x = +-0.05 m at z = 0.9 m
    expected_width = 525 * 0.075 * (1 / 0.9 - 1 / 2.0)  # ~ 24 px
    missing = np.flatnonzero(~row)
    assert missing.size == pytest.approx(expected_width, abs=3)
    assert missing.max() < post_left + 1 and missing.min() > post_left - expected_width - 2


def test_edges_lose_some_returns_and_speckles_are_rare():
    geo, state = table_top_scene()
    camera = DepthCamera(CameraPlacement().camera_to_robot(), seed=4)
    clean = camera.render_clean(geo, state)
    measured = camera.measure(camera.prepare(clean))
    hit = np.isfinite(clean.depth)
    lost = hit & np.isnan(measured.depth)
    assert 0 < lost.mean() < 0.02
    object_pixels = clean.bodies() == clean.scene.body_names.index("object")
    assert object_pixels.sum() > 500 and np.isfinite(measured.depth[object_pixels]).mean() > 0.8


def test_the_default_placement_sees_the_whole_workspace():
    camera = DepthCamera(CameraPlacement().camera_to_robot(), noise=EXACT)
    world_to_camera = invert_rigid(camera.pose)
    intrinsics = Intrinsics()
    for x in (-0.25, -0.30, -0.40, -0.45):
        for y in (0.0, 0.15, 0.30):
            for z in (-0.05, 0.20):  # table top and the top of a tall object
                p = world_to_camera @ np.array([x, y, z, 1.0])
                u = intrinsics.fx * p[0] / p[2] + intrinsics.cx
                v = intrinsics.fy * p[1] / p[2] + intrinsics.cy
                assert 20 < u < 620 and 20 < v < 460 and 0.55 < p[2] < 1.3, (x, y, z, u, v, p[2])


def test_field_of_view_of_the_default_intrinsics():
    horizontal, vertical = Intrinsics().field_of_view_deg()
    assert horizontal == pytest.approx(62.7, abs=0.1) and vertical == pytest.approx(49.1, abs=0.1)
    assert Intrinsics(fx=580.0, fy=580.0).field_of_view_deg()[0] == pytest.approx(57.8, abs=0.2)
