"""Pooled frame buffers: reused only once nobody holds them, so a kept frame never changes."""

from __future__ import annotations

import numpy as np

from graspling.services.kinect_sim.buffers import ArrayPool
from graspling.services.kinect_sim.calibration import CameraPlacement
from graspling.services.kinect_sim.camera import DepthCamera
from tests.kinect_sim.kinect_scenes import table_top_scene


def test_an_array_is_handed_out_again_only_when_idle():
    pool = ArrayPool((4, 4), np.float32, keep=2)
    first = pool.take()
    second = pool.take()
    assert first is not second
    first_id = id(first)
    del first
    assert id(pool.take()) == first_id  # idle again: reused
    view = second[1:]
    del second
    assert id(pool.take()) == first_id  # the view keeps the second one busy
    del view
    extra = [pool.take() for _ in range(3)]  # beyond `keep`, arrays are just allocated
    assert len({id(a) for a in extra}) == 3


def test_frames_kept_by_a_caller_are_never_overwritten():
    geo, state = table_top_scene()
    camera = DepthCamera(CameraPlacement().camera_to_robot(), seed=9)
    prepared = camera.prepare(camera.render_clean(geo, state))
    kept = camera.measure(prepared)
    points_copy, depth_copy = kept.points.copy(), kept.depth_mm.copy()
    for _ in range(6):
        later = camera.measure(prepared)
        assert later.points is not kept.points and later.depth_mm is not kept.depth_mm
    np.testing.assert_array_equal(kept.points, points_copy)
    np.testing.assert_array_equal(kept.depth_mm, depth_copy)
    # A prepared image kept while another is prepared keeps its contents too.
    _, moved = table_top_scene(object_xy=(-0.42, 0.05))
    depth_before = prepared.depth.copy()
    camera.prepare(camera.render_clean(geo, moved))
    np.testing.assert_array_equal(prepared.depth, depth_before)
