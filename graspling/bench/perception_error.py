"""Perception error: the perceived grasp-surface centre minus the true one, per object and table position.

    python -m graspling.bench.perception_error               # JSON rows
    python -m graspling.bench.perception_error --markdown    # the table in docs/featurizer.md

The coordinator reaches from the perceived box's grasp surface - the right (+y) face's centre for the
side grasp, the top face's for the top grasp (``shared/grasp_surface.py: surface_centre``) - plus
the offsets. This measures how far that reference is from the same face of the object's true box, without
a bus: the catalog object stands on icub-sim's table at the pose, kinect-sim's Kinect model
(``DepthCamera``, full noise) renders it from its default placement, the featurizer fits the box of
``bbox_kind``, and the truth is the object's axis-aligned box from its geometry and pose (meshes: their
vertices turned by the yaw). The calibration is the true one unless ``calibration_error`` asks otherwise,
so the default measures the box rule and the camera, not the calibration (docs/kinect-sim.md has that).

From Python::

    from graspling.bench.perception_error import perception_error, perception_errors

    dx, dy, dz = perception_error("tennis_ball", -0.355, 0.165, 0.0, "side", bbox_kind="visible")  # m
    rows = perception_errors()  # every catalog object x STUDY_POSITIONS x styles x box kinds

Each frame is rendered with the same noise seed, so a call gives the same numbers whatever was called
before it.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from graspling.bench.featurize import (
    BenchObject,
    add_calibration_error_flag,
    catalog_objects,
    scene_geometry,
    true_box,
    world_poses,
)
from graspling.services.featurizer.box import BOX_KINDS
from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
from graspling.shared import workspace
from graspling.shared.grasp_surface import surface_centre
from graspling.shared.messages.features import BoxKind
from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle

# Where the table is measured, (x, y) m in the robot frame, yaw 0 as stage 1 places objects: the two
# stage-1 positions, then three corners of the featurizer's workspace, nearer and farther from the camera
# and off its axis (it looks along +x from y = 0.15), where the hidden part of an object differs.
STUDY_POSITIONS: tuple[tuple[float, float], ...] = (
    *workspace.FIXED_POSITIONS,
    (-0.28, 0.03),
    (-0.44, 0.05),
    (-0.43, 0.27),
)
NOISE_SEED = 7  # the Kinect noise of every frame (as graspling.bench.featurize renders)


@dataclass(frozen=True)
class PerceptionError:
    """One object at one pose, one style and one box: perceived minus true grasp-surface centre."""

    object: str
    shape: str
    x: float  # m, where the object stands (robot frame)
    y: float  # m
    yaw: float  # rad
    style: GraspStyle
    bbox_kind: BoxKind
    error: tuple[float, float, float]  # m, perceived - true surface centre, robot x, y, z
    perceived: tuple[float, float, float]  # m, the perceived box's surface centre
    true: tuple[float, float, float]  # m, the true box's surface centre
    points: int  # the object's points the featurizer kept


@cache
def _catalog(path: Path | None) -> dict[str, BenchObject]:
    return {obj.name: obj for obj in catalog_objects(path)}


def catalog_object(name: str, catalog: Path | None = None) -> BenchObject:
    """A catalog object by name; KeyError naming the known ones."""
    objects = _catalog(catalog)
    if name not in objects:
        raise KeyError(f"no object {name!r} in the catalog; known: {', '.join(objects)}")
    return objects[name]


def render(
    obj: BenchObject, x: float, y: float, yaw: float, calibration_error: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """One Kinect frame of ``obj`` standing at (x, y) turned by ``yaw`` (rad): (organized points in the
    kinect frame, the kinect->robot calibration the featurizer is given)."""
    from graspling.services.kinect_sim.calibration import CameraPlacement, calibrate
    from graspling.services.kinect_sim.camera import DepthCamera

    true_camera_to_robot = CameraPlacement().camera_to_robot()
    published = calibrate(true_camera_to_robot, *calibration_error, seed=NOISE_SEED).published_camera_to_robot
    camera = DepthCamera(true_camera_to_robot, seed=NOISE_SEED)  # a fresh camera: the same noise every call
    points, _ = camera.render(scene_geometry(obj), world_poses(obj, x, y, yaw))
    return points, published


def true_surface_centre(obj: BenchObject, x: float, y: float, yaw: float, style: GraspStyle) -> np.ndarray:
    """The grasp surface's centre (m, robot frame) of the object's true axis-aligned box at the pose."""
    centre, size = true_box(obj, x, y, yaw)
    return surface_centre(centre, size, style)


def measure(
    object_name: str,
    x: float,
    y: float,
    yaw: float,
    styles: Sequence[GraspStyle] = GRASP_STYLES,
    bbox_kinds: Sequence[BoxKind] = BOX_KINDS,
    calibration_error: tuple[float, float] = (0.0, 0.0),
    catalog: Path | None = None,
) -> list[PerceptionError]:
    """Every style and box kind of one object at one pose, from one rendered frame.

    Raises FeaturizerError when the featurizer finds no object in the frame."""
    obj = catalog_object(object_name, catalog)
    points, calibration = render(obj, x, y, yaw, calibration_error)
    rows = []
    for kind in bbox_kinds:
        result = Featurizer(FeaturizerConfig(bbox_kind=kind)).featurize(points, calibration)
        for style in styles:
            perceived = surface_centre(result.box.center, result.box.size, style)
            true = true_surface_centre(obj, x, y, yaw, style)
            rows.append(
                PerceptionError(
                    object=obj.name,
                    shape=obj.shape,
                    x=x,
                    y=y,
                    yaw=yaw,
                    style=style,
                    bbox_kind=kind,
                    error=_triple(perceived - true),
                    perceived=_triple(perceived),
                    true=_triple(true),
                    points=int(len(result.points)),
                )
            )
    return rows


def perception_error(
    object_name: str,
    x: float,
    y: float,
    yaw: float,
    style: GraspStyle,
    bbox_kind: BoxKind = "visible",
    calibration_error: tuple[float, float] = (0.0, 0.0),
    catalog: Path | None = None,
) -> tuple[float, float, float]:
    """(dx, dy, dz) m, robot frame: the perceived grasp-surface centre minus the true one for the catalog
    object ``object_name`` standing at (x, y) m turned by ``yaw`` rad, grasp ``style`` "side" (right
    face) or "top" (top face), the featurizer fitting the ``bbox_kind`` box ("visible": thesis §5.1,
    "completed"). ``calibration_error`` (deg, m) featurizes with a calibration off by that much, as
    kinect-sim publishes it. Raises KeyError for an unknown object, FeaturizerError if nothing is found."""
    (row,) = measure(object_name, x, y, yaw, (style,), (bbox_kind,), calibration_error, catalog)
    return row.error


def perception_errors(
    objects: Sequence[str] | None = None,
    positions: Sequence[tuple[float, float]] = STUDY_POSITIONS,
    yaw: float = 0.0,
    styles: Sequence[GraspStyle] = GRASP_STYLES,
    bbox_kinds: Sequence[BoxKind] = BOX_KINDS,
    calibration_error: tuple[float, float] = (0.0, 0.0),
    catalog: Path | None = None,
) -> list[PerceptionError]:
    """:func:`measure` for every object (default: the whole catalog, in its order) at every position,
    one rendered frame per object and position."""
    names = list(objects) if objects is not None else list(_catalog(catalog))
    rows: list[PerceptionError] = []
    for name in names:
        for x, y in positions:
            rows += measure(name, x, y, yaw, styles, bbox_kinds, calibration_error, catalog)
    return rows


def summary(rows: Sequence[PerceptionError]) -> dict[str, dict[str, Any]]:
    """Per box kind and style: mean and extremes of each axis' error (cm) over the rows."""
    out: dict[str, dict[str, Any]] = {}
    for kind in dict.fromkeys(row.bbox_kind for row in rows):
        for style in dict.fromkeys(row.style for row in rows):
            errors = np.array([row.error for row in rows if row.bbox_kind == kind and row.style == style])
            if not len(errors):
                continue
            out[f"{kind}/{style}"] = {
                "frames": len(errors),
                "mean_cm": _rounded(100 * errors.mean(axis=0)),
                "min_cm": _rounded(100 * errors.min(axis=0)),
                "max_cm": _rounded(100 * errors.max(axis=0)),
            }
    return out


