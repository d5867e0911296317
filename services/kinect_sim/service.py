"""kinect-sim on the bus: a simulated Kinect v1 watching the table of ``world/state``.

    graspling run kinect-sim                      # with the router of `graspling up` on localhost
    python -m graspling.services.kinect_sim.service --connect tcp/127.0.0.1:7447 --seed 3

Publishes ``kinect/points`` and ``kinect/depth`` at 30 Hz (wall clock) while anyone subscribes to either;
answers ``kinect/snapshot`` (the first frame of the scene as the frame clock's next tick finds it: the
same whether or not anyone streams or other callers ask), ``tf/kinect/robot`` and the sim-only
``tf/kinect/robot/truth``. Reads ``world/state`` and fetches
``world/geometry`` whenever the world names bodies the replica lacks. The logic lives in
:mod:`.sensor`; this module only wires it to the bus.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from graspling.services.kinect_sim.calibration import CameraPlacement
from graspling.services.kinect_sim.camera import Intrinsics
from graspling.services.kinect_sim.frames import StoreClosed, snapshot_request_problem
from graspling.services.kinect_sim.geometry import ShapeError
from graspling.services.kinect_sim.noise import NoiseConfig
from graspling.services.kinect_sim.scene_follower import FollowerConfig, Verdict
from graspling.services.kinect_sim.sensor import BadWorldState, KinectSim, frame_period
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.clients import WorldClient
from graspling.shared.config import section, setting
from graspling.shared.errors import BAD_REQUEST, NOT_READY, TIMEOUT, CallFailed, RpcError
from graspling.shared.runner import ServiceConfig, run_service

log = logging.getLogger("graspling.kinect_sim")

SERVICE = "kinect-sim"
STATS_EVERY_S = 30.0  # s between the log lines that report frame and render counts
MAX_CATCH_UP_S = 0.5  # s; frames this far behind schedule are made up back to back, beyond it skipped
# The frame clock runs 100 ppm fast (a real sensor's crystal is off by tens of ppm either way): a rate
# measured from exactly periodic stamps then never comes out a rounding error below the declared 30 Hz.
FRAME_CLOCK_MARGIN = 1e-4


@dataclass
class Config(ServiceConfig):
    """kinect-sim's settings: the camera (placement, intrinsics, error model) and its pacing."""

    seed: int = setting(0, "seeds the calibration error and the depth noise")
    rate_hz: float = setting(30.0, "frames per second, paced by the wall clock (a Kinect v1 runs at 30)")
    placement: CameraPlacement = section(
        CameraPlacement,
        flags={
            "eye": "m, robot frame: the camera's centre",
            "target": "m, robot frame: looked at",
            "up": "robot-frame up in image",
        },
        names={"eye": "camera_eye", "target": "camera_target", "up": "camera_up"},
    )
    intrinsics: Intrinsics = section(
        Intrinsics,
        flags={
            "fx": "px, focal length (the ROS openni driver's value for a Kinect v1)",
            "fy": "px",
            "cx": "px, principal point",
            "cy": "px",
        },
    )
    rotation_error_deg: float = setting(1.5, "deg, size of the published calibration's rotation error")
    translation_error_m: float = setting(0.01, "m, size of the published calibration's translation error")
    noise: bool = setting(True, "False: exact depth, no missing returns (for debugging, not for experiments)")
    depth_noise: NoiseConfig = section(
        NoiseConfig,
        flags={
            "axial_sigma_at_1m": "m, depth noise std at 1 m; grows with depth squared",
            "min_range": "m, nearer surfaces give no return",
            "max_range": "m, farther surfaces give no return",
            "edge_dropout": "probability of a missing return on a depth edge",
            "speckle_dropout": "probability of a missing return anywhere",
        },
    )
    geometry_retry_s: float = setting(1.0, "s between world/geometry attempts while it fails")
    resync_after_s: float = setting(
        1.0, "s of world states all out of line with the scene_seq followed before following theirs"
    )


