"""The perception bench: how fast the featurizer is, and how well its box matches the truth.

    python -m graspling.bench.featurize            # prints the JSON (graspling bench perception)

Every catalog object (``services/icub_sim/catalog/objects.yaml``) is placed on the simulated table at
several poses and seen by kinect-sim's Kinect model (``DepthCamera``, full Kinect v1 noise: axial noise,
disparity quantisation, edge and grazing dropouts, projector shadow) from kinect-sim's default
placement, with the *true* camera pose as the calibration (calibration error off: the table measures
the featurizer, not the calibration). Each frame is featurized and its *completed* box (``bbox_kind``
"completed": the visible points completed behind) compared with the object's true axis-aligned box; the
yaw with the true yaw for boxes. How far the thesis' box of the visible points is from the truth is
:mod:`graspling.bench.perception_error`'s table.

Timing: ``featurize_ms_median`` is the time one core spends in :meth:`Featurizer.featurize` on a full
640x480 frame - the calling thread's CPU time (``time.thread_time``), with BLAS/OpenMP limited to one
thread (``threadpoolctl``; the featurizer itself is single-threaded numpy / scipy) - median over every
frame of the table, each featurized ``repeats`` times. The wall time of the same calls is reported as
``featurize_wall_ms_median``: on an idle machine the two agree; on a shared one the wall time also counts
the other tenants' turns on the core.

A bench is not a service: it may import the other services' simulators (kinect-sim's camera, icub-sim's
catalog), which the featurizer service never does.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.shared import messages as m
from graspling.shared.messages.world import ShapeKind

TABLE_TOP_Z = -0.05  # m, icub-sim's table top in the robot frame
TABLE_X = (-0.62, -0.14)  # m, icub-sim's table
TABLE_Y = (-0.35, 0.45)  # m
TABLE_THICKNESS = 0.03  # m
# (x, y, yaw deg): the workspace's corners and centre, yaws that turn boxes well away from the axes.
BENCH_POSES: tuple[tuple[float, float, float], ...] = (
    (-0.35, 0.15, 0.0),
    (-0.28, 0.03, 30.0),
    (-0.44, 0.05, 60.0),
    (-0.28, 0.28, 75.0),
    (-0.43, 0.27, 15.0),
)


@dataclass(frozen=True)
class BenchObject:
    """What the bench needs of a catalog object."""

    name: str
    shape: ShapeKind
    size: tuple[float, float, float]  # m, extents at yaw 0
    vertices: np.ndarray | None = None  # mesh only: (V, 3) m, centred, scaled to size
    triangles: np.ndarray | None = None


def catalog_objects(path: Path | None = None) -> list[BenchObject]:
    """The icub-sim catalog's objects (meshes scaled as icub-sim scales them)."""
    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG, scaled_mesh
    from graspling.shared.catalog import load_catalog

    objects = []
    for spec in load_catalog(path or DEFAULT_CATALOG).values():
        vertices = triangles = None
        if spec.shape == "mesh":
            vertices, triangles = scaled_mesh(spec)
        objects.append(BenchObject(spec.name, spec.shape, spec.size, vertices, triangles))
    return objects


