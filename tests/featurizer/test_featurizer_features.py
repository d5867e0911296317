"""The whole pipeline on synthetic frames: 127 named finite features, histograms that sum to one, angles
where §5.1 puts them, and a completed box within 1 cm of the truth (yaw within 10 degrees for boxes)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.shared.feature_schema import FEATURE_INDEX, FEATURE_NAMES, HISTOGRAM_FAMILIES
from tests.featurizer.synthetic_scene import Camera, Primitive, Scene, render

DOCS = Path(__file__).resolve().parents[2] / "docs" / "featurizer.md"
FEATURIZER = Featurizer(FeaturizerConfig(bbox_kind="completed"))  # the box completed behind the visible points

OBJECTS = [
    Primitive("box", (0.045, 0.065, 0.105), x=-0.30, y=0.05, yaw=np.radians(35)),
    Primitive("box", (0.07, 0.07, 0.07), x=-0.42, y=0.25, yaw=np.radians(10)),
    Primitive("cylinder", (0.066, 0.066, 0.10), x=-0.28, y=0.27),
    Primitive("sphere", (0.066, 0.066, 0.066), x=-0.40, y=0.05),
]


def _values(result, family: str) -> np.ndarray:
    start = FEATURE_INDEX[f"{family}_hist_00"]
    return result.values[start : start + 24]


def test_names_are_127_unique_in_the_documented_order() -> None:
    assert len(FEATURE_NAMES) == 127 == len(set(FEATURE_NAMES))
    assert FEATURE_NAMES[:7] == (
        "bbox_size_x",
        "bbox_size_y",
        "bbox_size_z",
        "bbox_center_x",
        "bbox_center_y",
        "bbox_center_z",
        "bbox_yaw",
    )
    assert FEATURE_NAMES[7] == "azimuth_hist_00" and FEATURE_NAMES[26] == "azimuth_hist_19"
    assert FEATURE_NAMES[27:31] == ("azimuth_min", "azimuth_max", "azimuth_mean", "azimuth_std")
    assert FEATURE_NAMES[-1] == "k2_std"
    assert HISTOGRAM_FAMILIES == ("azimuth", "zenith", "shape_index", "k1", "k2")


def test_the_docs_list_the_names_in_the_same_order() -> None:
    documented = re.findall(r"^\| (\d+) \| `([a-z0-9_]+)` \|", DOCS.read_text(), flags=re.MULTILINE)
    assert [(int(index), name) for index, name in documented] == list(enumerate(FEATURE_NAMES))


@pytest.mark.parametrize("obj", OBJECTS, ids=lambda o: f"{o.shape}-{o.size[0]}")
def test_features_are_finite_and_the_box_is_within_1cm(obj: Primitive) -> None:
    points, transform = render(Scene([obj]), seed=21)
    result = FEATURIZER.featurize(points, transform)
    assert result.values.shape == (127,) and np.isfinite(result.values).all()
    for family in HISTOGRAM_FAMILIES:
        histogram = _values(result, family)[:20]
        assert histogram.sum() == pytest.approx(1.0) and (histogram >= 0).all()
        low, high, mean, std = _values(result, family)[20:]
        assert low <= mean <= high and std >= 0
    np.testing.assert_allclose(result.box.size, obj.axis_aligned_size(), atol=0.01)
    np.testing.assert_allclose(result.box.center, obj.center, atol=0.01)
    named = result.as_dict()
    assert named["bbox_size_z"] == pytest.approx(obj.size[2], abs=0.01)
    assert result.box.revolution == (obj.shape != "box")
    if obj.shape == "box":
        period = np.pi / 2 if obj.size[0] == obj.size[1] else np.pi
        long_edge_yaw = obj.yaw if obj.size[0] >= obj.size[1] else obj.yaw + np.pi / 2
        error = (named["bbox_yaw"] - long_edge_yaw + period / 2) % period - period / 2
        assert abs(np.degrees(error)) < 10
    else:
        assert named["bbox_yaw"] == 0.0


def test_normal_angles_land_where_section_5_1_puts_them() -> None:
    # A box square to the robot, seen from the front: top face (normal +z) at azimuth 0 (bin 00), front
    # face (normal -x) at 270 degrees (bin 15); both are perpendicular to y: zenith 90 degrees (bin 10).
    box = Primitive("box", (0.06, 0.06, 0.06), x=-0.35, y=0.15)
    points, transform = render(Scene([box]), Camera(eye=(-1.10, 0.15, 0.45)), seed=2)
    result = FEATURIZER.featurize(points, transform)
    azimuth, zenith = _values(result, "azimuth")[:20], _values(result, "zenith")[:20]
    assert azimuth[0] + azimuth[19] > 0.25 and azimuth[15] + azimuth[14] > 0.25
    assert zenith[9] + zenith[10] > 0.8
    shape_index = _values(result, "shape_index")[:20]
    assert shape_index[10] > 0.6  # flat faces sit at 0


def test_the_same_frame_gives_the_same_features() -> None:
    points, transform = render(Scene([OBJECTS[0]]), seed=5)
    first = FEATURIZER.featurize(points, transform).values
    second = Featurizer(FEATURIZER.config).featurize(points.copy(), transform.copy()).values
    np.testing.assert_array_equal(first, second)


def test_a_third_of_the_returns_missing_still_gives_the_box() -> None:
    box = OBJECTS[0]
    points, transform = render(Scene([box]), dropout=0.3, seed=9)
    result = FEATURIZER.featurize(points, transform)
    assert result.segmentation.candidates == 1
    np.testing.assert_allclose(result.box.size, box.axis_aligned_size(), atol=0.01)
    np.testing.assert_allclose(result.box.center, box.center, atol=0.01)