def build_sensor(config: Config) -> KinectSim:
    """The sensor logic a config describes; ValueError for a config that makes no sense."""
    for name in ("eye", "target", "up"):
        vector = getattr(config.placement, name)
        if len(vector) != 3:
            raise ValueError(f"camera_{name} needs three numbers (x, y, z), got {list(vector)}")
    noise = config.depth_noise if config.noise else NoiseConfig.exact()
    if not (math.isfinite(config.resync_after_s) and 0.0 < config.resync_after_s <= 60.0):
        raise ValueError(f"resync_after_s must lie in (0, 60] s, got {config.resync_after_s}")
    return KinectSim(
        config.placement,
        config.intrinsics,
        noise,
        config.rotation_error_deg,
        config.translation_error_m,
        config.seed,
        FollowerConfig(resync_after_s=config.resync_after_s),
    )


def serve(config: Config, bus: Bus, stopping: threading.Event) -> None:
    """Run the camera until ``stopping`` is set."""
    sim = build_sensor(config)
    sim.camera.warm_up()  # before anything is declared: the liveliness token then means "at rate"
    period = frame_period(config.rate_hz) / (1.0 + FRAME_CLOCK_MARGIN)
    points_out = bus.publisher(keys.KINECT_POINTS)
    depth_out = bus.publisher(keys.KINECT_DEPTH)

    def streaming() -> bool:
        """Whether anyone subscribes to either stream (then each tick measures a frame)."""
        return bool(points_out.has_subscribers() or depth_out.has_subscribers())

    def on_world_state(state: m.WorldState) -> None:
        try:
            verdict = sim.on_world_state(state)
        except BadWorldState as error:
            rejected = sim.stats.rejected_states
            if rejected in (1, 10, 100) or rejected % 1000 == 0:
                log.warning("ignoring a bad world/state (%d so far): %s", rejected, error)
            return
        _log_verdict(sim, verdict, state)

    def snapshot(request: m.SnapshotRequest) -> m.PointCloudFrame:
        problem = snapshot_request_problem(request.min_scene_seq, request.timeout_s)
        if problem is not None:
            raise RpcError(BAD_REQUEST, *problem)
        # while the world's states are all out of line, the newest frame may show a world that is gone
        # (a restarted simulator): wait for the resync or the next state in line first
        began = time.monotonic()
        sim.wait_scene_settled(request.timeout_s)
        remaining_s = max(0.0, request.timeout_s - (time.monotonic() - began))
        # the newest frame may be old (the arm has moved since): wait for the next tick to look again
        after = sim.frames.puts()
        try:
            frame = sim.frames.wait_for(request.min_scene_seq, remaining_s, after)
        except StoreClosed:
            raise RpcError(NOT_READY, "kinect-sim is stopping") from None
        if frame is None:
            newest = sim.frames.newest()
            shown = "no frame yet" if newest is None else f"the newest frame shows scene {newest.scene_seq}"
            raise RpcError(
                TIMEOUT,
                f"no frame of scene >= {request.min_scene_seq} within {request.timeout_s:g} s ({shown})",
                "min_scene_seq",
            )
        return frame

    bus.subscribe(keys.WORLD_STATE, on_world_state)
    bus.serve(keys.KINECT_SNAPSHOT, snapshot)
    bus.serve(keys.KINECT_TF, lambda _request: sim.published_transform())
    bus.serve(keys.KINECT_TF_TRUTH, lambda _request: sim.true_transform())
    fetcher = threading.Thread(
        target=_fetch_geometry, args=(sim, bus, stopping, config.geometry_retry_s), name="kinect-geometry", daemon=True
    )
    fetcher.start()
    calibration = sim.calibration
    log.info(
        "camera at %s looking at %s; calibration off by %.2f deg and %.3f m (seed %d)",
        list(config.placement.eye),
        list(config.placement.target),
        calibration.rotation_error_deg,
        calibration.translation_error_m,
        config.seed,
    )
    try:
        _frame_loop(sim, points_out.put, depth_out.put, streaming, period, stopping)
    finally:
        sim.frames.close()
        fetcher.join(timeout=1.0)


