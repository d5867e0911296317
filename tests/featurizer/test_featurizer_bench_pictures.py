"""The bench on kinect-sim's camera and icub-sim's catalog (one pose: every object's box within 1 cm), and
the pictures (five PNGs for a frame)."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.bench.featurize import markdown_table, run_bench
from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.pictures import write_pictures
from tests.featurizer.synthetic_scene import Primitive, Scene, render


def test_every_catalog_object_is_featurized_within_1cm_at_the_workspace_centre() -> None:
    bench = run_bench(poses=((-0.35, 0.15, 40.0),), repeats=1)
    rows = bench["accuracy"]["rows"]
    assert len(rows) >= 10 and bench["accuracy"]["summary"]["failed"] == 0
    for row in rows:
        assert row["finite"] and row["candidates"] == 1, row
        assert row["max_size_error_cm"] <= 1.0 and row["max_centre_error_cm"] <= 1.0, row
        if row["shape"] == "box":
            assert row["yaw_error_deg"] <= 10.0, row
    assert bench["figures"]["featurize_ms_median"] > 0
    assert markdown_table(bench).count("\n") == len(rows) + 1


def test_pictures_are_written(tmp_path) -> None:
    points, transform = render(Scene([Primitive("box", (0.05, 0.07, 0.10), yaw=0.5)]), seed=3)
    paths = write_pictures(points, transform, tmp_path / "out", prefix="block")
    assert [path.name for path in paths] == [
        f"block_{part}.png" for part in ("scene", "object", "normals", "curvature", "histograms")
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_pictures_of_a_frame_without_an_object_raise_the_featurizer_error(tmp_path) -> None:
    points, transform = render(Scene([]), seed=3)
    with pytest.raises(FeaturizerError) as caught:
        write_pictures(points, transform, tmp_path)
    assert caught.value.code == "not_found"
    assert not any(tmp_path.iterdir())
    assert np.isfinite(transform).all()
