"""featurizer on the bus: the object of interest's 127 features from the Kinect's frames.

    graspling run featurizer                      # with the router of `graspling up` on localhost
    python -m graspling.services.featurizer.service --connect tcp/127.0.0.1:7447

Answers ``featurizer/features`` (a frame of scene >= N from ``kinect/snapshot``, the calibration from
``tf/kinect/robot``) and, while anyone subscribes to ``featurizer/object``, featurizes the newest
``kinect/points`` frame whenever it is done with the previous one and publishes the result (frames that
arrive while it is busy are skipped, never queued). The logic lives in :mod:`.perception` and
:mod:`.featurizer`; this module only wires it to the bus.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from graspling.services.featurizer.box import BOX_KINDS
from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.services.featurizer.perception import PerceptionManager
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Latest, Publisher, Subscription
from graspling.shared.clients import KinectClient
from graspling.shared.config import section, setting
from graspling.shared.errors import NOT_READY, TIMEOUT, RpcError, RpcTimeout, RpcUnavailable
from graspling.shared.runner import ServiceConfig, run_service

log = logging.getLogger("graspling.featurizer")

SERVICE = "featurizer"
STATS_EVERY_S = 30.0  # s between the log lines that report what was featurized
SNAPSHOT_MARGIN_S = 2.0  # s the rpc to kinect/snapshot may take beyond the wait it asks for
IDLE_POLL_S = 0.5  # s between checks whether anyone subscribes to featurizer/object


@dataclass
class Config(ServiceConfig):
    """The featurizer's settings: its pipeline (:class:`FeaturizerConfig`) and how it uses the bus."""

    features: FeaturizerConfig = section(
        FeaturizerConfig,
        flags={
            "seed": "seeds RANSAC's sampling (re-seeded per frame: the same frame, the same features)",
            "segmentation.workspace_x": "m, robot x range (min,max) of objects",
            "segmentation.workspace_y": "m, robot y range (min, max)",
            # which box the first 7 features (and the reply's bbox_*) describe; docs/featurizer.md, "The box"
            "bbox_kind": "visible: min/max of the points seen (thesis 5.1); completed: back completed",
        },
    )
    max_frame_age_s: float = setting(2.0, "s; an older frame is stale and refused (0: any age)")
    calibration_refresh_s: float = setting(10.0, "s between re-reads of tf/kinect/robot (a restarted camera)")
    calibration_timeout_s: float = setting(3.0, "s to wait for tf/kinect/robot")
    stream: bool = setting(True, "featurize kinect/points while featurizer/object has subscribers")


def build_manager(config: Config) -> PerceptionManager:
    """The perception logic a config describes; ValueError for a config that makes no sense."""
    segmentation = config.features.segmentation
    for name in ("workspace_x", "workspace_y"):
        bounds = getattr(segmentation, name)
        if len(bounds) != 2 or not bounds[0] < bounds[1]:
            raise ValueError(f"{name} needs two increasing numbers (min, max), got {list(bounds)}")
    if config.features.bbox_kind not in BOX_KINDS:
        raise ValueError(f"bbox_kind must be one of {', '.join(BOX_KINDS)}, got {config.features.bbox_kind!r}")
    return PerceptionManager(Featurizer(config.features), max_frame_age_s=config.max_frame_age_s)


class Calibration:
    """The camera->robot calibration from ``tf/kinect/robot``, re-read every ``refresh_s``; the last good
    one is kept when a re-read fails (the camera did not move because its service blinked)."""

    def __init__(self, bus: Bus, refresh_s: float, timeout_s: float) -> None:
        self._camera = KinectClient(bus)
        self._refresh_s = refresh_s
        self._timeout_s = timeout_s
        self._lock = threading.Lock()
        self._transform: m.Transform | None = None
        self._read_at = 0.0

    def get(self) -> m.Transform:
        """The current calibration; FeaturizerError ``not_ready`` when none was ever read."""
        with self._lock:
            if self._transform is not None and time.monotonic() - self._read_at < self._refresh_s:
                return self._transform
            try:
                self._transform = self._camera.calibration(timeout_s=self._timeout_s)
                self._read_at = time.monotonic()
            except (RpcError, RpcTimeout, RpcUnavailable) as error:
                if self._transform is None:
                    raise FeaturizerError(NOT_READY, f"no calibration yet: tf/kinect/robot: {error}") from None
                log.warning("tf/kinect/robot failed (%s); keeping the last calibration", error)
            return self._transform


