"""``graspling fidelity``'s measurement: the lab measured, before anyone compares two-stage and control.

Four measurements, each on grids that are parameters (:class:`FidelityConfig`):

1. **Workspace.** Over the whole table on a grid of ``cell_m`` cells, a representative object (the soup
   can by default: 6.6 cm across, 10 cm tall, the middle of the catalog) at each cell centre, both
   styles at its good offsets. First the kinematic map: the controller's model plans the reach and a
   10 cm lift (no physics). Then, where the model allows a style, the physical trial: place, reach,
   grasp, lift, truth. Each cell and style ends in one of ``lab.OUTCOMES``.
2. **Success regions.** Each training object at the two stage-1 positions and ``extra_positions`` more
   (chosen from the cells where both styles held, spread away from the stage-1 positions), each style:
   per-axis scans around the object's good offset (the other axes at the good offset).
3. **Perception.** At the same positions: perceived minus true grasp-surface centre.
4. **The needed correction and the body's errors.** How the success region's centre moves away from
   the stage-1 positions, and the palm error the joint offsets cause at the workspace's reach goals.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspling.fidelity import figures as fig
from graspling.fidelity.config import FidelityConfig
from graspling.fidelity.lab import (
    OUTCOMES,
    CellCheck,
    Lab,
    PerceptionJob,
    TrialJob,
)
from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.world import WorldConfig
from graspling.shared import workspace
from graspling.shared.catalog import ObjectSpec, load_catalog
from graspling.shared.vocabulary import GRASP_STYLES
from graspling.tools.reliability import good_offset

AXES = ("x", "y", "z")  # robot frame, as the coordinator adds offsets


def table_grid(cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres (m) along x (far to near) and y covering the table of ``WorldConfig``."""
    table = WorldConfig()
    columns_x = int(math.floor((table.table_near_x - table.table_far_x) / cell_m + 1e-9))
    columns_y = int(math.floor((table.table_y[1] - table.table_y[0]) / cell_m + 1e-9))
    xs = table.table_far_x + cell_m * (np.arange(columns_x) + 0.5)
    ys = table.table_y[0] + cell_m * (np.arange(columns_y) + 0.5)
    return np.round(xs, 5), np.round(ys, 5)


def position_label(position: Sequence[float]) -> str:
    """A position as the figures name it: ``"x,y"`` in m."""
    return f"{position[0]:.3f},{position[1]:.3f}"


Progress = Callable[[str, int], Callable[[int], object]]  # (phase, total) -> advance(n)


def _no_progress(_phase: str, _total: int) -> Callable[[int], object]:
    return lambda _n: None


@dataclass
class Measurement:
    """Everything one run measured, and how long each part took."""

    config: FidelityConfig
    cells: list[dict[str, Any]] = field(default_factory=list)
    positions: list[tuple[float, float]] = field(default_factory=list)
    positions_from: str = ""  # how the extra positions were chosen
    scans: list[dict[str, Any]] = field(default_factory=list)
    perception: list[dict[str, Any]] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per phase
    cpu_seconds: dict[str, float] = field(default_factory=dict)  # the robots' CPU time per phase
    trials: int = 0


@contextmanager
def _timed(measurement: Measurement, phase: str) -> Iterator[None]:
    started = time.monotonic()
    yield
    measurement.seconds[phase] = round(time.monotonic() - started, 1)


