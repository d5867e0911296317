"""The perception bench: how fast the featurizer is, and how well its box matches the truth.

    python -m graspling.services.featurizer.bench            # prints the JSON (graspling bench perception)

Every catalog object (``services/icub_sim/catalog/objects.yaml``) is placed on the simulated table at
several poses and seen by kinect-sim's Kinect model (``DepthCamera``, full Kinect v1 noise: axial noise,
disparity quantisation, edge and grazing dropouts, projector shadow) from kinect-sim's default
placement, with the *true* camera pose as the calibration (calibration error off: the table measures
the featurizer, not the calibration). Each frame is featurized and its box compared with the object's
true axis-aligned box; the yaw with the true yaw for boxes.

Timing: ``featurize_ms`` is the wall time of :meth:`Featurizer.featurize` on a full 640x480 frame, with
BLAS/OpenMP limited to one thread (``threadpoolctl``; the featurizer itself is single-threaded numpy /
scipy), median over every frame of the table, each featurized ``repeats`` times. The CPU time of the
same calls is reported too: on a shared machine it is the steadier number.

A bench is not a service: it may import the other services' simulators (kinect-sim's camera, icub-sim's
catalog), which the featurizer service never does.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.shared import messages as m

TABLE_TOP_Z = -0.05  # m, icub-sim's table top in the robot frame
TABLE_X = (-0.62, -0.14)  # m, icub-sim's table
TABLE_Y = (-0.35, 0.45)  # m
TABLE_THICKNESS = 0.03  # m
# (x, y, yaw deg): the workspace's corners and centre, yaws that turn boxes well away from the axes.
BENCH_POSES: tuple[tuple[float, float, float], ...] = (
    (-0.35, 0.15, 0.0), (-0.28, 0.03, 30.0), (-0.44, 0.05, 60.0), (-0.28, 0.28, 75.0), (-0.43, 0.27, 15.0),
)


@dataclass(frozen=True)
class BenchObject:
    """What the bench needs of a catalog object."""

    name: str
    shape: str  # box | cylinder | sphere | capsule | mesh
    size: tuple[float, float, float]  # m, extents at yaw 0
    vertices: np.ndarray | None = None  # mesh only: (V, 3) m, centred, scaled to size
    triangles: np.ndarray | None = None


def catalog_objects(path: Path | None = None) -> list[BenchObject]:
    """The icub-sim catalog's objects (meshes scaled as icub-sim scales them)."""
    from graspling.services.icub_sim.catalog import load_catalog, scaled_mesh

    objects = []
    for spec in load_catalog(path).values():
        vertices = triangles = None
        if spec.shape == "mesh":
            vertices, triangles = scaled_mesh(spec)
        objects.append(BenchObject(spec.name, spec.shape, tuple(spec.size), vertices, triangles))
    return objects


