"""The thesis' Perception Manager as plain logic: Kinect frames and the calibration in, ``ObjectFeatures``
messages out, every failure a :class:`FeaturizerError` with a bus error code. No bus here: the service
hands it functions that fetch frames and the calibration, tests hand it built messages.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import FeatureResult, Featurizer
from graspling.shared import messages as m
from graspling.shared.feature_schema import FEATURE_SET

MAX_REQUEST_TIMEOUT_S = 10.0  # s; as long as kinect/snapshot waits for a frame (featurizer/features'
#                                callers wait 15 s: the wait, the transfer and the featurizing fit)


def check_request(request: m.FeaturesRequest) -> None:
    """Refuse a request that cannot be answered sensibly (``bad_request`` naming the field)."""
    if request.min_scene_seq < 0:
        raise FeaturizerError(
            "bad_request", f"min_scene_seq must be >= 0, got {request.min_scene_seq}", "min_scene_seq"
        )
    if not 0.0 < request.timeout_s <= MAX_REQUEST_TIMEOUT_S:
        raise FeaturizerError(
            "bad_request",
            f"timeout_s must lie in (0, {MAX_REQUEST_TIMEOUT_S:g}] s, got {request.timeout_s:g}",
            "timeout_s",
        )


def check_transform(transform: m.Transform) -> np.ndarray:
    """The kinect->robot matrix of a calibration message; ``failed`` if it is not that calibration."""
    if transform.source_frame != "kinect" or transform.target_frame != "robot":
        raise FeaturizerError(
            "failed",
            f"the calibration maps {transform.source_frame!r} to {transform.target_frame!r}, not 'kinect' to 'robot'",
            "source_frame",
        )
    return np.asarray(transform.matrix, dtype=np.float64)


def to_message(result: FeatureResult, frame: m.PointCloudFrame) -> m.ObjectFeatures:
    """The bus message for a featurized frame."""
    return m.ObjectFeatures(
        stamp=frame.stamp,
        frame_seq=frame.seq,
        scene_seq=frame.scene_seq,
        feature_set=FEATURE_SET,
        point_count=int(len(result.points)),
        candidates=int(result.segmentation.candidates),
        bbox_yaw=float(result.box.yaw),
        bbox_kind=result.box.kind,
        values=result.values.astype(np.float64),
        bbox_center=result.box.center.astype(np.float64),
        bbox_size=result.box.size.astype(np.float64),
    )


@dataclass
class PerceptionStats:
    """What the manager did, for the service's log lines."""

    answered: int = 0  # featurized frames (rpc and stream)
    failed: int = 0  # frames that gave a structured error
    stale: int = 0  # frames refused as too old or showing an older scene
    last_error: str | None = None


class PerceptionManager:
    """Featurizes frames on request or as they stream; thread-safe (the featurizer keeps no state)."""

    def __init__(
        self, featurizer: Featurizer, max_frame_age_s: float = 2.0, clock: Callable[[], float] = time.time
    ) -> None:
        self.featurizer = featurizer
        self.max_frame_age_s = max_frame_age_s  # s; 0 accepts frames of any age
        self.stats = PerceptionStats()
        self._clock = clock
        self._lock = threading.Lock()

    def check_fresh(self, frame: m.PointCloudFrame, min_scene_seq: int = 0) -> None:
        """``failed`` for a frame that shows an older scene than asked, or was taken too long ago."""
        if frame.scene_seq < min_scene_seq:
            raise FeaturizerError(
                "failed",
                f"stale frame: it shows scene {frame.scene_seq}, scene >= {min_scene_seq} was asked for",
                "scene_seq",
            )
        age = self._clock() - frame.stamp
        if self.max_frame_age_s > 0 and age > self.max_frame_age_s:
            raise FeaturizerError(
                "failed", f"stale frame: taken {age:.2f} s ago, more than {self.max_frame_age_s:g} s", "stamp"
            )

    def features_of(self, frame: m.PointCloudFrame, transform: m.Transform, min_scene_seq: int = 0) -> m.ObjectFeatures:
        """The features of one frame (checked for freshness first)."""
        try:
            self.check_fresh(frame, min_scene_seq)
        except FeaturizerError as error:
            self._count(error, stale=True)
            raise
        try:
            result = self.featurizer.featurize(frame.points, check_transform(transform))
        except FeaturizerError as error:
            self._count(error)
            raise
        with self._lock:
            self.stats.answered += 1
        return to_message(result, frame)

    def answer(
        self,
        request: m.FeaturesRequest,
        fetch_frame: Callable[[int, float], m.PointCloudFrame],
        fetch_transform: Callable[[], m.Transform],
    ) -> m.ObjectFeatures:
        """Answer ``featurizer/features``: a frame of scene >= N from ``fetch_frame(N, timeout_s)``,
        the calibration from ``fetch_transform()`` (both raise FeaturizerError when they cannot)."""
        check_request(request)
        frame = fetch_frame(request.min_scene_seq, request.timeout_s)
        return self.features_of(frame, fetch_transform(), request.min_scene_seq)

    def _count(self, error: FeaturizerError, stale: bool = False) -> None:
        with self._lock:
            self.stats.failed += 1
            self.stats.stale += int(stale)
            self.stats.last_error = f"{error.code}: {error.message}"
