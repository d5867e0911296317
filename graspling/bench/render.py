"""How long kinect-sim takes to make a frame, on one core.

    python -m graspling.bench.render     # prints the figures as JSON
    graspling bench perception --json    # this and the featurizer's figures

The scene is the experiment's: the table, an object on it, and an iCub-sized arm of capsules and boxes
(torso, upper arm, forearm, palm, 15 finger segments) reaching into the workspace, seen from the default
camera placement. Every timed frame moves the arm a little, so every frame is a full render (the worst
case: in a still scene the service only re-noises). One frame = transform + rasterize + the noise model +
the point cloud and millimetre image; publishing is not included.

The measurement runs in a child process pinned to one CPU with one thread for numpy, BLAS, OpenMP and
numba (``OMP_NUM_THREADS=1`` etc. and ``sched_setaffinity``), so the figure is one core's, whatever the
machine. ``render_ms_median`` is wall-clock; ``render_cpu_ms_median`` is the same frames' thread CPU time,
which stays honest when other work shares the core, and ``render_ms_min`` the fastest frame, the best
guess of the core's own speed on a crowded machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # imported where they are used: the parent process only starts the child
    from graspling.shared import messages as m
    from graspling.shared.messages.world import ShapeKind

Vector3 = tuple[float, float, float]

SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
FRAMES = 60  # timed frames per figure
WARMUP_FRAMES = 5  # untimed frames first (numba compiles or loads its cache on the first)


def run_bench() -> dict[str, Any]:
    """The figures, measured in a single-threaded child pinned to one CPU: {"figures": {...},
    "scene": {...}}."""
    env = {**os.environ, **SINGLE_THREAD_ENV}
    result = subprocess.run(
        [sys.executable, "-m", "graspling.bench.render", "--child"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    if result.returncode != 0:
        raise RuntimeError(f"the kinect-sim bench failed: {result.stderr.strip()[-2000:]}")
    figures: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
    return figures


def bench_scene(arm_phase: float = 0.0) -> tuple[m.SceneGeometry, m.WorldState]:
    """(geometry, world state) of the bench: table, object and a reaching arm, robot frame."""
    from graspling.services.kinect_sim.geometry import axis_angle_matrix
    from graspling.shared import messages as m

    def shape(kind: ShapeKind, size: Vector3, position: Vector3 = (0.0, 0.0, 0.0)) -> m.Shape:
        return m.Shape(
            kind=kind,
            size=np.asarray(size, float),
            local_position=np.asarray(position, float),
            local_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
        )

    bodies: dict[str, tuple[list[m.Shape], Vector3]] = {
        "table": ([shape("box", (0.6, 1.0, 0.05))], (-0.55, 0.15, -0.125)),
        "object": ([shape("cylinder", (0.065, 0.065, 0.18))], (-0.35, 0.12, -0.01)),
        "torso": ([shape("box", (0.12, 0.25, 0.30))], (0.0, 0.0, 0.15)),
        "head": ([shape("sphere", (0.14, 0.14, 0.14))], (0.0, 0.0, 0.40)),
        "left_upper_arm": ([shape("capsule", (0.06, 0.06, 0.15))], (0.0, -0.18, 0.15)),
        "left_forearm": ([shape("capsule", (0.05, 0.05, 0.14))], (-0.05, -0.20, 0.0)),
    }
    # The right arm reaches forward and down towards the object; the phase sweeps it a few centimetres.
    sweep = 0.03 * np.sin(arm_phase)
    chain: list[tuple[str, ShapeKind, Vector3, Vector3]] = [
        ("right_upper_arm", "capsule", (0.06, 0.06, 0.15), (-0.05, 0.18, 0.12)),
        ("right_forearm", "capsule", (0.05, 0.05, 0.14), (-0.18, 0.17 + sweep, 0.02)),
        ("right_palm", "box", (0.08, 0.06, 0.02), (-0.27, 0.15 + sweep, -0.02)),
    ]
    for name, kind, size, position in chain:
        bodies[name] = ([shape(kind, size)], position)
    for finger in range(5):
        for segment in range(3):
            bodies[f"right_finger_{finger}_{segment}"] = (
                [shape("capsule", (0.014, 0.014, 0.02))],
                (-0.31 - 0.022 * segment, 0.13 + 0.012 * finger + sweep, -0.02),
            )
    tilt = axis_angle_matrix(np.array([0.0, 1.0, 0.0]), np.pi / 2)  # capsules along the reach (x)
    tilt_quaternion = _quaternion(tilt)
    names = list(bodies)
    orientations = np.array([tilt_quaternion if ("arm" in n or "finger" in n) else [0.0, 0.0, 0.0, 1.0] for n in names])
    geometry = m.SceneGeometry(scene_seq=1, bodies=[m.BodyGeometry(name=n, shapes=bodies[n][0]) for n in names])
    state = m.WorldState(
        stamp=0.0,
        seq=1,
        scene_seq=1,
        names=names,
        positions=np.array([bodies[n][1] for n in names], float),
        orientations=orientations,
    )
    return geometry, state


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    w = np.sqrt(max(1.0 + np.trace(rotation), 1e-12)) / 2.0
    return np.array(
        [
            (rotation[2, 1] - rotation[1, 2]) / (4 * w),
            (rotation[0, 2] - rotation[2, 0]) / (4 * w),
            (rotation[1, 0] - rotation[0, 1]) / (4 * w),
            w,
        ]
    )


def _measure() -> dict[str, Any]:
    from graspling.services.kinect_sim.calibration import CameraPlacement
    from graspling.services.kinect_sim.camera import DepthCamera
    from graspling.services.kinect_sim.replica import ReplicaScene

    camera = DepthCamera(CameraPlacement().camera_to_robot(), seed=0)
    geometry, _ = bench_scene()
    replica = ReplicaScene(geometry)
    states = [bench_scene(arm_phase=0.2 * k)[1] for k in range(WARMUP_FRAMES + FRAMES)]
    full_wall, full_cpu, raster_wall, renoise_wall, renoise_cpu = [], [], [], [], []
    prepared = None
    for index, state in enumerate(states):
        wall, cpu = time.perf_counter(), time.thread_time()
        clean = camera.render_clean(replica, state)
        raster_done = time.perf_counter()
        prepared = camera.prepare(clean)
        camera.measure(prepared)
        if index >= WARMUP_FRAMES:
            full_wall.append(time.perf_counter() - wall)
            full_cpu.append(time.thread_time() - cpu)
            raster_wall.append(raster_done - wall)
    assert prepared is not None  # the loop above ran: there are WARMUP_FRAMES + FRAMES states
    for _ in range(FRAMES):
        wall, cpu = time.perf_counter(), time.thread_time()
        camera.measure(prepared)
        renoise_wall.append(time.perf_counter() - wall)
        renoise_cpu.append(time.thread_time() - cpu)

    def median_ms(samples: list[float]) -> float:
        return round(float(np.median(samples)) * 1e3, 2)

    return {
        "figures": {
            "render_ms_median": median_ms(full_wall),
            "render_cpu_ms_median": median_ms(full_cpu),
            "render_ms_p90": round(float(np.quantile(full_wall, 0.9)) * 1e3, 2),
            "render_ms_min": round(float(np.min(full_wall)) * 1e3, 2),  # the core's own speed, when shared
            "raster_ms_median": median_ms(raster_wall),
            "renoise_ms_median": median_ms(renoise_wall),
            "renoise_cpu_ms_median": median_ms(renoise_cpu),
        },
        "scene": {"triangles": int(len(replica.triangles)), "bodies": len(replica.body_names), "frames": FRAMES},
    }


def _child() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    print(json.dumps(_measure()))


if __name__ == "__main__":
    if "--child" in sys.argv:
        _child()
    else:
        print(json.dumps(run_bench(), indent=2))
