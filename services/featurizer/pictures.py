"""Pictures of what the featurizer sees: analogues of the thesis' Figures 5.1 and 5.2.

    from graspling.services.featurizer.pictures import write_pictures
    write_pictures(points_kinect, kinect_to_robot, Path("out"))   # -> the PNG paths it wrote

For one frame (any object on the table) it writes, in the robot frame:

* ``<prefix>_scene.png`` - the raw cloud around the table with the object's box (Fig. 5.2 c, d);
* ``<prefix>_object.png`` - the segmented object and its box (Fig. 5.1 b, 5.2 e, f);
* ``<prefix>_normals.png`` - the surface normals (Fig. 5.1 c, 5.2 g);
* ``<prefix>_curvature.png`` - maximum curvature, minimum curvature and shape index colourings
  (Fig. 5.1 d, e, f);
* ``<prefix>_histograms.png`` - the five feature histograms and the box values (Fig. 5.2 b).

Matplotlib's object-oriented API with its Agg canvas: no display, no pyplot state, safe in any thread.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from graspling.services.featurizer.features import HISTOGRAM_SPECS, family_values
from graspling.services.featurizer.featurizer import FeatureResult, Featurizer
from graspling.services.featurizer.geometry import transform_points
from graspling.shared.feature_schema import BOX_FEATURES, FEATURE_INDEX, HISTOGRAM_BINS

if TYPE_CHECKING:  # mplot3d is imported by matplotlib itself when a figure asks for projection="3d"
    from mpl_toolkits.mplot3d import Axes3D

DPI = 90
SCENE_POINTS = 12_000  # raw points drawn at most (a full frame would take long to draw and look grey)
_BOX_EDGES = [(0, 1), (0, 2), (1, 3), (2, 3), (4, 5), (4, 6), (5, 7), (6, 7), (0, 4), (1, 5), (2, 6), (3, 7)]


def _axes_3d(figure: Figure, position: int, result: FeatureResult, title: str, margin: float) -> Axes3D:
    axes = figure.add_subplot(position, projection="3d")
    low = result.box.center - result.box.size / 2 - margin
    high = result.box.center + result.box.size / 2 + margin
    span = (high - low).max()
    middle = (low + high) / 2
    axes.set_xlim(middle[0] - span / 2, middle[0] + span / 2)
    axes.set_ylim(middle[1] - span / 2, middle[1] + span / 2)
    axes.set_zlim(middle[2] - span / 2, middle[2] + span / 2)
    axes.set_box_aspect((1, 1, 1))
    # Look from the camera's side of the object, as the Kinect does.
    towards_camera = result.camera_position - result.box.center
    axes.view_init(
        elev=float(np.degrees(np.arctan2(towards_camera[2], np.hypot(*towards_camera[:2])))),
        azim=float(np.degrees(np.arctan2(towards_camera[1], towards_camera[0]))),
    )
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_zlabel("z (m)")
    axes.set_title(title, fontsize=10)
    axes.tick_params(labelsize=7)
    return axes


def _draw_box(axes: Axes3D, result: FeatureResult) -> None:
    corners = result.box.corners()
    for a, b in _BOX_EDGES:
        axes.plot(*zip(corners[a], corners[b], strict=True), color="tab:red", linewidth=1.2)


def _sampled(result: FeatureResult) -> np.ndarray:
    return np.asarray(result.points[result.surface.indices])


def _scene(result: FeatureResult, points_kinect: np.ndarray, kinect_to_robot: np.ndarray, path: Path) -> Path:
    valid = np.isfinite(points_kinect).all(axis=2)
    cloud = transform_points(points_kinect[valid], np.asarray(kinect_to_robot, np.float64))
    near = np.linalg.norm(cloud[:, :2] - result.box.center[:2], axis=1) < 0.3
    cloud = cloud[near]
    if len(cloud) > SCENE_POINTS:
        cloud = cloud[np.random.default_rng(0).choice(len(cloud), SCENE_POINTS, replace=False)]
    figure = Figure(figsize=(6.4, 5.6))
    axes = _axes_3d(figure, 111, result, "raw cloud around the table, robot frame, with the object's box", 0.2)
    axes.scatter(*cloud.T, c=cloud[:, 2], cmap="viridis", s=0.5, depthshade=False)
    _draw_box(axes, result)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def _object(result: FeatureResult, path: Path) -> Path:
    figure = Figure(figsize=(6.4, 5.6))
    box = result.box
    if box.kind == "visible":
        completion = "the visible points' min/max, thesis 5.1"
    else:
        completion = "circle about its axis" if box.revolution else "prism: top face gives the footprint"
    axes = _axes_3d(
        figure,
        111,
        result,
        f"segmented object, {len(result.points)} points, "
        f"{result.segmentation.candidates} candidate(s)\nbox {np.round(box.size * 100, 1)} cm, "
        f"yaw {np.degrees(box.yaw):.0f} deg ({completion})",
        0.02,
    )
    axes.scatter(*result.points.T, c="tab:blue", s=1.0, depthshade=False)
    if box.revolution and box.axis_xy is not None:
        bottom, top = box.center[2] - box.size[2] / 2, box.center[2] + box.size[2] / 2
        axes.plot([box.axis_xy[0]] * 2, [box.axis_xy[1]] * 2, [bottom, top], color="tab:green", linewidth=1.0)
    _draw_box(axes, result)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def _normals(result: FeatureResult, path: Path) -> Path:
    figure = Figure(figsize=(6.4, 5.6))
    axes = _axes_3d(figure, 111, result, "surface normals (outward, towards the camera)", 0.02)
    sampled, normals = _sampled(result), result.surface.normals
    step = max(len(sampled) // 500, 1)
    axes.scatter(*sampled.T, c="0.6", s=0.8, depthshade=False)
    axes.quiver(*sampled[::step].T, *normals[::step].T, length=0.012, color="tab:blue", linewidth=0.6)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def _curvature(result: FeatureResult, path: Path) -> Path:
    figure = Figure(figsize=(15.0, 5.2))
    sampled = _sampled(result)
    panels = [
        ("maximum curvature k2 (1/m)", result.surface.k2, "coolwarm", (-60.0, 60.0)),
        ("minimum curvature k1 (1/m)", result.surface.k1, "coolwarm", (-60.0, 60.0)),
        ("shape index", result.surface.shape_index, "jet", (-1.0, 1.0)),
    ]
    for position, (title, values, cmap, limits) in zip((131, 132, 133), panels, strict=True):
        axes = _axes_3d(figure, position, result, title, 0.02)
        drawn = axes.scatter(*sampled.T, c=values, cmap=cmap, vmin=limits[0], vmax=limits[1], s=2.0, depthshade=False)
        figure.colorbar(drawn, ax=axes, shrink=0.6, pad=0.1)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def _histograms(result: FeatureResult, path: Path) -> Path:
    figure = Figure(figsize=(13.0, 7.0))
    grid = figure.subplots(2, 3)
    values = family_values(result.surface)
    units = {"azimuth": "deg", "zenith": "deg", "shape_index": "", "k1": "1/m", "k2": "1/m"}
    for axes, family in zip(grid.ravel(), HISTOGRAM_SPECS, strict=False):
        spec = HISTOGRAM_SPECS[family]
        start = FEATURE_INDEX[f"{family}_hist_00"]
        fractions = result.values[start : start + HISTOGRAM_BINS]
        edges = spec.edges()
        low, high, mean, std = result.values[start + HISTOGRAM_BINS : start + HISTOGRAM_BINS + 4]
        if units[family] == "deg":
            edges, low, high, mean, std = np.degrees(edges), *np.degrees([low, high, mean, std])
        axes.bar(edges[:-1], fractions, width=np.diff(edges), align="edge", color="tab:blue", edgecolor="white")
        axes.set_title(f"{family} ({len(values[family])} samples)", fontsize=10)
        axes.set_xlabel(units[family] or "index")
        axes.set_ylabel("fraction")
        axes.text(
            0.02,
            0.97,
            f"min {low:.3g}\nmax {high:.3g}\nmean {mean:.3g}\nstd {std:.3g}",
            transform=axes.transAxes,
            va="top",
            fontsize=8,
            family="monospace",
        )
    box_axes = grid.ravel()[-1]
    box_axes.axis("off")
    named = result.as_dict()
    lines = [f"{name:14s} {named[name]:+.4f}" for name in BOX_FEATURES]
    box_axes.text(
        0.0,
        0.95,
        "box (m, rad)\n\n" + "\n".join(lines),
        va="top",
        fontsize=10,
        family="monospace",
        transform=box_axes.transAxes,
    )
    figure.suptitle("the 127 features: five histograms of 20 bins (+ min, max, mean, std) and the box")
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def write_pictures(
    points_kinect: np.ndarray,
    kinect_to_robot: np.ndarray,
    out_dir: Path,
    prefix: str = "featurizer",
    featurizer: Featurizer | None = None,
) -> list[Path]:
    """Featurize the frame and write the five pictures into ``out_dir`` (created if needed); returns
    their paths. Raises :class:`FeaturizerError` like :meth:`Featurizer.featurize` when the frame
    shows no table or no object."""
    result = (featurizer or Featurizer()).featurize(points_kinect, kinect_to_robot)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        _scene(result, points_kinect, kinect_to_robot, out_dir / f"{prefix}_scene.png"),
        _object(result, out_dir / f"{prefix}_object.png"),
        _normals(result, out_dir / f"{prefix}_normals.png"),
        _curvature(result, out_dir / f"{prefix}_curvature.png"),
        _histograms(result, out_dir / f"{prefix}_histograms.png"),
    ]