def measure(config: FidelityConfig, progress: Progress = _no_progress) -> Measurement:
    """Run the whole measurement on ``config.sims`` robots."""
    catalog_path = Path(config.catalog) if config.catalog else None
    catalog = load_catalog(catalog_path or DEFAULT_CATALOG)
    names = list(config.objects) if config.objects else [s.name for s in catalog.values() if s.set == "training"]
    for name in [config.object, *names] if config.workspace else names:
        if name not in catalog:
            raise ValueError(f"no object {name!r} in the catalog")
    if not config.workspace and config.positions is None:
        raise ValueError("without the workspace map the extra positions must be given (positions)")
    measurement = Measurement(config)
    started = time.monotonic()
    with Lab(config.sims, config.seed, config.rose_m, catalog_path) as lab:
        with _timed(measurement, "workspace"):
            measurement.cells = _workspace(lab, config, progress) if config.workspace else []
        measurement.positions, measurement.positions_from = _positions(measurement.cells, config)
        with _timed(measurement, "success_regions"):
            measurement.scans = _scans(lab, config, catalog, names, measurement.positions, progress)
        with _timed(measurement, "perception"):
            jobs = [PerceptionJob(name, x, y) for name in names for x, y in measurement.positions]
            results = lab.run(jobs, progress("perception", len(jobs)))
            measurement.perception = [
                {"object": job.object, "position": [job.x, job.y], **result}
                for job, result in zip(jobs, results, strict=True)
            ]
    measurement.seconds["total"] = round(time.monotonic() - started, 1)
    measurement.cpu_seconds = {
        "workspace": round(
            sum(
                c["kinematic_cpu_s"] + sum(c["physical"][s].get("cpu_s", 0.0) for s in GRASP_STYLES)
                for c in measurement.cells
            ),
            1,
        ),
        "success_regions": round(sum(row["cpu_s"] for row in _unique_scan_jobs(measurement.scans)), 1),
        "perception": round(sum(row.get("cpu_s", 0.0) for row in measurement.perception), 1),
    }
    measurement.cpu_seconds["total"] = round(sum(measurement.cpu_seconds.values()), 1)
    measurement.trials = sum(
        1 for cell in measurement.cells for style in GRASP_STYLES if cell["physical"][style].get("measured") == "trial"
    ) + len(_unique_scan_jobs(measurement.scans))
    return measurement


def _workspace(lab: Lab, config: FidelityConfig, progress: Progress) -> list[dict[str, Any]]:
    spec = load_catalog(DEFAULT_CATALOG)[config.object]
    offsets = tuple((style, good_offset(config.object, style, spec.size[2])) for style in GRASP_STYLES)
    xs, ys = table_grid(config.cell_m)
    checks = [CellCheck(config.object, float(x), float(y), offsets, config.lift_m) for x in xs for y in ys]
    kinematic = lab.run(checks, progress("workspace: kinematics", len(checks)))
    cells: list[dict[str, Any]] = []
    trials: list[tuple[int, TrialJob]] = []
    for check, result in zip(checks, kinematic, strict=True):
        cell: dict[str, Any] = {
            "x": check.x,
            "y": check.y,
            "fits": result["fits"],
            "kinematic_cpu_s": result["cpu_s"],
            "kinematic": {style: result[style] for style in GRASP_STYLES},
            "physical": {},
        }
        for style, offset in offsets:
            outcome = result[style]["outcome"]
            if outcome != "ok":
                cell["physical"][style] = {"outcome": outcome, "measured": "kinematic"}
            elif not result["fits"]:
                cell["physical"][style] = {"outcome": "off_table", "measured": "kinematic"}
            else:
                calibrated = config.workspace_body == "calibrated"
                trials.append((len(cells), TrialJob(config.object, style, check.x, check.y, offset, calibrated)))
        cells.append(cell)
    outcomes = lab.run([job for _, job in trials], progress("workspace: trials", len(trials)))
    for (index, job), outcome in zip(trials, outcomes, strict=True):
        cells[index]["physical"][job.style] = {**outcome, "measured": "trial"}
    return cells


def _positions(cells: list[dict[str, Any]], config: FidelityConfig) -> tuple[list[tuple[float, float]], str]:
    fixed = [(float(p[0]), float(p[1])) for p in workspace.FIXED_POSITIONS]
    if config.positions is not None:
        return [*fixed, *config.positions], "given"
    held = [
        (cell["x"], cell["y"])
        for cell in cells
        if all(cell["physical"][style]["outcome"] == "held" for style in GRASP_STYLES)
    ]
    chosen = fig.farthest_points(held, fixed, config.extra_positions)
    how = "the held cells farthest from the stage-1 positions"
    if len(chosen) < config.extra_positions:
        # too few cells held by both styles: the corners of the experiment's band of random poses
        corners = [(x, y) for x in workspace.RANDOM_X_M for y in workspace.RANDOM_Y_M]
        chosen += fig.farthest_points(corners, [*fixed, *chosen], config.extra_positions - len(chosen))
        how = f"{how} ({len(held)} held), then corners of the experiment's band of random poses"
    return [*fixed, *[(float(x), float(y)) for x, y in chosen]], how


