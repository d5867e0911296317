"""Table-top segmentation on synthetic Kinect frames: the table is detected (not assumed), the object of
interest follows the documented rule, and every bad frame is a structured error."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.geometry import fit_horizontal_plane, min_area_rectangle
from graspling.services.featurizer.segmentation import SegmentationConfig, segment
from tests.featurizer.synthetic_scene import TABLE_TOP_Z, Camera, Primitive, Scene, render

CONFIG = SegmentationConfig()


def _segment(scene: Scene, camera: Camera | None = None):
    points, transform = render(scene, camera, seed=11)
    return segment(points, transform, CONFIG, np.random.default_rng(0)), points, transform


def _arm_link(x: float, y: float, bottom_z: float) -> o3d.geometry.TriangleMesh:
    """A forearm-like bar hovering over the table, reaching in from the robot's side (+x)."""
    link = o3d.geometry.TriangleMesh.create_box(0.25, 0.05, 0.05)
    link.translate((x, y - 0.025, bottom_z))
    return link


@pytest.mark.parametrize("table_z", [-0.05, -0.14])
def test_table_height_is_detected_not_assumed(table_z: float) -> None:
    can = Primitive("cylinder", (0.06, 0.06, 0.10))
    result, _, _ = _segment(Scene([can], table_top_z=table_z))
    assert result.table.z_at(-0.35, 0.15) == pytest.approx(table_z, abs=0.002)
    assert result.table.tilt_deg() < 0.5
    assert result.candidates == 1
    centroid = result.points.mean(axis=0)
    assert np.linalg.norm(centroid[:2] - (can.x, can.y)) < 0.02


def test_a_tilted_table_is_still_the_table() -> None:
    result, _, _ = _segment(Scene([Primitive("box", (0.05, 0.05, 0.08))], table_tilt_deg=3.0))
    assert result.table.tilt_deg() == pytest.approx(3.0, abs=0.3)
    assert result.candidates == 1


def test_the_largest_candidate_is_chosen_and_the_count_reported() -> None:
    big = Primitive("box", (0.07, 0.07, 0.15), x=-0.30, y=0.05)
    small = Primitive("sphere", (0.045,) * 3, x=-0.42, y=0.28)
    result, _, _ = _segment(Scene([big, small]))
    assert result.candidates == 2
    # The visible points lean towards the camera (the front face): the centroid is near, not at, the centre.
    assert np.linalg.norm(result.points.mean(axis=0)[:2] - (big.x, big.y)) < 0.035


def test_hovering_arm_and_objects_outside_the_workspace_are_not_candidates() -> None:
    can = Primitive("cylinder", (0.05, 0.05, 0.08), x=-0.40, y=0.10)
    outside = Primitive("box", (0.08, 0.08, 0.18), x=-0.40, y=-0.30)  # a bigger object, off to the left
    scene = Scene([can, outside], extra=[_arm_link(-0.34, 0.25, TABLE_TOP_Z + 0.10)])
    result, _, _ = _segment(scene)
    assert result.clusters >= 2  # the arm link is above the table, in the crop ...
    assert result.candidates == 1  # ... but neither it nor the outside box qualifies
    assert np.linalg.norm(result.points.mean(axis=0)[:2] - (can.x, can.y)) < 0.02
    assert result.points[:, 2].max() < TABLE_TOP_Z + 0.085  # no arm points in the object


def test_an_arm_resting_on_the_table_is_not_an_object() -> None:
    # A forearm lying on the table from the robot's side into the workspace, its upper arm rising to the
    # shoulder: it touches the table and its centroid is in the workspace, but it goes on beyond the crop.
    forearm = o3d.geometry.TriangleMesh.create_box(0.30, 0.06, 0.05)
    forearm.translate((-0.33, 0.22, TABLE_TOP_Z + 0.002))
    upper_arm = o3d.geometry.TriangleMesh.create_box(0.06, 0.06, 0.45)
    upper_arm.translate((-0.09, 0.22, TABLE_TOP_Z + 0.002))
    block = Primitive("box", (0.05, 0.05, 0.05), x=-0.40, y=0.05)
    result, _, _ = _segment(Scene([block], extra=[forearm, upper_arm]))
    assert result.candidates == 1
    assert np.linalg.norm(result.points.mean(axis=0)[:2] - (block.x, block.y)) < 0.02
    with pytest.raises(FeaturizerError) as caught:
        _segment(Scene([], extra=[forearm, upper_arm]))
    assert caught.value.code == "not_found" and "beyond" in caught.value.message


def test_errors_for_bad_frames() -> None:
    points, transform = render(Scene([Primitive("box", (0.05, 0.05, 0.05))]), seed=1)
    rng = np.random.default_rng(0)

    def code_of(points_in, transform_in) -> tuple[str, str | None]:
        with pytest.raises(FeaturizerError) as caught:
            segment(points_in, transform_in, CONFIG, rng)
        return caught.value.code, caught.value.field

    assert code_of(np.full_like(points, np.nan), transform) == ("failed", "points")
    assert code_of(points[:, :, :2], transform) == ("bad_request", "points")
    assert code_of(points, transform[:3]) == ("bad_request", "matrix")
    skewed = transform.copy()
    skewed[:3, :3] *= 2.0
    assert code_of(points, skewed) == ("bad_request", "matrix")
    nan_transform = transform.copy()
    nan_transform[0, 3] = np.nan
    assert code_of(points, nan_transform) == ("bad_request", "matrix")
    # No table: the same object floating in front of a wall.
    wall = o3d.geometry.TriangleMesh.create_box(0.02, 1.5, 1.5)
    wall.translate((-0.10, -0.6, -0.8))
    no_table, _ = render(Scene([Primitive("box", (0.05, 0.05, 0.05))], table=False, floor=False, extra=[wall]))
    assert code_of(no_table, transform)[0] == "failed"
    # A table and nothing on it.
    empty, _ = render(Scene([]), seed=3)
    assert code_of(empty, transform)[0] == "not_found"


def test_ransac_plane_and_min_area_rectangle() -> None:
    rng = np.random.default_rng(5)
    xy = rng.uniform(-0.3, 0.3, (3000, 2))
    tilt = np.radians(4.0)
    z = -0.08 + np.tan(tilt) * xy[:, 0] + rng.normal(0, 0.001, 3000)
    outliers = rng.uniform(-0.3, 0.3, (600, 3))
    cloud = np.concatenate([np.column_stack([xy, z]), outliers]).astype(np.float32)
    plane = fit_horizontal_plane(cloud, rng, iterations=64, inlier_distance=0.005, max_tilt_deg=20)
    assert plane is not None
    assert plane.tilt_deg() == pytest.approx(4.0, abs=0.2)
    assert plane.z_at(0.0, 0.0) == pytest.approx(-0.08, abs=0.001)
    # A 6 x 3 cm rectangle turned by 30 degrees.
    u, v = rng.uniform(-0.03, 0.03, 2000), rng.uniform(-0.015, 0.015, 2000)
    yaw = np.radians(30.0)
    points = np.column_stack([u * np.cos(yaw) - v * np.sin(yaw) + 0.1, u * np.sin(yaw) + v * np.cos(yaw) - 0.2])
    rectangle = min_area_rectangle(points)
    assert np.degrees(rectangle.yaw) == pytest.approx(30.0, abs=1.0)
    assert rectangle.length == pytest.approx(0.06, abs=0.002)
    assert rectangle.width == pytest.approx(0.03, abs=0.002)
    np.testing.assert_allclose(rectangle.center, (0.1, -0.2), atol=0.002)