def fetch_frame(bus: Bus, min_scene_seq: int, timeout_s: float) -> m.PointCloudFrame:
    """A frame of scene >= ``min_scene_seq`` from ``kinect/snapshot``, its failures as FeaturizerError."""
    try:
        return KinectClient(bus).snapshot(min_scene_seq, wait_s=timeout_s, timeout_s=timeout_s + SNAPSHOT_MARGIN_S)
    except RpcError as error:
        raise FeaturizerError(error.code, f"kinect/snapshot: {error.message}", error.field) from None
    except RpcTimeout:
        raise FeaturizerError(
            TIMEOUT, f"kinect/snapshot gave no answer within {timeout_s + SNAPSHOT_MARGIN_S:g} s"
        ) from None
    except RpcUnavailable:
        raise FeaturizerError(NOT_READY, "no camera answers kinect/snapshot") from None


class FeaturePublisher:
    """Publishes ``featurizer/object`` samples in frame order (an rpc answer about an older frame than
    the stream's last one is not re-published)."""

    def __init__(self, publisher: Publisher[m.ObjectFeatures]) -> None:
        self.publisher = publisher
        self._lock = threading.Lock()
        self._last: tuple[int, float] = (-1, float("-inf"))  # frame_seq and stamp of the last sample

    def put(self, features: m.ObjectFeatures) -> None:
        """Publish unless it is the last published frame again or an older one (by the frame's stamp:
        a restarted camera numbers its frames from 0 again)."""
        with self._lock:
            if features.stamp < self._last[1] or (features.frame_seq, features.stamp) == self._last:
                return
            self._last = (features.frame_seq, features.stamp)
            self.publisher.put(features)


def serve(config: Config, bus: Bus, stopping: threading.Event) -> None:
    """Serve features until ``stopping`` is set."""
    manager = build_manager(config)
    calibration = Calibration(bus, config.calibration_refresh_s, config.calibration_timeout_s)
    out = FeaturePublisher(bus.publisher(keys.FEATURES_STREAM))

    def features(request: m.FeaturesRequest) -> m.ObjectFeatures:
        try:
            reply = manager.answer(request, lambda seq, wait: fetch_frame(bus, seq, wait), calibration.get)
        except FeaturizerError as error:
            raise RpcError(error.code, error.message, error.field) from None
        out.put(reply)
        return reply

    bus.serve(keys.FEATURES, features)
    log.info(
        "workspace x %s, y %s (robot frame, m); box: %s; streaming %s",
        list(config.features.segmentation.workspace_x),
        list(config.features.segmentation.workspace_y),
        config.features.bbox_kind,
        "on demand" if config.stream else "off",
    )
    if not config.stream:
        stopping.wait()
        return
    _stream(bus, manager, calibration, out, stopping)


def _not_frame(done: int | None) -> Callable[[m.PointCloudFrame], bool]:
    """A wait_for predicate: true for any frame but number ``done`` (the last one featurized)."""
    return lambda frame: frame.seq != done


def _stream(
    bus: Bus, manager: PerceptionManager, calibration: Calibration, out: FeaturePublisher, stopping: threading.Event
) -> None:
    """Featurize the newest kinect/points frame whenever the last one is done, while anyone listens. The
    frames subscription exists only then: 30 frames of 3.7 MB a second are not free to receive."""
    subscription: Subscription[m.PointCloudFrame] | None = None
    newest: Latest[m.PointCloudFrame] = Latest()
    last_seq: int | None = None
    next_report = time.monotonic() + STATS_EVERY_S
    try:
        while not stopping.is_set():
            if time.monotonic() >= next_report:
                stats = manager.stats
                log.info(
                    "featurized %d frames, %d failed (%d stale); last error: %s",
                    stats.answered,
                    stats.failed,
                    stats.stale,
                    stats.last_error,
                )
                next_report += STATS_EVERY_S
            if not out.publisher.has_subscribers():
                if subscription is not None:
                    subscription.close()
                    # Forget the last frame too: when someone listens again it would be stale.
                    subscription, newest, last_seq = None, Latest(), None
                stopping.wait(IDLE_POLL_S)
                continue
            if subscription is None:
                subscription = Subscription(bus.session, keys.KINECT_POINTS, bus.namespace, newest)
            frame = newest.wait_for(_not_frame(last_seq), timeout_s=IDLE_POLL_S)
            if frame is None:
                continue
            last_seq = frame.seq
            try:
                out.put(manager.features_of(frame, calibration.get()))
            except FeaturizerError as error:
                failed = manager.stats.failed
                if failed in (1, 10, 100) or failed % 1000 == 0:
                    log.warning("frame %d: %s: %s (%d failures so far)", frame.seq, error.code, error.message, failed)
    finally:
        if subscription is not None:
            subscription.close()


def main(argv: list[str] | None = None) -> int:
    """``graspling run featurizer``."""
    return run_service(SERVICE, Config, serve, argv, description=__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
