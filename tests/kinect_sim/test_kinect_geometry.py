"""Tessellation of world shapes and the rasterizer's corner cases."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.kinect_sim.camera import DepthCamera
from graspling.services.kinect_sim.geometry import (
    ShapeError,
    box_mesh,
    capsule_mesh,
    cylinder_mesh,
    ellipsoid_mesh,
    look_at,
    quaternion_to_matrix,
    shape_mesh,
)
from graspling.services.kinect_sim.noise import NoiseConfig
from graspling.services.kinect_sim.replica import ReplicaScene
from tests.kinect_sim.kinect_scenes import CAMERA_AT_ORIGIN, geometry, matrix, shape


def _signed_volume(mesh) -> float:
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@pytest.mark.parametrize(
    "mesh, volume",
    [
        (box_mesh(np.array([0.2, 0.1, 0.3])), 0.2 * 0.1 * 0.3),
        (cylinder_mesh(0.03, 0.2), np.pi * 0.03**2 * 0.2),
        (ellipsoid_mesh(np.array([0.05, 0.05, 0.05])), 4 / 3 * np.pi * 0.05**3),
        (capsule_mesh(0.02, 0.1), np.pi * 0.02**2 * 0.1 + 4 / 3 * np.pi * 0.02**3),
    ],
)
def test_primitives_are_closed_outward_and_of_the_right_volume(mesh, volume):
    # A positive signed volume equal to the solid's means closed, counter-clockwise-outward triangles.
    assert _signed_volume(mesh) == pytest.approx(volume, rel=0.01)


def test_shape_local_pose_and_mesh_shapes():
    turned = shape(
        "cylinder",
        (0.04, 0.04, 0.3),
        position=(0.1, 0.0, 0.0),
        orientation=(np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)),
    )  # axis z -> -y
    mesh = shape_mesh(turned)
    assert np.allclose(mesh.vertices.min(0), (0.08, -0.15, -0.02), atol=1e-3)
    assert np.allclose(mesh.vertices.max(0), (0.12, 0.15, 0.02), atol=1e-3)
    triangle = shape(
        "mesh",
        (0, 0, 0),
        vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32),
        triangles=np.array([[0, 1, 2]], np.int32),
    )
    assert not shape_mesh(triangle).closed_outward
    broken = shape("mesh", (0, 0, 0), vertices=np.zeros((3, 3), np.float32), triangles=np.array([[0, 1, 3]], np.int32))
    with pytest.raises(ShapeError):
        shape_mesh(broken)
    with pytest.raises(ShapeError):
        shape_mesh(shape("box", (0.1, -0.1, 0.1)))


def test_a_broken_body_is_left_out_and_the_rest_still_renders():
    broken = shape("mesh", (0, 0, 0), vertices=np.zeros((3, 3), np.float32), triangles=np.array([[0, 1, 7]], np.int32))
    scene = ReplicaScene(geometry({"bad": [broken], "wall": [shape("box", (10.0, 10.0, 0.1))]}))
    assert scene.body_names == ("wall",) and "bad" in scene.problems
    assert scene.missing(["bad", "wall", "new"]) == ["new"]
    camera = DepthCamera(CAMERA_AT_ORIGIN, noise=NoiseConfig.exact())
    clean = camera.render_clean(scene, {"wall": matrix((0.0, 0.0, 1.05)), "bad": matrix((0, 0, 0.6))})
    assert np.allclose(clean.depth, 1.0, atol=1e-6)


def test_quaternion_matrix_matches_axis_angle():
    angle = 0.7
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    quaternion = np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])
    rotation = quaternion_to_matrix(quaternion)
    assert np.allclose(rotation @ axis, axis)
    assert np.isclose(np.trace(rotation), 1 + 2 * np.cos(angle))


def test_a_floor_reaching_behind_the_camera_is_clipped_not_lost():
    # The camera 1 m above a big floor, looking down at 45 degrees: the floor's triangles pass behind it.
    pose = look_at(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    camera = DepthCamera(pose, noise=NoiseConfig.exact())
    clean = camera.render_clean(
        geometry({"floor": [shape("box", (20.0, 20.0, 0.02))]}), {"floor": matrix((0.0, 0.0, -0.01))}
    )
    # The optical axis meets the floor at range sqrt(2): depth (z) sqrt(2) at the image centre.
    assert clean.depth[240, 320] == pytest.approx(np.sqrt(2), rel=2e-3)
    assert np.isfinite(clean.depth).all()  # the view (half-height 24.5 deg) stays below the horizon
    above_axis = np.arctan(239.5 / 525.0)
    top_row_depth = np.cos(above_axis) / np.sin(np.pi / 4 - above_axis)
    assert clean.depth[0, 320] == pytest.approx(top_row_depth, rel=2e-3)
    # The floor's vertices behind the camera were clipped, not dropped: the bottom row is floor too.
    assert clean.depth[479, 320] == pytest.approx(np.cos(above_axis) / np.sin(np.pi / 4 + above_axis), rel=2e-3)
