"""kinect-sim's logic without the bus: world states and geometry in, Kinect frames out.

:class:`KinectSim` keeps the newest ``world/state``, knows when the replica needs (new) geometry from
``world/geometry``, re-renders only when the scene moved, and re-noises every streamed frame, as a real
sensor's noise changes from frame to frame. A snapshot is the first frame measured of the newest render:
the same whoever else streams or asks, so a watcher never changes what the experiment sees (the noise of
a render's first frame follows from the scene alone). Every frame carries the ``scene_seq`` of the world
state it shows. A frame never claims a scene whose bodies it cannot draw yet: while new geometry is on its
way, frames keep showing the last scene that was drawn completely (and say so by its ``scene_seq``). A
geometry reply speaks for every body the world named before it was asked for; one it leaves out has no
shapes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import zlib
from dataclasses import dataclass

import numpy as np

from graspling.services.kinect_sim.calibration import Calibration, CameraPlacement, calibrate
from graspling.services.kinect_sim.camera import DepthCamera, Intrinsics
from graspling.services.kinect_sim.frames import FrameStore
from graspling.services.kinect_sim.geometry import ShapeError
from graspling.services.kinect_sim.noise import NoiseConfig, PreparedDepth
from graspling.services.kinect_sim.replica import ReplicaScene
from graspling.services.kinect_sim.scene_follower import FollowerConfig, SceneFollower, Verdict
from graspling.shared import messages as m

log = logging.getLogger(__name__)

WORKSPACE_LIMIT = 100.0  # m; a body farther from the robot than this is a broken message


class BadWorldState(ValueError):
    """A ``world/state`` sample that cannot be right (rows that disagree, zero quaternions, ...)."""


def check_world_state(state: m.WorldState) -> None:
    """Raise :class:`BadWorldState` unless the state's rows line up and hold plausible poses.

    (The codec already refused NaN, wrong dtypes and wrong column counts.)
    """
    count = len(state.names)
    if state.positions.shape[0] != count or state.orientations.shape[0] != count:
        raise BadWorldState(
            f"{count} names but {state.positions.shape[0]} positions and {state.orientations.shape[0]} orientations"
        )
    if len(set(state.names)) != count:
        raise BadWorldState("body names repeat")
    if count and np.abs(state.positions).max() > WORKSPACE_LIMIT:
        raise BadWorldState(f"a body lies more than {WORKSPACE_LIMIT:g} m from the robot")
    if count and not np.all(np.abs(np.linalg.norm(state.orientations, axis=1) - 1.0) < 0.1):
        raise BadWorldState("orientations must be unit quaternions")
    if state.scene_seq < 0:
        raise BadWorldState("scene_seq must be >= 0")


def scene_key(state: m.WorldState) -> int:
    """A 32-bit digest of what a world state shows: its bodies and their poses (to 1 µm / 1e-6)."""
    digest = zlib.crc32("\n".join(state.names).encode())
    for values in (state.positions, state.orientations):
        rounded = np.round(np.asarray(values, dtype=np.float64), 6) + 0.0  # + 0.0: no -0.0 bytes
        digest = zlib.crc32(rounded.tobytes(), digest)
    return digest


@dataclass
class SensorStats:
    """Counters for the logs and the tests."""

    frames: int = 0  # frames produced
    renders: int = 0  # clean renders (the rest were re-noised)
    states: int = 0  # world states accepted
    rejected_states: int = 0  # world states refused as malformed
    ignored_states: int = 0  # world states out of line with the scene_seq followed (late, or a far jump)
    resyncs: int = 0  # times the scene_seq followed was given up for what the world publishes now
    geometries: int = 0  # geometries installed
    rejected_geometries: int = 0  # geometries refused


class KinectSim:
    """The simulated Kinect: thread-safe intake of world states and geometry, one frame per call."""

    def __init__(
        self,
        placement: CameraPlacement | None = None,
        intrinsics: Intrinsics | None = None,
        noise: NoiseConfig | None = None,
        rotation_error_deg: float = 1.5,
        translation_error_m: float = 0.01,
        seed: int = 0,
        follower: FollowerConfig | None = None,
    ) -> None:
        placement = placement or CameraPlacement()
        self.calibration: Calibration = calibrate(
            placement.camera_to_robot(), rotation_error_deg, translation_error_m, seed
        )
        self._noise_seed = int(np.random.SeedSequence([seed, 0x4E01]).generate_state(1)[0])
        self.camera = DepthCamera(self.calibration.true_camera_to_robot, intrinsics, noise, seed=self._noise_seed)
        self.frames: FrameStore[m.PointCloudFrame] = FrameStore()
        self.stats = SensorStats()
        self._lock = threading.Lock()
        self._state_arrived = threading.Condition(self._lock)
        self._follower = SceneFollower(follower)
        self._epoch = 0  # bumped on a resync: a frame rendered from a state before it shows no world now
        self._state: m.WorldState | None = None
        self._replica: ReplicaScene | None = None
        self._first_seen: dict[str, float] = {}  # body name -> monotonic time it joined the world state
        self._fetch_started: float | None = None  # monotonic time of the geometry fetch under way
        self._replica_requested_at = 0.0  # monotonic time the replica's geometry was asked for
        # The render that frames are being noised from, and the state it shows.
        self._rendered_state: m.WorldState | None = None
        self._rendered_replica: ReplicaScene | None = None
        self._prepared: PreparedDepth | None = None
        self._rendered_key = 0  # what the render shows (scene_key), and the frames noised from it so far:
        self._frames_of_render = 0  # together they seed a frame's noise (see next_frame)
        self._rendered_epoch = 0  # the resync epoch of the render: an older one shows a world that is gone
        self._first_of_render: m.PointCloudFrame | None = None  # what snapshots answer while the scene stays
        self._seq = 0

    # -- intake (any thread) --------------------------------------------------------------------------
    def on_world_state(self, state: m.WorldState) -> Verdict:
        """Take a ``world/state`` sample; raise :class:`BadWorldState` (and keep the old one) if broken.

        The scene_seq rule of :mod:`.scene_follower` judges it: the verdict says whether it was taken,
        ignored as out of line, or taken as a resync (the caller logs that); on a resync the frames of the
        old sequence are forgotten, so no snapshot hands one out as showing the new."""
        try:
            check_world_state(state)
        except BadWorldState:
            with self._lock:
                self.stats.rejected_states += 1
            raise
        now = time.monotonic()
        with self._lock:
            verdict = self._follower.offer(state.scene_seq)
            self.stats.ignored_states = self._follower.ignored
            self.stats.resyncs = self._follower.resyncs
            self._state_arrived.notify_all()
            if verdict is Verdict.IGNORE:
                return verdict
            if verdict is Verdict.RESYNC:
                self._epoch += 1
                self.frames.forget()
            if self._state is None or state.names != self._state.names:
                # A body that left and came back is new again: its old shapes may not be its shapes.
                self._first_seen = {name: self._first_seen.get(name, now) for name in state.names}
            self._state = state
            self.stats.states += 1
        return verdict

    @property
    def follower_config(self) -> FollowerConfig:
        return self._follower.config

    @property
    def scene_seq_followed(self) -> int | None:
        """The high mark of the world's scene_seq (None before the first state)."""
        with self._lock:
            return self._follower.high

    @property
    def last_resync(self) -> tuple[int, int] | None:
        """(old high mark, new scene_seq) of the last resync, for the log line."""
        with self._lock:
            return self._follower.last_resync

    def wait_scene_settled(self, timeout_s: float) -> bool:
        """Wait while the world's states are all out of line with the scene followed (a resync may be
        coming: the newest frame may show a world that is gone); False if still so after ``timeout_s``."""
        with self._lock:
            return self._state_arrived.wait_for(lambda: not self._follower.pending, timeout=max(timeout_s, 0.0))

    def geometry_wanted(self) -> bool:
        """Whether ``world/geometry`` should be fetched now: the newest state names a body the replica
        has no word on, and no fetch is under way. Returning True starts a fetch: answer it with
        :meth:`on_geometry` or :meth:`geometry_failed`."""
        with self._lock:
            if self._state is None or self._fetch_started is not None:
                return False
            if self._replica is not None and not self._unresolved(
                self._state, self._replica, self._replica_requested_at
            ):
                return False
            self._fetch_started = time.monotonic()
            return True

    def geometry_failed(self) -> None:
        """The fetch :meth:`geometry_wanted` started failed: let it ask again."""
        with self._lock:
            self._fetch_started = None

    def on_geometry(self, geometry: m.SceneGeometry) -> None:
        """Install a ``world/geometry`` reply as the replica; raise ShapeError if none of it is usable.

        The reply speaks for every body the world had named before it was asked for: a body it does not
        list has no shapes, and is not drawn (nor asked about again)."""
        requested_at = self._fetch_started
        try:
            replica = ReplicaScene(geometry)
        except ShapeError:
            with self._lock:
                self.stats.rejected_geometries += 1
                self._fetch_started = None
            raise
        with self._lock:
            self._replica = replica
            self._replica_requested_at = time.monotonic() if requested_at is None else requested_at
            self._fetch_started = None
            self.stats.geometries += 1

    def _unresolved(self, state: m.WorldState, replica: ReplicaScene, requested_at: float) -> list[str]:
        """Bodies of ``state`` missing from ``replica`` that the world named only after the replica's
        geometry was asked for: the replica cannot know them."""
        return [
            name for name in replica.missing(state.names) if self._first_seen.get(name, requested_at) > requested_at
        ]

    # -- output (the frame loop's thread) -----------------------------------------------------------
    def next_frame(self, stamp: float, stream: bool = True) -> tuple[m.PointCloudFrame, m.DepthFrame] | None:
        """One tick of the camera; None while there is nothing to show yet (no world state, no geometry).

        Renders only if the scene moved since the last render, and puts the render's first frame in
        :attr:`frames` for the snapshots. With ``stream`` it measures a new frame (points and depth, same
        ``seq``) and returns it; without, it measures only a new render's first frame, returns None, and
        costs next to nothing while the scene stays as it was."""
        with self._lock:
            state, replica, epoch = self._state, self._replica, self._epoch
            drawable = (
                state is not None
                and replica is not None
                and not self._unresolved(state, replica, self._replica_requested_at)
            )
        if drawable and state is not None and replica is not None and self._needs_render(state, replica):
            self._prepared = self.camera.prepare(self.camera.render_clean(replica, state))
            self._rendered_state, self._rendered_replica = state, replica
            self._rendered_key, self._frames_of_render = scene_key(state), 0
            self._rendered_epoch = epoch
            self._first_of_render = None
            self.stats.renders += 1
        if self._prepared is None or self._rendered_state is None or self._rendered_epoch != epoch:
            return None
        made = self._measure(stamp) if stream or self._first_of_render is None else None
        with self._lock:
            if epoch != self._epoch:  # a resync came while this frame was measured: it shows the old world
                return None
        if made is not None and self._first_of_render is None:
            self._first_of_render = made[0]
        if self._first_of_render is not None:
            self.frames.put(self._first_of_render)
        return made if stream else None

    def _measure(self, stamp: float) -> tuple[m.PointCloudFrame, m.DepthFrame]:
        """A new frame of the current render, stamped ``stamp``."""
        assert self._prepared is not None and self._rendered_state is not None
        # The noise is drawn from what the frame shows and how many frames of it came before, not from
        # every frame ever measured: the first frame of a scene is the same whenever (and on whichever of
        # several simulated robots) it is taken, so the same seed gives the same experiment.
        rng = np.random.default_rng(
            np.random.SeedSequence([self._noise_seed, self._rendered_key, self._frames_of_render])
        )
        self._frames_of_render += 1
        measurement = self.camera.measure(self._prepared, rng)
        self._seq += 1
        self.stats.frames += 1
        scene_seq = self._rendered_state.scene_seq
        intrinsics = self.camera.intrinsics
        points = m.PointCloudFrame(stamp=stamp, seq=self._seq, scene_seq=scene_seq, points=measurement.points)
        depth = m.DepthFrame(
            stamp=stamp,
            seq=self._seq,
            scene_seq=scene_seq,
            fx=intrinsics.fx,
            fy=intrinsics.fy,
            cx=intrinsics.cx,
            cy=intrinsics.cy,
            depth_mm=measurement.depth_mm,
        )
        return points, depth

    def _needs_render(self, state: m.WorldState, replica: ReplicaScene) -> bool:
        """Whether ``state`` shows another scene than the render: any body moved by 1 µm (the digest's
        rounding), a body came or went, or the scene_seq changed. No coarser tolerance: a render kept
        while the world moved on by less would make what a snapshot shows depend on when the camera
        happened to render (streaming or not), not on the scene."""
        last = self._rendered_state
        if last is None or replica is not self._rendered_replica:
            return True
        if state is last:
            return False
        if state.scene_seq != last.scene_seq or list(state.names) != list(last.names):
            return True
        return scene_key(state) != self._rendered_key

    # -- calibration --------------------------------------------------------------------------------
    def published_transform(self) -> m.Transform:
        """``tf/kinect/robot``: the calibrated (slightly wrong) camera-to-robot transform."""
        return self._transform(self.calibration.published_camera_to_robot)

    def true_transform(self) -> m.Transform:
        """``tf/kinect/robot/truth``: the camera's true pose, for evaluation only."""
        return self._transform(self.calibration.true_camera_to_robot)

    def _transform(self, matrix: np.ndarray) -> m.Transform:
        return m.Transform(
            source_frame="kinect",
            target_frame="robot",
            stated_error_m=self.calibration.translation_error_m,
            stated_error_deg=self.calibration.rotation_error_deg,
            matrix=np.ascontiguousarray(matrix, dtype=np.float64),
        )


def frame_period(rate_hz: float) -> float:
    """Seconds between frames at ``rate_hz``; ValueError for a rate no Kinect could keep."""
    if not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= 120.0):
        raise ValueError("rate_hz must lie in [0.1, 120]")
    return 1.0 / rate_hz