def _log_verdict(sim: KinectSim, verdict: Verdict, state: m.WorldState) -> None:
    """A resync at warning, always; states ignored as out of line at warning, now and then."""
    stats = sim.stats
    if verdict is Verdict.RESYNC:
        old, new = sim.last_resync or (None, state.scene_seq)
        log.warning(
            "world/state: scene_seq %s followed, but only %d came for %.1f s: following it now (resync %d)",
            old,
            new,
            sim.follower_config.resync_after_s,
            stats.resyncs,
        )
    elif verdict is Verdict.IGNORE and (stats.ignored_states in (1, 10, 100) or stats.ignored_states % 1000 == 0):
        log.warning(
            "world/state of scene %d ignored: out of line with scene %s followed (%d ignored so far)",
            state.scene_seq,
            sim.scene_seq_followed,
            stats.ignored_states,
        )


def _frame_loop(
    sim: KinectSim,
    put_points: Callable[[m.PointCloudFrame], None],
    put_depth: Callable[[m.DepthFrame], None],
    streaming: Callable[[], bool],
    period: float,
    stopping: threading.Event,
) -> None:
    """One frame per tick of a 30 Hz frame clock, stamped with its tick's wall-clock time (a sensor
    stamps the capture, not the moment the host got round to it). A frame that comes late (the machine
    was busy) is made up by the next ones following at once, so the rate holds on average; after a stall
    longer than ``MAX_CATCH_UP_S`` the clock restarts instead (those ticks are skipped, never numbered,
    so no frame goes missing from the ``seq`` count). A tick with nobody ``streaming`` measures a frame
    only for a snapshot waiting on a scene not measured yet, and a tick with no taker at all does
    nothing: rendering and measuring 30 frames a second for nobody cost a third of a core."""
    wall_minus_monotonic = time.time() - time.monotonic()
    next_due = time.monotonic()
    next_report = next_due + STATS_EVERY_S
    stalls = 0
    while not stopping.is_set():
        now = time.monotonic()
        if now < next_due:
            stopping.wait(next_due - now)
            continue
        stream = streaming()
        frame = None
        if stream or sim.frames.waiting():
            frame = sim.next_frame(next_due + wall_minus_monotonic, stream)
        if frame is not None:
            put_points(frame[0])
            put_depth(frame[1])
        next_due += period
        if time.monotonic() > next_due + MAX_CATCH_UP_S:
            stalls += 1
            next_due = time.monotonic()
        if now > next_report:
            stats = sim.stats
            log.info(
                "%d frames, %d renders, %d stalls, %d world states (%d refused, %d ignored, %d resyncs), %d geometries",
                stats.frames,
                stats.renders,
                stalls,
                stats.states,
                stats.rejected_states,
                stats.ignored_states,
                stats.resyncs,
                stats.geometries,
            )
            next_report = now + STATS_EVERY_S


def _fetch_geometry(sim: KinectSim, bus: Bus, stopping: threading.Event, retry_s: float) -> None:
    """Fetch ``world/geometry`` whenever the sensor wants it, off the frame loop's thread."""
    world = WorldClient(bus)
    while not stopping.is_set():
        if not sim.geometry_wanted():
            stopping.wait(0.05)
            continue
        try:
            geometry = world.geometry()
            sim.on_geometry(geometry)
            log.info(
                "replica rebuilt from world/geometry of scene %d: %d bodies", geometry.scene_seq, len(geometry.bodies)
            )
        except (RpcError, CallFailed, ShapeError) as error:
            log.warning("world/geometry failed (%s); retrying in %.1f s", error, retry_s)
            sim.geometry_failed()
            stopping.wait(retry_s)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling run kinect-sim``."""
    return run_service(SERVICE, Config, serve, argv, description=__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