def _quaternion_z(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def scene_geometry(obj: BenchObject) -> m.SceneGeometry:
    """The table and one object as ``world/geometry`` describes them."""
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    table = m.Shape(
        kind="box",
        size=np.array([TABLE_X[1] - TABLE_X[0], TABLE_Y[1] - TABLE_Y[0], TABLE_THICKNESS]),
        local_position=np.zeros(3),
        local_orientation=identity,
    )
    if obj.shape == "mesh":
        assert obj.vertices is not None and obj.triangles is not None
        shape = m.Shape(
            kind="mesh",
            size=np.array(obj.size),
            local_position=np.zeros(3),
            local_orientation=identity,
            vertices=obj.vertices.astype(np.float32),
            triangles=obj.triangles.astype(np.int32),
        )
    else:
        size = np.array(obj.size)
        if obj.shape == "capsule":
            # The catalog gives a capsule's full extent; Shape carries PyBullet's length between the
            # hemisphere centres (as icub-sim builds it), which kinect-sim renders.
            size[2] = max(size[2] - size[0], 1e-3)
        shape = m.Shape(kind=obj.shape, size=size, local_position=np.zeros(3), local_orientation=identity)
    return m.SceneGeometry(scene_seq=1, bodies=[m.BodyGeometry("table", [table]), m.BodyGeometry(obj.name, [shape])])


def _pose(position: np.ndarray, yaw: float) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    matrix[:3, 3] = position
    return matrix


def true_box(obj: BenchObject, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(centre, size) of the object's true axis-aligned box standing at (x, y) turned by ``yaw``."""
    sx, sy, sz = obj.size
    centre = np.array([x, y, TABLE_TOP_Z + sz / 2])
    if obj.shape == "box":
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        return centre, np.array([c * sx + s * sy, s * sx + c * sy, sz])
    if obj.shape == "mesh":
        assert obj.vertices is not None
        turned = obj.vertices @ _pose(np.zeros(3), yaw)[:3, :3].T
        low, high = turned.min(axis=0), turned.max(axis=0)
        return centre + (low + high) / 2, high - low
    return centre, np.array([sx, sy, sz])  # round about z: yaw changes nothing


def yaw_error_deg(estimated: float, true_yaw: float, size: tuple[float, float, float]) -> float:
    """Smallest angle between the estimated and true box yaw, modulo the footprint's symmetry
    (90 deg for a square footprint, 180 deg otherwise), and whichever edge the yaw names."""
    period = np.pi / 2 if abs(size[0] - size[1]) < 1e-6 else np.pi
    # The featurizer's yaw names the longer edge; the truth's yaw names the x edge.
    true_long = true_yaw if size[0] >= size[1] else true_yaw + np.pi / 2
    difference = (estimated - true_long + period / 2) % period - period / 2
    return float(abs(np.degrees(difference)))


def render_object(
    obj: BenchObject, x: float, y: float, yaw_deg: float, seed: int = 7, camera_to_robot: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One Kinect frame of ``obj`` standing on the table at (x, y, yaw) from kinect-sim's default
    placement: (organized points in the kinect frame, the true 4x4 kinect->robot transform)."""
    from graspling.services.kinect_sim.calibration import CameraPlacement
    from graspling.services.kinect_sim.camera import DepthCamera

    camera_to_robot = CameraPlacement().camera_to_robot() if camera_to_robot is None else camera_to_robot
    camera = DepthCamera(camera_to_robot, seed=seed)
    return camera.render(scene_geometry(obj), world_poses(obj, x, y, np.radians(yaw_deg)))[0], camera_to_robot


def world_poses(obj: BenchObject, x: float, y: float, yaw: float) -> dict[str, np.ndarray]:
    """Body name -> 4x4 pose in the robot frame: the table and ``obj`` standing at (x, y) turned by ``yaw``."""
    table = _pose(np.array([sum(TABLE_X) / 2, sum(TABLE_Y) / 2, TABLE_TOP_Z - TABLE_THICKNESS / 2]), 0.0)
    return {"table": table, obj.name: _pose(np.array([x, y, TABLE_TOP_Z + obj.size[2] / 2]), yaw)}


def run_bench(
    poses: tuple[tuple[float, float, float], ...] = BENCH_POSES,
    repeats: int = 3,
    seed: int = 7,
    catalog: Path | None = None,
    calibration_error: tuple[float, float] = (0.0, 0.0),
) -> dict[str, Any]:
    """Featurize every catalog object at every pose; the timing figures and the accuracy table.

    ``calibration_error`` (deg, m): featurize with a calibration off by that much, as kinect-sim
    publishes it (the default, none, measures the featurizer alone)."""
    from graspling.services.kinect_sim.calibration import CameraPlacement, calibrate
    from graspling.services.kinect_sim.camera import DepthCamera

    true_camera_to_robot = CameraPlacement().camera_to_robot()
    camera_to_robot = calibrate(true_camera_to_robot, *calibration_error, seed=seed).published_camera_to_robot
    camera = DepthCamera(true_camera_to_robot, seed=seed)
    featurizer = Featurizer(FeaturizerConfig(bbox_kind="completed"))  # the completion is what is measured
    rows: list[dict[str, Any]] = []
    wall_ms: list[float] = []
    cpu_ms: list[float] = []
    with threadpool_limits(limits=1):
        for obj in catalog_objects(catalog):
            geometry = scene_geometry(obj)
            for x, y, yaw_deg in poses:
                yaw = np.radians(yaw_deg)
                centre, size = true_box(obj, x, y, yaw)
                points, _ = camera.render(geometry, world_poses(obj, x, y, yaw))
                row: dict[str, Any] = {"object": obj.name, "shape": obj.shape, "x": x, "y": y, "yaw_deg": yaw_deg}
                try:
                    for _ in range(repeats):
                        start_wall, start_cpu = time.perf_counter(), time.thread_time()
                        result = featurizer.featurize(points, camera_to_robot)
                        wall_ms.append(1e3 * (time.perf_counter() - start_wall))
                        cpu_ms.append(1e3 * (time.thread_time() - start_cpu))
                except FeaturizerError as error:
                    row.update(error=f"{error.code}: {error.message}")
                    rows.append(row)
                    continue
                size_error = result.box.size - size
                centre_error = result.box.center - centre
                row.update(
                    points=int(len(result.points)),
                    candidates=result.segmentation.candidates,
                    revolution=bool(result.box.revolution),
                    size_error_cm=[round(100 * float(v), 2) for v in size_error],
                    centre_error_cm=[round(100 * float(v), 2) for v in centre_error],
                    max_size_error_cm=round(100 * float(np.abs(size_error).max()), 2),
                    max_centre_error_cm=round(100 * float(np.abs(centre_error).max()), 2),
                    finite=bool(np.isfinite(result.values).all()) and len(result.values) == 127,
                )
                if obj.shape == "box":
                    row["yaw_error_deg"] = round(yaw_error_deg(result.box.yaw, yaw, obj.size), 2)
                rows.append(row)
    scored = [row for row in rows if "error" not in row]
    size_errors = [row["max_size_error_cm"] for row in scored]
    centre_errors = [row["max_centre_error_cm"] for row in scored]
    yaw_errors = [row["yaw_error_deg"] for row in scored if "yaw_error_deg" in row]
    summary = {
        "frames": len(rows),
        "failed": len(rows) - len(scored),
        "max_size_error_cm": max(size_errors, default=None),
        "max_centre_error_cm": max(centre_errors, default=None),
        "mean_size_error_cm": round(float(np.mean(size_errors)), 2) if scored else None,
        "mean_centre_error_cm": round(float(np.mean(centre_errors)), 2) if scored else None,
        "max_yaw_error_deg": max(yaw_errors, default=None),
        "within_1cm": sum(max(size, centre) <= 1.0 for size, centre in zip(size_errors, centre_errors, strict=True)),
    }
    return {
        "figures": {
            "featurize_ms_median": _median(cpu_ms),
            "featurize_ms_p90": _percentile(cpu_ms, 90),
            "featurize_wall_ms_median": _median(wall_ms),
            "featurize_wall_ms_p90": _percentile(wall_ms, 90),
            "featurize_wall_ms_min": round(min(wall_ms), 2) if wall_ms else None,
        },
        "accuracy": {"summary": summary, "rows": rows},
    }


def _median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 2) if values else None


def _percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


def markdown_table(bench: dict[str, Any]) -> str:
    """The accuracy rows as the Markdown table ``docs/featurizer.md`` shows."""
    lines = [
        "| object | shape | x, y (m) | yaw (deg) | points | size error x, y, z (cm) "
        "| centre error x, y, z (cm) | yaw error (deg) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in bench["accuracy"]["rows"]:
        if "error" in row:
            lines.append(
                f"| {row['object']} | {row['shape']} | {row['x']:.2f}, {row['y']:.2f} | {row['yaw_deg']:.0f} "
                f"| - | {row['error']} | | |"
            )
            continue
        size = ", ".join(f"{v:+.2f}" for v in row["size_error_cm"])
        centre = ", ".join(f"{v:+.2f}" for v in row["centre_error_cm"])
        yaw = f"{row['yaw_error_deg']:.1f}" if "yaw_error_deg" in row else "-"
        lines.append(
            f"| {row['object']} | {row['shape']} | {row['x']:.2f}, {row['y']:.2f} | {row['yaw_deg']:.0f} "
            f"| {row['points']} | {size} | {centre} | {yaw} |"
        )
    return "\n".join(lines)


# The objects and poses of the pictures in docs/featurizer.md: a prism and a solid of revolution.
PICTURE_SCENES: tuple[tuple[str, float, float, float], ...] = (
    ("juice_box", -0.35, 0.12, 30.0),
    ("water_bottle", -0.33, 0.18, 0.0),
)


def write_doc_pictures(out_dir: Path) -> list[Path]:
    """The featurizer's pictures of :data:`PICTURE_SCENES` (``featurizer_<object>_*.png``)."""
    from graspling.services.featurizer.pictures import write_pictures

    objects = {obj.name: obj for obj in catalog_objects()}
    featurizer = Featurizer(FeaturizerConfig(bbox_kind="completed"))  # the pictures show the completion
    paths: list[Path] = []
    for name, x, y, yaw_deg in PICTURE_SCENES:
        points, camera_to_robot = render_object(objects[name], x, y, yaw_deg)
        paths += write_pictures(points, camera_to_robot, out_dir, prefix=f"featurizer_{name}", featurizer=featurizer)
    return paths


def add_calibration_error_flag(parser: argparse.ArgumentParser) -> None:
    """``--calibration-error DEG M``: featurize with a calibration off by that rotation and translation."""
    parser.add_argument(
        "--calibration-error",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("DEG", "M"),
        help="featurize with a calibration off by this rotation and translation",
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m graspling.bench.featurize [--markdown] [--pictures DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--markdown", action="store_true", help="print the accuracy table as Markdown")
    parser.add_argument("--pictures", type=Path, help="write the docs' pictures into this folder instead")
    parser.add_argument("--repeats", type=int, default=3, help="featurize each frame this many times")
    add_calibration_error_flag(parser)
    args = parser.parse_args(argv)
    if args.pictures:
        for path in write_doc_pictures(args.pictures):
            print(path)
        return 0
    bench = run_bench(repeats=args.repeats, calibration_error=tuple(args.calibration_error))
    print(markdown_table(bench) if args.markdown else json.dumps(bench, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