def markdown_table(rows: Sequence[PerceptionError]) -> str:
    """One line per object and position: both styles' errors under every box kind, in cm."""
    kinds = list(dict.fromkeys(row.bbox_kind for row in rows))
    styles = list(dict.fromkeys(row.style for row in rows))
    columns = [(kind, style) for kind in kinds for style in styles]
    titles = [f"{kind}, {style}: dx, dy, dz (cm)" for kind, style in columns]
    header = "| object | shape | x, y (m) | " + " | ".join(titles)
    lines = [header + " |", "|---|---|---|" + "---|" * len(columns)]
    cells: dict[tuple[str, float, float], dict[tuple[str, str], PerceptionError]] = {}
    for row in rows:
        cells.setdefault((row.object, row.x, row.y), {})[(row.bbox_kind, row.style)] = row
    for (name, x, y), by_column in cells.items():
        shape = next(iter(by_column.values())).shape
        values = [
            ", ".join(f"{100 * v:+.1f}" for v in by_column[column].error) if column in by_column else "-"
            for column in columns
        ]
        lines.append(f"| {name} | {shape} | {x:.3f}, {y:.3f} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def object_table(rows: Sequence[PerceptionError]) -> str:
    """One line per object: each box kind's error, mean over the positions with its range, in cm - x for
    both styles (the faces share the box's centre in x), y of the side grasp's right face, z of each
    style's face."""
    kinds = list(dict.fromkeys(row.bbox_kind for row in rows))
    columns = [("side", 0, "dx"), ("side", 1, "side dy"), ("side", 2, "side dz"), ("top", 2, "top dz")]
    titles = [f"{kind}: {title}" for kind in kinds for _style, _axis, title in columns]
    lines = ["| object | shape | " + " | ".join(titles) + " |", "|---|---|" + "---|" * len(titles)]
    for name in dict.fromkeys(row.object for row in rows):
        mine = [row for row in rows if row.object == name]
        cells = []
        for kind in kinds:
            for style, axis, _title in columns:
                values = 100 * np.array(
                    [row.error[axis] for row in mine if row.bbox_kind == kind and row.style == style]
                )
                cells.append(
                    f"{values.mean():+.1f} ({values.min():+.1f} … {values.max():+.1f})" if len(values) else "-"
                )
        lines.append(f"| {name} | {mine[0].shape} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _triple(values: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return (x, y, z)


def _rounded(values: np.ndarray) -> list[float]:
    return [round(float(v), 2) for v in values]


def main(argv: list[str] | None = None) -> int:
    """``python -m graspling.bench.perception_error [--markdown] [--object NAME ...]``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--markdown", action="store_true", help="print the table and summary as Markdown")
    parser.add_argument("--object", action="append", help="only this catalog object (repeatable)")
    add_calibration_error_flag(parser)
    args = parser.parse_args(argv)
    rows = perception_errors(args.object, calibration_error=tuple(args.calibration_error))
    if args.markdown:
        print(object_table(rows))
        print()
        print(markdown_table(rows))
        print()
        print("```json")
        print(json.dumps(summary(rows), indent=1))
        print("```")
    else:
        print(json.dumps({"summary": summary(rows), "rows": [asdict(row) for row in rows]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
