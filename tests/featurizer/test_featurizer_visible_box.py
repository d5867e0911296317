"""The two boxes: the thesis' box of the visible points (§5.1) and the completed one.

A camera sees an object's near side only; the visible box's near face sits at the visible surface, its
far face at the farthest visible point, so its centre is pulled toward the camera by half of what is
hidden. The completed box is the one the featurizer had before the choice existed.
"""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.featurizer.box import BoxConfig, fit_box
from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.services.featurizer.geometry import Plane
from graspling.services.featurizer.perception import to_message
from graspling.shared import codec
from graspling.shared import messages as m
from tests.featurizer.synthetic_scene import Camera, Primitive, Scene, render

VISIBLE = Featurizer(FeaturizerConfig(bbox_kind="visible"))
COMPLETED = Featurizer(FeaturizerConfig(bbox_kind="completed"))
TABLE_Z = -0.05  # m, the synthetic table's top


def _half_cylinder(centre_xy: np.ndarray, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals of the side of an upright cylinder on the table, only the half that
    faces a camera far down -x (as kinect-sim's does): no top, no back."""
    angles = np.linspace(np.pi / 2, 3 * np.pi / 2, 91)  # the -x half: cos(angle) <= 0
    heights = np.linspace(TABLE_Z + 0.01, TABLE_Z + height, 30)
    angle, z = (grid.ravel() for grid in np.meshgrid(angles, heights))
    normals = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    points = np.column_stack([centre_xy + radius * normals[:, :2], z])
    return points.astype(np.float32), normals


def test_the_visible_box_of_a_half_seen_cylinder_stops_at_its_visible_half() -> None:
    centre, radius, height = np.array([-0.35, 0.15]), 0.04, 0.10
    points, normals = _half_cylinder(centre, radius, height)
    table = Plane(normal=np.array([0.0, 0.0, 1.0]), offset=-TABLE_Z, inlier_count=1000)

    visible = fit_box(points, points, normals, table, BoxConfig(), "visible")
    completed = fit_box(points, points, normals, table, BoxConfig(), "completed")

    assert visible.kind == "visible" and completed.kind == "completed"
    # near face on the surface, far face at the farthest point seen: the axis; centre pulled by r / 2
    assert visible.center[0] - visible.size[0] / 2 == pytest.approx(centre[0] - radius, abs=1e-6)
    assert visible.center[0] + visible.size[0] / 2 == pytest.approx(centre[0], abs=1e-6)
    assert visible.center[0] - centre[0] == pytest.approx(-radius / 2, abs=1e-6)
    # sideways the visible half spans the whole diameter, and nothing is added below the lowest point
    assert visible.size[1] == pytest.approx(2 * radius, abs=1e-4)
    assert visible.center[2] - visible.size[2] / 2 == pytest.approx(TABLE_Z + 0.01, abs=1e-6)
    # the completion finds the axis and the whole circle, and puts the bottom on the table (within the
    # few millimetres its weak prior pulls the axis toward the visible centre)
    assert completed.revolution and visible.revolution and visible.yaw == completed.yaw == 0.0
    np.testing.assert_allclose(completed.center[:2], centre, atol=0.003)
    np.testing.assert_allclose(completed.size[:2], [2 * radius, 2 * radius], atol=0.004)
    assert completed.center[2] - completed.size[2] / 2 == pytest.approx(TABLE_Z, abs=1e-6)


def test_an_unknown_box_kind_is_refused() -> None:
    points, normals = _half_cylinder(np.array([-0.35, 0.15]), 0.04, 0.10)
    table = Plane(normal=np.array([0.0, 0.0, 1.0]), offset=-TABLE_Z, inlier_count=1000)
    with pytest.raises(ValueError, match="unknown box"):
        fit_box(points, points, normals, table, BoxConfig(), "hull")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("radius", "x", "y"), [(0.033, -0.355, 0.165), (0.045, -0.40, 0.05), (0.033, -0.30, 0.25)], ids=str
)
def test_a_rendered_ball_is_pulled_toward_the_camera_by_half_its_hidden_depth(
    radius: float, x: float, y: float
) -> None:
    ball = Primitive("sphere", (2 * radius,) * 3, x=x, y=y)
    camera = Camera()
    points, transform = render(Scene([ball]), camera, seed=3)
    box = VISIBLE.featurize(points, transform).box
    # The camera sees the ball up to its horizon: the circle where the lines of sight touch it, r^2 / d
    # from the centre toward the eye with radius r sqrt(1 - r^2 / d^2); its farthest point along +x is
    # the farthest the camera can see. The near point (-x) faces the camera squarely.
    to_eye = np.asarray(camera.eye) - ball.center
    distance = float(np.linalg.norm(to_eye))
    u = to_eye / distance
    horizon_far_x = (
        ball.center[0]
        + radius**2 / distance * u[0]
        + radius * np.sqrt(1 - (radius / distance) ** 2) * np.sqrt(1 - u[0] ** 2)
    )
    near_x = box.center[0] - box.size[0] / 2
    far_x = box.center[0] + box.size[0] / 2
    assert near_x == pytest.approx(ball.center[0] - radius, abs=0.002)  # the near face is on the surface
    # the far face: at the horizon at most; the last pixels before it look at the surface edge-on, too
    # few and too spread to join the cluster, so up to 7 mm of it goes unseen too
    assert horizon_far_x - 0.007 <= far_x <= horizon_far_x + 0.001
    expected_pull = ((ball.center[0] - radius) + horizon_far_x) / 2 - ball.center[0]  # < 0: toward the camera
    assert expected_pull < -0.008
    assert expected_pull - 0.004 <= box.center[0] - ball.center[0] <= expected_pull + 0.001
    # the top is seen; the bottom is the lowest point segmented, above the table by the segmentation's
    # 8 mm and by the underside the camera above the table cannot see
    assert box.center[2] + box.size[2] / 2 == pytest.approx(TABLE_Z + 2 * radius, abs=0.002)
    assert box.center[2] - box.size[2] / 2 > TABLE_Z + 0.008


def test_the_completed_box_is_todays_and_the_kinds_differ_only_in_the_box() -> None:
    ball = Primitive("sphere", (0.066, 0.066, 0.066), x=-0.355, y=0.165)
    prism = Primitive("box", (0.045, 0.065, 0.105), x=-0.30, y=0.05, yaw=np.radians(35))
    for obj in (ball, prism):
        points, transform = render(Scene([obj]), seed=11)
        visible, completed = VISIBLE.featurize(points, transform), COMPLETED.featurize(points, transform)
        # the completion as before the choice: the object's whole box, bottom on the table
        np.testing.assert_allclose(completed.box.center, obj.center, atol=0.005)
        np.testing.assert_allclose(completed.box.size, obj.axis_aligned_size(), atol=0.006)
        # the same cloud, the same yaw and surface histograms: only the box's extent follows the choice
        np.testing.assert_array_equal(visible.values[6:], completed.values[6:])
        np.testing.assert_array_equal(visible.values[:6], np.concatenate([visible.box.size, visible.box.center]))
        assert visible.box.yaw == completed.box.yaw
    # a prism's top face shows its whole footprint: the two boxes agree in x and y
    np.testing.assert_allclose(visible.box.center[:2], completed.box.center[:2], atol=0.002)


def test_the_default_is_the_thesis_box_and_the_reply_says_which_box() -> None:
    assert FeaturizerConfig().bbox_kind == "visible"
    points, transform = render(Scene([Primitive("sphere", (0.066,) * 3)]), seed=4)
    frame = m.PointCloudFrame(stamp=1.0, seq=3, scene_seq=2, points=points)
    for featurizer, kind in ((VISIBLE, "visible"), (COMPLETED, "completed")):
        reply = codec.decode(codec.encode(to_message(featurizer.featurize(points, transform), frame)), m.ObjectFeatures)
        assert reply.bbox_kind == kind
        assert reply.VERSION >= 2  # the reply names its box since ObjectFeatures 2