def _quaternion_z(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def scene_geometry(obj: BenchObject) -> m.SceneGeometry:
    """The table and one object as ``world/geometry`` describes them."""
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    table = m.Shape(kind="box", size=np.array([TABLE_X[1] - TABLE_X[0], TABLE_Y[1] - TABLE_Y[0], TABLE_THICKNESS]),
                    local_position=np.zeros(3), local_orientation=identity)
    if obj.shape == "mesh":
        assert obj.vertices is not None and obj.triangles is not None
        shape = m.Shape(kind="mesh", size=np.array(obj.size), local_position=np.zeros(3),
                        local_orientation=identity, vertices=obj.vertices.astype(np.float32),
                        triangles=obj.triangles.astype(np.int32))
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


def run_bench(poses: tuple[tuple[float, float, float], ...] = BENCH_POSES, repeats: int = 3,
              seed: int = 7, catalog: Path | None = None) -> dict:
    """Featurize every catalog object at every pose; the timing figures and the accuracy table."""
    from graspling.services.kinect_sim.calibration import CameraPlacement
    from graspling.services.kinect_sim.camera import DepthCamera

    camera_to_robot = CameraPlacement().camera_to_robot()
    camera = DepthCamera(camera_to_robot, seed=seed)
    featurizer = Featurizer(FeaturizerConfig())
    rows: list[dict] = []
    wall_ms: list[float] = []
    cpu_ms: list[float] = []
    with threadpool_limits(limits=1):
        for obj in catalog_objects(catalog):
            geometry = scene_geometry(obj)
            table_pose = _pose(np.array([sum(TABLE_X) / 2, sum(TABLE_Y) / 2, TABLE_TOP_Z - TABLE_THICKNESS / 2]), 0.0)
            for x, y, yaw_deg in poses:
                yaw = np.radians(yaw_deg)
                centre, size = true_box(obj, x, y, yaw)
                body_centre = np.array([x, y, TABLE_TOP_Z + obj.size[2] / 2])
                points, _ = camera.render(geometry, {"table": table_pose, obj.name: _pose(body_centre, yaw)})
                row: dict = {"object": obj.name, "shape": obj.shape, "x": x, "y": y, "yaw_deg": yaw_deg}
                try:
                    for _ in range(repeats):
                        start_wall, start_cpu = time.perf_counter(), time.process_time()
                        result = featurizer.featurize(points, camera_to_robot)
                        wall_ms.append(1e3 * (time.perf_counter() - start_wall))
                        cpu_ms.append(1e3 * (time.process_time() - start_cpu))
                except FeaturizerError as error:
                    row.update(error=f"{error.code}: {error.message}")
                    rows.append(row)
                    continue
                size_error = result.box.size - size
                centre_error = result.box.center - centre
                row.update(
                    points=int(len(result.points)), candidates=result.segmentation.candidates,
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
        "frames": len(rows), "failed": len(rows) - len(scored),
        "max_size_error_cm": max(size_errors, default=None),
        "max_centre_error_cm": max(centre_errors, default=None),
        "mean_size_error_cm": round(float(np.mean(size_errors)), 2) if scored else None,
        "mean_centre_error_cm": round(float(np.mean(centre_errors)), 2) if scored else None,
        "max_yaw_error_deg": max(yaw_errors, default=None),
        "within_1cm": sum(max(size, centre) <= 1.0 for size, centre in zip(size_errors, centre_errors, strict=True)),
    }
    return {
        "figures": {
            "featurize_ms_median": round(float(np.median(wall_ms)), 2) if wall_ms else None,
            "featurize_ms_p90": round(float(np.percentile(wall_ms, 90)), 2) if wall_ms else None,
            "featurize_cpu_ms_median": round(float(np.median(cpu_ms)), 2) if cpu_ms else None,
        },
        "accuracy": {"summary": summary, "rows": rows},
    }


def markdown_table(bench: dict) -> str:
    """The accuracy rows as the Markdown table ``docs/featurizer.md`` shows."""
    lines = ["| object | shape | x, y (m) | yaw (deg) | points | size error x, y, z (cm) "
             "| centre error x, y, z (cm) | yaw error (deg) |", "|---|---|---|---|---|---|---|---|"]
    for row in bench["accuracy"]["rows"]:
        if "error" in row:
            lines.append(f"| {row['object']} | {row['shape']} | {row['x']:.2f}, {row['y']:.2f} | {row['yaw_deg']:.0f} "
                         f"| - | {row['error']} | | |")
            continue
        size = ", ".join(f"{v:+.2f}" for v in row["size_error_cm"])
        centre = ", ".join(f"{v:+.2f}" for v in row["centre_error_cm"])
        yaw = f"{row['yaw_error_deg']:.1f}" if "yaw_error_deg" in row else "-"
        lines.append(f"| {row['object']} | {row['shape']} | {row['x']:.2f}, {row['y']:.2f} | {row['yaw_deg']:.0f} "
                     f"| {row['points']} | {size} | {centre} | {yaw} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(json.dumps(run_bench(), indent=1))
