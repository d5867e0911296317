"""The Perception Manager without a bus: requests, stale frames, calibrations and the reply message."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import Featurizer
from graspling.services.featurizer.perception import PerceptionManager
from graspling.shared import codec
from graspling.shared import messages as m
from tests.featurizer.synthetic_scene import Primitive, Scene, render

NOW = 1_000.0


@pytest.fixture(scope="module")
def scene() -> tuple[m.PointCloudFrame, m.Transform]:
    points, transform = render(Scene([Primitive("cylinder", (0.066, 0.066, 0.102))]), seed=8)
    frame = m.PointCloudFrame(stamp=NOW - 0.1, seq=41, scene_seq=3, points=points)
    calibration = m.Transform(source_frame="kinect", target_frame="robot", stated_error_m=0.0,
                              stated_error_deg=0.0, matrix=transform)
    return frame, calibration


def _manager() -> PerceptionManager:
    return PerceptionManager(Featurizer(), max_frame_age_s=2.0, clock=lambda: NOW)


def _error(call) -> FeaturizerError:
    with pytest.raises(FeaturizerError) as caught:
        call()
    return caught.value


def test_an_answer_is_a_valid_message_that_survives_the_wire(scene) -> None:
    frame, calibration = scene
    reply = _manager().answer(m.FeaturesRequest(min_scene_seq=3, timeout_s=1.0),
                              lambda seq, wait: frame, lambda: calibration)
    assert (reply.frame_seq, reply.scene_seq, reply.stamp) == (41, 3, frame.stamp)
    assert len(reply.names) == 127 and reply.candidates == 1 and reply.point_count > 500
    decoded = codec.decode(codec.encode(reply), m.ObjectFeatures)
    np.testing.assert_array_equal(decoded.values, reply.values)
    assert decoded.names == reply.names
    np.testing.assert_allclose(decoded.bbox_size, (0.066, 0.066, 0.102), atol=0.01)


def test_bad_requests_name_their_field(scene) -> None:
    frame, calibration = scene
    manager = _manager()
    for request, field in [(m.FeaturesRequest(min_scene_seq=-1), "min_scene_seq"),
                           (m.FeaturesRequest(timeout_s=0.0), "timeout_s"),
                           (m.FeaturesRequest(timeout_s=600.0), "timeout_s")]:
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
    wrong = m.Transform(source_frame="robot", target_frame="kinect", stated_error_m=0.0, stated_error_deg=0.0,
                        matrix=calibration.matrix)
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
    noise = m.PointCloudFrame(stamp=NOW, seq=4, scene_seq=3,
                              points=rng.normal(0, 1, frame.points.shape).astype(np.float32))
    assert _error(lambda: manager.features_of(noise, calibration)).code in ("failed", "not_found")
    assert manager.stats.failed == 3
