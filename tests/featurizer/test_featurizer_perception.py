"""The Perception Manager without a bus: requests, stale frames, calibrations and the reply message."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import Featurizer
from graspling.services.featurizer.perception import PerceptionManager
from graspling.shared import codec
from graspling.shared import messages as m
from graspling.shared.feature_schema import FEATURE_SET
from tests.featurizer.synthetic_scene import Primitive, Scene, render

NOW = 1_000.0


@pytest.fixture(scope="module")
def scene() -> tuple[m.PointCloudFrame, m.Transform]:
    points, transform = render(Scene([Primitive("cylinder", (0.066, 0.066, 0.102))]), seed=8)
    frame = m.PointCloudFrame(stamp=NOW - 0.1, seq=41, scene_seq=3, points=points)
    calibration = m.Transform(
        source_frame="kinect", target_frame="robot", stated_error_m=0.0, stated_error_deg=0.0, matrix=transform
    )
    return frame, calibration


def _manager() -> PerceptionManager:
    return PerceptionManager(Featurizer(), max_frame_age_s=2.0, clock=lambda: NOW)


def _error(call) -> FeaturizerError:
    with pytest.raises(FeaturizerError) as caught:
        call()
    return caught.value


def test_an_answer_is_a_valid_message_that_survives_the_wire(scene) -> None:
    frame, calibration = scene
    reply = _manager().answer(
        m.FeaturesRequest(min_scene_seq=3, timeout_s=1.0), lambda seq, wait: frame, lambda: calibration
    )
    assert (reply.frame_seq, reply.scene_seq, reply.stamp) == (41, 3, frame.stamp)
    assert reply.feature_set == FEATURE_SET and reply.candidates == 1 and reply.point_count > 500
    decoded = codec.decode(codec.encode(reply), m.ObjectFeatures)
    np.testing.assert_array_equal(decoded.values, reply.values)
    assert decoded.feature_set == reply.feature_set
    np.testing.assert_allclose(decoded.bbox_size, (0.066, 0.066, 0.102), atol=0.01)


def test_bad_requests_name_their_field(scene) -> None:
    frame, calibration = scene
    manager = _manager()
    for request, field in [
        (m.FeaturesRequest(min_scene_seq=-1), "min_scene_seq"),
        (m.FeaturesRequest(timeout_s=0.0), "timeout_s"),
        (m.FeaturesRequest(timeout_s=10.5), "timeout_s"),
    ]:
        error = _error(lambda request=request: manager.answer(request, lambda s, w: frame, lambda: calibration))
        assert (error.code, error.field) == ("bad_request", field)


def test_stale_frames_are_refused(scene) -> None:
    frame, calibration = scene
    manager = _manager()
    older_scene = _error(lambda: manager.features_of(frame, calibration, min_scene_seq=4))
    assert (older_scene.code, older_scene.field) == ("failed", "scene_seq")
    old = m.PointCloudFrame(stamp=NOW - 5.0, seq=1, scene_seq=3, points=frame.points)
    too_old = _error(lambda: manager.features_of(old, calibration))
    assert (too_old.code, too_old.field) == ("failed", "stamp")
    assert manager.stats.stale == 2 and manager.stats.answered == 0
    # Age checks can be switched off (a replayed recording).
    relaxed = PerceptionManager(Featurizer(), max_frame_age_s=0.0, clock=lambda: NOW)
    assert relaxed.features_of(old, calibration).frame_seq == 1


def test_a_calibration_of_other_frames_is_refused(scene) -> None:
    frame, calibration = scene
    wrong = m.Transform(
        source_frame="robot", target_frame="kinect", stated_error_m=0.0, stated_error_deg=0.0, matrix=calibration.matrix
    )
    error = _error(lambda: _manager().features_of(frame, wrong))
    assert (error.code, error.field) == ("failed", "source_frame")


def test_bad_frames_are_structured_errors_never_crashes(scene) -> None:
    frame, calibration = scene
    manager = _manager()
    nan_frame = m.PointCloudFrame(stamp=NOW, seq=2, scene_seq=3, points=np.full_like(frame.points, np.nan))
    assert _error(lambda: manager.features_of(nan_frame, calibration)).code == "failed"
    zeros = m.PointCloudFrame(stamp=NOW, seq=3, scene_seq=3, points=np.zeros_like(frame.points))
    assert _error(lambda: manager.features_of(zeros, calibration)).code in ("failed", "not_found")
    rng = np.random.default_rng(1)
    noise = m.PointCloudFrame(
        stamp=NOW, seq=4, scene_seq=3, points=rng.normal(0, 1, frame.points.shape).astype(np.float32)
    )
    assert _error(lambda: manager.features_of(noise, calibration)).code in ("failed", "not_found")
    assert manager.stats.failed == 3


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    nan_fraction=st.floats(0.0, 1.0),
    height=st.integers(8, 60),
    width=st.integers(8, 80),
    scale=st.floats(1e-3, 1e3),
)
def test_garbage_frames_give_structured_errors_or_finite_features(seed, nan_fraction, height, width, scale) -> None:
    rng = np.random.default_rng(seed)
    points = (rng.normal(0.0, 1.0, (height, width, 3)) * scale).astype(np.float32)
    points[rng.random((height, width)) < nan_fraction] = np.nan
    # Half the time: a table-like plane in front of the camera, to get past the table test.
    if seed % 2:
        rows, cols = np.mgrid[0:height, 0:width]
        points[..., 0] = (cols - width / 2) * 0.01
        points[..., 1] = 0.2 + rng.normal(0, 0.002, (height, width))
        points[..., 2] = 0.5 + rows * 0.02
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rotation *= np.sign(np.linalg.det(rotation))
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rotation, rng.normal(0, 1, 3)
    try:
        result = Featurizer().featurize(points, transform)
    except FeaturizerError as error:
        assert error.code in ("bad_request", "failed", "not_found")
    else:
        assert np.isfinite(result.values).all() and len(result.values) == 127