def _scans(
    lab: Lab,
    config: FidelityConfig,
    catalog: dict[str, ObjectSpec],
    names: list[str],
    positions: list[tuple[float, float]],
    progress: Progress,
) -> list[dict[str, Any]]:
    deltas = config.scan_deltas()
    rows: list[dict[str, Any]] = []
    unique: dict[tuple[str, str, tuple[float, float], tuple[float, float, float]], int] = {}
    jobs: list[TrialJob] = []
    for name in names:
        for style in GRASP_STYLES:
            good = np.array(good_offset(name, style, catalog[name].size[2]))
            for position in positions:
                for axis_index, axis in enumerate(AXES):
                    for delta in deltas:
                        offset_array = good.copy()
                        offset_array[axis_index] += delta
                        offset = (
                            round(float(offset_array[0]), 5),
                            round(float(offset_array[1]), 5),
                            round(float(offset_array[2]), 5),
                        )
                        key = (name, style, position, offset)
                        if key not in unique:  # the good offset itself is on every axis' scan: run it once
                            unique[key] = len(jobs)
                            jobs.append(TrialJob(name, style, position[0], position[1], offset))
                        rows.append(
                            {
                                "object": name,
                                "style": style,
                                "position": list(position),
                                "axis": axis,
                                "delta_cm": round(100 * delta, 2),
                                "good_cm": round(100 * float(good[axis_index]), 2),
                                "offset": list(offset),
                                "job": unique[key],
                            }
                        )
    results = lab.run(jobs, progress("success regions", len(jobs)))
    for row in rows:
        result = results[row["job"]]
        row.update(result)
        row["success"] = result["outcome"] == "held"
    return rows


