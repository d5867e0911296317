"""A replay without recorded depth images makes them from the clouds: the camera's own image and intrinsics."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.recording.derived_depth import DepthFromClouds, NotEnoughReturns, fit_intrinsics
from graspling.services.kinect_sim.sensor import KinectSim
from graspling.shared import codec
from graspling.shared import messages as m
from tests.kinect_sim.kinect_scenes import table_top_scene


def _camera_reading(seed: int = 1) -> tuple[m.PointCloudFrame, m.DepthFrame]:
    sim = KinectSim(seed=seed)
    geometry, state = table_top_scene(scene_seq=3)
    sim.on_world_state(state)
    sim.on_geometry(geometry)
    reading = sim.next_frame(2.5)
    assert reading is not None
    return reading


def test_the_depth_made_from_a_cloud_is_the_cameras_own() -> None:
    cloud, depth = _camera_reading()
    made = DepthFromClouds().frame(cloud)
    assert made is not None
    codec.validate(made)
    assert (made.stamp, made.seq, made.scene_seq) == (depth.stamp, depth.seq, depth.scene_seq)
    np.testing.assert_allclose(
        (made.fx, made.fy, made.cx, made.cy), (depth.fx, depth.fy, depth.cx, depth.cy), atol=1e-3
    )
    assert np.array_equal(made.depth_mm, depth.depth_mm)


def test_the_intrinsics_are_fitted_once_and_a_cloud_without_returns_waits() -> None:
    cloud, _ = _camera_reading()
    empty = m.PointCloudFrame(stamp=1.0, seq=1, scene_seq=1, points=np.full_like(cloud.points, np.nan))
    with pytest.raises(NotEnoughReturns):
        fit_intrinsics(empty.points)
    depths = DepthFromClouds()
    assert depths.frame(empty) is None and depths.intrinsics is None
    assert depths.frame(cloud) is not None
    fitted = depths.intrinsics
    later = depths.frame(empty)  # fitted already: an empty reading is an all-zero image
    assert later is not None and depths.intrinsics == fitted and not later.depth_mm.any()