def _unique_scan_jobs(scans: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per trial of the scans (the good offset's trial appears on every axis)."""
    return list({row["job"]: row for row in scans}.values())


# ---------------------------------------------------------------------------------------- figures


def figures(measurement: Measurement) -> dict[str, Any]:
    """The run's figures, JSON-ready: what ``--json`` prints under ``"figures"``."""
    config = measurement.config
    cell_cm = 100 * config.cell_m
    area = cell_cm * cell_cm
    xs, ys = table_grid(config.cell_m)
    cells = {(cell["x"], cell["y"]): cell for cell in measurement.cells}

    def grid(predicate: Callable[[dict[str, Any]], bool]) -> np.ndarray:
        return np.array([[predicate(cells[(float(x), float(y))]) for y in ys] for x in xs], dtype=bool)

    held_both = grid(lambda c: all(c["physical"][s]["outcome"] == "held" for s in GRASP_STYLES))
    kinematic_both = grid(lambda c: c["fits"] and all(c["kinematic"][s]["outcome"] == "ok" for s in GRASP_STYLES))
    region = fig.largest_region(held_both, cell_cm)
    kinematic_region = fig.largest_region(kinematic_both, cell_cm)
    outcome_counts = {
        style: {name: sum(c["physical"][style]["outcome"] == name for c in measurement.cells) for name in OUTCOMES}
        for style in GRASP_STYLES
    }
    # what cuts the kinematic map down to the physical one: the outcomes of the cells the model allows
    cut = {
        style: {
            name: sum(
                1
                for c in measurement.cells
                if c["kinematic"][style]["outcome"] == "ok" and c["physical"][style]["outcome"] == name
            )
            for name in OUTCOMES
            if name != "held"
        }
        for style in GRASP_STYLES
    }
    regions, fractions, centres = _success_regions(measurement)
    return {
        "cell_cm": cell_cm,
        "workspace_cm2": fig.rounded(float(held_both.sum()) * area, 1),
        "workspace_x_cm": fig.rounded(region.x_cm, 1),
        "workspace_y_cm": fig.rounded(region.y_cm, 1),
        "workspace_cells": int(held_both.sum()),
        "workspace_region_cells": region.cells,
        "workspace_per_style_cm2": {
            style: fig.rounded(outcome_counts[style]["held"] * area, 1) for style in GRASP_STYLES
        },
        "kinematic_workspace_cm2": fig.rounded(float(kinematic_both.sum()) * area, 1),
        "kinematic_workspace_x_cm": fig.rounded(kinematic_region.x_cm, 1),
        "kinematic_workspace_y_cm": fig.rounded(kinematic_region.y_cm, 1),
        "outcomes": outcome_counts,
        "kinematic_cells_not_held": cut,
        "positions": [list(p) for p in measurement.positions],
        "success_regions": regions,
        "success_fraction": fractions,
        "best_offset_sd_cm": _best_offset_sd(centres, measurement),
        **_perception_figures(measurement),
        **_correction_figures(centres, measurement)[0],
        "palm_error_cm": _palm_error_figures(measurement),
        "trials": measurement.trials,
        "wall_s": measurement.seconds.get("total"),
        # the robots' CPU time over --sims: the wall time on cores of their own
        "cpu_s": measurement.cpu_seconds.get("total"),
        "free_cores_wall_s": fig.rounded(measurement.cpu_seconds.get("total", 0.0) / config.sims, 1),
        "trial_cpu_s_mean": fig.rounded(_trial_cpu_mean(measurement), 3),
    }


def _palm_error_figures(measurement: Measurement) -> dict[str, Any]:
    """The palm error the body's errors cause at the workspace's reach goals (cm): overall and per style."""
    palm = {
        style: [
            c["kinematic"][style]["palm_error_cm"]
            for c in measurement.cells
            if c["kinematic"][style]["palm_error_cm"] is not None
        ]
        for style in GRASP_STYLES
    }
    every_palm = [v for style in GRASP_STYLES for v in palm[style]]
    return {
        "mean": fig.rounded(float(np.mean(every_palm)) if every_palm else None),
        "max": fig.rounded(float(np.max(every_palm)) if every_palm else None),
        **{
            style: {
                "mean": fig.rounded(float(np.mean(palm[style])) if palm[style] else None),
                "max": fig.rounded(float(np.max(palm[style])) if palm[style] else None),
                "goals": len(palm[style]),
            }
            for style in GRASP_STYLES
        },
    }


def _trial_cpu_mean(measurement: Measurement) -> float | None:
    """Mean CPU seconds of a physical trial (workspace and scans) that was not refused before moving."""
    times = [
        cell["physical"][s]["cpu_s"]
        for cell in measurement.cells
        for s in GRASP_STYLES
        if cell["physical"][s].get("measured") == "trial" and cell["physical"][s]["outcome"] != "reach_refused"
    ] + [row["cpu_s"] for row in _unique_scan_jobs(measurement.scans) if row["outcome"] != "reach_refused"]
    return float(np.mean(times)) if times else None


Centres = dict[tuple[str, str, str, str], float]  # (style, object, position label, axis) -> centre cm


def success_regions(measurement: Measurement) -> dict[str, Any]:
    """Per style, object, position label and axis: the success region's centre (commanded and true palm,
    cm) and width, as ``figures`` reports them under ``success_regions``."""
    return _success_regions(measurement)[0]


def _success_regions(measurement: Measurement) -> tuple[dict[str, Any], dict[str, float | None], Centres]:
    groups: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for row in measurement.scans:
        key = (row["style"], row["object"], position_label(row["position"]), row["axis"])
        groups.setdefault(key, []).append(row)
    regions: dict[str, Any] = {style: {} for style in GRASP_STYLES}
    held_fractions: dict[str, list[float]] = {style: [] for style in GRASP_STYLES}
    centres: Centres = {}
    for (style, name, label, axis), rows in groups.items():
        rows = sorted(rows, key=lambda r: r["delta_cm"])
        values = [r["good_cm"] + r["delta_cm"] for r in rows]
        result = fig.axis_region(values, [r["success"] for r in rows], rows[0]["good_cm"])
        # the body's errors move the true palm off the commanded offset; the held trials' mean miss along this
        # axis turns the centre into where the true palm must be (what a caregiver who sees the hand aims at)
        index = AXES.index(axis)
        misses = [
            r["true_offset_cm"][index] - value
            for r, value in zip(rows, values, strict=True)
            if r["success"] and r.get("true_offset_cm") is not None
        ]
        true_centre = result.centre_cm + float(np.mean(misses)) if misses else math.nan
        regions[style].setdefault(name, {}).setdefault(label, {})[axis] = {
            "centre_cm": fig.rounded(result.centre_cm),
            "true_palm_centre_cm": fig.rounded(true_centre),
            "width_cm": fig.rounded(result.width_cm),
            "held_fraction": fig.rounded(result.held_fraction, 3),
        }
        held_fractions[style].append(result.held_fraction)
        centres[(style, name, label, axis)] = result.centre_cm
    fractions: dict[str, float | None] = {
        style: fig.rounded(float(np.mean(held_fractions[style])), 3) if held_fractions[style] else None
        for style in GRASP_STYLES
    }
    return regions, fractions, centres


def _best_offset_sd(centres: Centres, measurement: Measurement) -> dict[str, Any]:
    labels = [position_label(p) for p in measurement.positions]
    names = sorted({key[1] for key in centres})
    result: dict[str, Any] = {}
    for style in GRASP_STYLES:
        across_objects: dict[str, float | None] = {}
        across_positions: dict[str, float | None] = {}
        for axis in AXES:
            per_position = [
                fig.sample_sd([centres.get((style, name, label, axis), math.nan) for name in names]) for label in labels
            ]
            per_object = [
                fig.sample_sd([centres.get((style, name, label, axis), math.nan) for label in labels]) for name in names
            ]
            known_positions = [v for v in per_position if v is not None]
            known_objects = [v for v in per_object if v is not None]
            across_objects[axis] = fig.rounded(float(np.mean(known_positions))) if known_positions else None
            across_positions[axis] = fig.rounded(float(np.mean(known_objects))) if known_objects else None
        result[style] = {"across_objects": across_objects, "across_positions": across_positions}
    return result


def _perception_figures(measurement: Measurement) -> dict[str, Any]:
    table: dict[str, dict[str, Any]] = {}
    summary: dict[str, Any] = {}
    for row in measurement.perception:
        label = position_label(row["position"])
        table.setdefault(row["object"], {})[label] = (
            {"error": row["error"]} if "error" in row else {style: row[style] for style in GRASP_STYLES}
        )
    for style in GRASP_STYLES:
        errors = np.array([row[style] for row in measurement.perception if style in row], dtype=float).reshape(-1, 3)
        summary[style] = {
            "mean_cm": dict(zip(AXES, (fig.rounded(v) for v in errors.mean(axis=0)), strict=True))
            if len(errors)
            else None,
            "mean_abs_cm": dict(zip(AXES, (fig.rounded(v) for v in np.abs(errors).mean(axis=0)), strict=True))
            if len(errors)
            else None,
            "max_cm": fig.rounded(float(np.linalg.norm(errors, axis=1).max())) if len(errors) else None,
            "frames": len(errors),
        }
    failed = sum("error" in row for row in measurement.perception)
    return {"perception_error_cm": table, "perception_summary": {**summary, "failed": failed}}


def corrections(measurement: Measurement) -> list[dict[str, Any]]:
    """Every needed correction (per style, axis, object and non-stage-1 position), for the JSON."""
    return _correction_figures(_success_regions(measurement)[2], measurement)[1]


def _correction_figures(centres: Centres, measurement: Measurement) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """At each non-stage-1 position, the success-region centre minus the one at the nearest stage-1
    position: the correction a caregiver must make there; its sd and its slope with that distance
    (figures, and the rows they come from)."""
    fixed = [(float(p[0]), float(p[1])) for p in workspace.FIXED_POSITIONS]
    names = sorted({key[1] for key in centres})
    others = [p for p in measurement.positions if p not in fixed]
    rows: list[dict[str, Any]] = []
    sd: dict[str, dict[str, float | None]] = {}
    slope: dict[str, dict[str, float | None]] = {}
    mean: dict[str, dict[str, float | None]] = {}
    for style in GRASP_STYLES:
        sd[style], slope[style], mean[style] = {}, {}, {}
        for axis in AXES:
            distances: list[float] = []
            values: list[float] = []
            for position in others:
                nearest = min(fixed, key=lambda f: math.dist(f, position))
                distance_cm = 100 * math.dist(nearest, position)
                for name in names:
                    here = centres.get((style, name, position_label(position), axis), math.nan)
                    there = centres.get((style, name, position_label(nearest), axis), math.nan)
                    correction = here - there
                    rows.append(
                        {
                            "style": style,
                            "axis": axis,
                            "object": name,
                            "position": list(position),
                            "from": list(nearest),
                            "distance_cm": round(distance_cm, 2),
                            "correction_cm": fig.rounded(correction),
                        }
                    )
                    distances.append(distance_cm)
                    values.append(correction)
            finite = [v for v in values if math.isfinite(v)]
            gradient = fig.slope_through_origin(distances, values)
            sd[style][axis] = fig.rounded(fig.sample_sd(values))
            slope[style][axis] = fig.rounded(None if gradient is None else 10 * gradient)
            mean[style][axis] = fig.rounded(float(np.mean(finite)) if finite else None)
    return {"correction_mean_cm": mean, "correction_sd_cm": sd, "correction_slope_cm_per_10cm": slope}, rows


def grids(config: FidelityConfig) -> dict[str, Any]:
    """The grids a run used, for the report and the JSON."""
    xs, ys = table_grid(config.cell_m)
    return {
        **asdict(config),
        "workspace_cells": f"{len(xs)} x {len(ys)} cells of {100 * config.cell_m:g} cm",
        "scan_deltas_cm": [round(100 * d, 2) for d in config.scan_deltas()],
    }
