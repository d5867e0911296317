"""``graspling fidelity``'s outputs: ``fidelity.json``, ``fidelity.md`` and the PNG figures.

The Markdown says what each figure means, which grids made it, the command that reproduces it and how
long it took; the maps in it are the text maps of docs/experiment.md ("Where the robot can work").
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspling.fidelity.lab import MAP_CODES, OUTCOMES
from graspling.fidelity.measure import AXES, Measurement, corrections, grids, position_label, table_grid
from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES

KINEMATIC_CODES = {"ok": "ok", "lift_refused": "-L", "reach_refused": "--"}
OUTCOME_COLOURS = {
    "held": "#2e8b57",
    "rose_not_held": "#b5d65a",
    "not_held": "#f0a030",
    "lift_refused": "#9b6fc0",
    "reach_refused": "#d9d9d9",
    "off_table": "#ffffff",
}
KINEMATIC_COLOURS = {"ok": "#2e8b57", "lift_refused": "#9b6fc0", "reach_refused": "#d9d9d9"}
OUTCOME_WORDS = {
    "held": "rose and the tactile verdict held",
    "rose_not_held": "rose but the verdict said no",
    "not_held": "did not rise",
    "lift_refused": "the lift was refused",
    "reach_refused": "the reach was refused",
    "off_table": "the object cannot stand there",
}


def _object_sizes(measurement: Measurement) -> dict[str, list[float]]:
    names = sorted({row["object"] for row in measurement.scans})
    catalog = load_catalog(DEFAULT_CATALOG)
    return {name: [float(v) for v in catalog[name].size] for name in names if name in catalog}


def write_outputs(
    out: Path, measurement: Measurement, figures: dict[str, Any], command: str, commit: str | None
) -> list[Path]:
    """Write fidelity.json, the PNGs and fidelity.md into ``out``; the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "fidelity.json"]
    written[0].write_text(
        json.dumps(
            {
                "figures": figures,
                "grids": grids(measurement.config),
                "positions_from": measurement.positions_from,
                "seconds": measurement.seconds,
                "cpu_seconds": measurement.cpu_seconds,
                "command": command,
                "commit": commit,
                "cells": measurement.cells,
                "scans": measurement.scans,
                "perception": measurement.perception,
                "corrections": corrections(measurement),
                # the measured objects' true extents (m, yaw 0), so a grasp rule can be fitted to the regions
                "object_sizes_m": _object_sizes(measurement),
            },
            indent=1,
        )
    )
    written += _plots(out, measurement, figures)
    markdown = out / "fidelity.md"
    markdown.write_text(render_markdown(measurement, figures, command, commit))
    written.append(markdown)
    return written


# ------------------------------------------------------------------------------------------ maps


def _cell_lookup(measurement: Measurement) -> dict[tuple[float, float], dict[str, Any]]:
    return {(cell["x"], cell["y"]): cell for cell in measurement.cells}


def _map_window(measurement: Measurement) -> tuple[list[float], list[float]]:
    """The grid's x and y values around the cells the model allows (one cell of margin): the text map's
    window (the rest of the table is refused)."""
    xs, ys = table_grid(measurement.config.cell_m)
    cells = _cell_lookup(measurement)
    allowed = [
        (i, j)
        for i, x in enumerate(xs)
        for j, y in enumerate(ys)
        if any(cells[(float(x), float(y))]["kinematic"][s]["outcome"] != "reach_refused" for s in GRASP_STYLES)
    ]
    if not allowed:
        return [], []
    rows = [i for i, _ in allowed]
    columns = [j for _, j in allowed]
    row_range = range(max(0, min(rows) - 1), min(len(xs), max(rows) + 2))
    column_range = range(max(0, min(columns) - 1), min(len(ys), max(columns) + 2))
    return [float(xs[i]) for i in row_range], [float(ys[j]) for j in column_range]


def text_map(measurement: Measurement, style: str, kind: str) -> str:
    """The map of one style as text: ``kind`` "physical" (RT, R., .., -L, --) or "kinematic" (ok, -L, --)."""
    xs, ys = _map_window(measurement)
    if not xs:
        return "(the model refuses every cell)"
    cells = _cell_lookup(measurement)
    codes = MAP_CODES if kind == "physical" else KINEMATIC_CODES
    # cm, so that a 2 cm grid's rows stay readable: 4 characters a cell
    lines = [f"{style:<4} {kind:<9} y (cm):" + "".join(f"{100 * y:4.0f}" for y in ys)]
    for x in xs:
        row = [codes[cells[(x, y)][kind][style]["outcome"]] for y in ys]
        lines.append(f"x = {100 * x:4.0f} cm" + " " * 11 + "".join(f"{code:>4s}" for code in row))
    return "\n".join(lines)


def _plots(out: Path, measurement: Measurement, figures: dict[str, Any]) -> list[Path]:
    """Draw the three figures into ``out``: the workspace map, the success regions, the palm error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    for name, draw in (
        ("workspace_map.png", _workspace_figure),
        ("success_regions.png", _success_region_figure),
        ("palm_error.png", _palm_error_figure),
    ):
        figure = draw(plt, measurement, figures)
        figure.savefig(out / name)
        plt.close(figure)
        written.append(out / name)
    return written


def _image_extent(
    xs: Sequence[float] | np.ndarray, ys: Sequence[float] | np.ndarray, half_cell_cm: float
) -> tuple[float, float, float, float]:
    """imshow's (left, right, bottom, top) in cm for cells centred on ``xs`` x ``ys`` (m): robot y across,
    the near edge of the table at the bottom, the far one at the top (as the text maps)."""
    return (
        100 * ys[0] - half_cell_cm,
        100 * ys[-1] + half_cell_cm,
        100 * xs[-1] + half_cell_cm,
        100 * xs[0] - half_cell_cm,
    )


def _workspace_figure(plt: Any, measurement: Measurement, _figures: dict[str, Any]) -> Any:
    """The workspace over the whole table: kinematic beside physical, a row per style."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    xs, ys = table_grid(measurement.config.cell_m)
    cells = _cell_lookup(measurement)
    extent = _image_extent(xs, ys, 50 * measurement.config.cell_m)
    figure, axes = plt.subplots(2, 2, figsize=(10, 8.5), dpi=100)
    for row, style in enumerate(GRASP_STYLES):
        for column, (kind, names, colours) in enumerate(
            (
                ("kinematic", list(KINEMATIC_COLOURS), KINEMATIC_COLOURS),
                ("physical", list(OUTCOMES), OUTCOME_COLOURS),
            )
        ):
            index = np.array(
                [[names.index(cells[(float(x), float(y))][kind][style]["outcome"]) for y in ys] for x in xs]
            )
            axis = axes[row][column]
            axis.imshow(
                index,  # row 0 = the far edge of the table, drawn at the top (as the text maps)
                cmap=ListedColormap([colours[n] for n in names]),
                vmin=-0.5,
                vmax=len(names) - 0.5,
                extent=extent,
                origin="upper",
                aspect="equal",
                interpolation="nearest",
            )
            axis.set_title(f"{style}: {kind}", fontsize=10)
            axis.set_xlabel("robot y (cm)")
            axis.set_ylabel("robot x (cm; down = nearer the robot)")
    handles = [Patch(color=OUTCOME_COLOURS[n], label=OUTCOME_WORDS[n]) for n in OUTCOMES]
    handles.append(Patch(color=KINEMATIC_COLOURS["ok"], label="(kinematic) the model plans reach and lift"))
    figure.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    figure.suptitle(f"{measurement.config.object} at its good offsets, {100 * measurement.config.cell_m:g} cm cells")
    figure.tight_layout(rect=(0, 0.08, 1, 0.97))
    return figure


def _success_region_figure(plt: Any, measurement: Measurement, figures: dict[str, Any]) -> Any:
    """The success regions: centre and width per axis, per object and position, a row per style."""
    figure, axes = plt.subplots(2, 3, figsize=(12, 6.5), dpi=100, squeeze=False)
    labels = [position_label(p) for p in measurement.positions]
    names = sorted({row["object"] for row in measurement.scans})
    regions = figures["success_regions"]
    for row, style in enumerate(GRASP_STYLES):
        for column, axis_name in enumerate(AXES):
            axis = axes[row][column]
            for k, name in enumerate(names):
                shift = (k - (len(names) - 1) / 2) * 0.6 / max(len(names), 1)
                for p, label in enumerate(labels):
                    entry = regions[style].get(name, {}).get(label, {}).get(axis_name)
                    if not entry or entry["centre_cm"] is None:
                        continue
                    axis.errorbar(
                        p + shift,
                        entry["centre_cm"],
                        yerr=entry["width_cm"] / 2,
                        fmt="o",
                        ms=3,
                        capsize=2,
                        color=plt.get_cmap("tab10")(k % 10),
                        label=name if p == 0 else None,
                    )
            axis.set_xticks(range(len(labels)), [label.replace(",", "\n") for label in labels], fontsize=7)
            axis.set_title(f"{style}, offset {axis_name}", fontsize=10)
            if column == 0:
                axis.set_ylabel("success region (cm): centre ± width/2")
    handles, legend_labels = axes[0][0].get_legend_handles_labels()
    if handles:
        figure.legend(handles, legend_labels, loc="lower center", ncol=min(5, len(handles)), fontsize=8, frameon=False)
    figure.suptitle("where each object's grasp holds, per axis, at each position (x, y in m)")
    figure.tight_layout(rect=(0, 0.07, 1, 0.96))
    return figure


def _palm_error_figure(plt: Any, measurement: Measurement, _figures: dict[str, Any]) -> Any:
    """The palm error of the body's joint offsets at the reach goals, over the text maps' window."""
    window_x, window_y = _map_window(measurement)
    cells = _cell_lookup(measurement)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.2), dpi=100, squeeze=False)
    for column, style in enumerate(GRASP_STYLES):
        axis = axes[0][column]
        if not window_x:
            axis.set_title(f"{style}: no reach goal")
            continue
        errors = [[cells[(x, y)]["kinematic"][style]["palm_error_cm"] for y in window_y] for x in window_x]
        values = np.array([[np.nan if error is None else error for error in row] for row in errors], dtype=float)
        image = axis.imshow(
            values,
            cmap="magma_r",
            aspect="equal",
            interpolation="nearest",
            extent=_image_extent(window_x, window_y, 50 * measurement.config.cell_m),
            origin="upper",
        )
        axis.set_title(f"{style}: true minus model palm (cm)", fontsize=10)
        axis.set_xlabel("robot y (cm)")
        axis.set_ylabel("robot x (cm)")
        figure.colorbar(image, ax=axis)
    figure.suptitle(f"the body's joint offsets (seed {measurement.config.seed}) at the planned reach goals")
    figure.tight_layout()
    return figure


# ------------------------------------------------------------------------------------------ text


def _cm(value: float | None) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:+.2f}"


def _plain(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def render_markdown(measurement: Measurement, figures: dict[str, Any], command: str, commit: str | None) -> str:
    """fidelity.md: the figures, what each means, the grids, the command and the time it took."""
    lines = [
        *_summary_lines(measurement, figures, command, commit),
        *_grid_lines(measurement),
        *_workspace_lines(measurement, figures),
        *_success_region_lines(figures),
        *_perception_lines(figures),
        *_correction_lines(figures),
        *_body_error_lines(measurement, figures),
    ]
    return "\n".join(lines)


def _summary_lines(measurement: Measurement, figures: dict[str, Any], command: str, commit: str | None) -> list[str]:
    """The title, and the command with what the run cost."""
    config = measurement.config
    return [
        "# The lab measured: `graspling fidelity`",
        "",
        f"`{command}`" + (f" at commit `{commit}`" if commit else "") + f"; {figures['trials']} physical trials "
        f"in {measurement.seconds.get('total', 0):.0f} s on {config.sims} simulated robot(s) "
        f"(workspace {measurement.seconds.get('workspace', 0):.0f} s, success regions "
        f"{measurement.seconds.get('success_regions', 0):.0f} s, perception "
        f"{measurement.seconds.get('perception', 0):.0f} s); the robots' CPU time "
        f"{measurement.cpu_seconds.get('total', 0):.0f} s, so {figures['free_cores_wall_s']:.0f} s on "
        f"{config.sims} cores of their own (a trial {figures['trial_cpu_s_mean'] or 0:.2f} CPU s). "
        f"One body: joint offsets of seed {config.seed}.",
        "",
    ]


def _grid_lines(measurement: Measurement) -> list[str]:
    """## Grids: what was measured where."""
    config = measurement.config
    grid = grids(config)
    return [
        "## Grids",
        "",
        f"* workspace: {grid['workspace_cells']} over the whole table, `{config.object}` at each cell centre "
        f"(yaw 0) at its good offsets, both styles; kinematic check: reach plan + a {100 * config.lift_m:g} cm "
        "lift plan from the model; physical trial only where the model allows the style.",
        f"* success regions: {', '.join(sorted({r['object'] for r in measurement.scans})) or '–'} at "
        f"{len(measurement.positions)} positions ({'; '.join(position_label(p) for p in measurement.positions)} m; "
        f"beyond the two stage-1 ones: {measurement.positions_from}); per axis (robot x, y, z) the good offset "
        f"{', '.join(f'{d:+g}' for d in grid['scan_deltas_cm'])} cm, the other axes at the good offset.",
        f"* success = the object rose ≥ {100 * config.rose_m:g} cm and the tactile verdict said held.",
        "",
    ]


def _workspace_lines(measurement: Measurement, figures: dict[str, Any]) -> list[str]:
    """## Workspace: its figures, the text maps, and what the physics cuts from the model's cells."""
    cell_cm = 100 * measurement.config.cell_m
    lines = [
        "## Workspace",
        "",
        f"**workspace_cm2 = {figures['workspace_cm2']}** ({figures['workspace_cells']} cells of {cell_cm:g} × "
        f"{cell_cm:g} cm where both styles hold); its largest connected region spans "
        f"**{figures['workspace_x_cm']} cm (x) × {figures['workspace_y_cm']} cm (y)**. The model alone allows "
        f"{figures['kinematic_workspace_cm2']} cm² for both styles (largest region "
        f"{figures['kinematic_workspace_x_cm']} × {figures['kinematic_workspace_y_cm']} cm).",
        "",
        "![workspace: kinematic beside physical](workspace_map.png)",
        "",
        "Codes as in docs/experiment.md: `RT` rose and the verdict held, `R.` rose but the verdict said no, "
        "`..` did not rise, `-L` lift refused, `--` reach refused (blank: the object cannot stand there); "
        "the kinematic map: `ok` the model plans reach and lift. Cell centres in cm; window: the cells the "
        "model does not refuse outright, one cell of margin; every other cell is `--`.",
        "",
    ]
    for style in GRASP_STYLES:
        lines += [
            "```",
            text_map(measurement, style, "kinematic"),
            "",
            text_map(measurement, style, "physical"),
            "```",
            "",
        ]
    return lines + _cut_lines(measurement, figures)


def _cut_lines(measurement: Measurement, figures: dict[str, Any]) -> list[str]:
    """The cells the model allows, by what the physics made of them: a table, then a line per style."""
    lines = [
        "**What cuts the difference** — the cells the model allows, by what the physics made of them:",
        "",
        "| style | model allows | held | " + " | ".join(OUTCOME_WORDS[n] for n in OUTCOMES if n != "held") + " |",
        "|---|---|---|" + "---|" * (len(OUTCOMES) - 1),
    ]
    for style in GRASP_STYLES:
        cut = figures["kinematic_cells_not_held"][style]
        allowed = sum(c["kinematic"][style]["outcome"] == "ok" for c in measurement.cells)
        held = figures["outcomes"][style]["held"]
        lines.append(
            f"| {style} | {allowed} | {held} | " + " | ".join(str(cut[n]) for n in OUTCOMES if n != "held") + " |"
        )
    lines.append("")
    for style in GRASP_STYLES:
        cut = figures["kinematic_cells_not_held"][style]
        lost = sum(cut.values())
        if lost == 0:
            lines.append(f"* {style}: the physics holds every cell the model allows.")
            continue
        causes = sorted(((count, name) for name, count in cut.items() if count), reverse=True)
        lines.append(
            f"* {style}: the physics cuts {lost} of the model's cells: "
            + ", ".join(f"{count} {OUTCOME_WORDS[name]}" for count, name in causes)
            + "."
        )
    return lines


def _success_region_lines(figures: dict[str, Any]) -> list[str]:
    """## Success regions: how they are measured, their spread per style, then every region."""
    lines = [
        "",
        "## Success regions",
        "",
        "Per object, position and axis: the run of held offsets that contains the good offset (else the longest "
        "one); centre = its middle, width = held values × step. `success_fraction` = the share of the scanned "
        "offsets that hold (mean over objects, positions and axes); `best_offset_sd_cm` = the sd (n − 1) of the "
        "centres across objects (at each position, then averaged) and across positions (per object, averaged).",
        "",
        "| style | success_fraction | sd across objects x, y, z (cm) | sd across positions x, y, z (cm) |",
        "|---|---|---|---|",
    ]
    for style in GRASP_STYLES:
        sd = figures["best_offset_sd_cm"][style]
        lines.append(
            f"| {style} | {_plain(figures['success_fraction'][style])} | "
            + ", ".join(_plain(sd["across_objects"][a]) for a in AXES)
            + " | "
            + ", ".join(_plain(sd["across_positions"][a]) for a in AXES)
            + " |"
        )
    lines += ["", "![success regions](success_regions.png)", ""]
    lines += ["| style | object | position (m) | x: centre / width (cm) | y | z |", "|---|---|---|---|---|---|"]
    for style in GRASP_STYLES:
        for name, per_position in sorted(figures["success_regions"][style].items()):
            for label, per_axis in per_position.items():
                lines.append(
                    f"| {style} | {name} | {label} | "
                    + " | ".join(f"{_cm(per_axis[a]['centre_cm'])} / {_plain(per_axis[a]['width_cm'])}" for a in AXES)
                    + " |"
                )
    return lines


def _perception_lines(figures: dict[str, Any]) -> list[str]:
    """## Perception: the perceived grasp surface's error, per style and per object and position."""
    summary = figures["perception_summary"]
    lines = [
        "",
        "## Perception",
        "",
        "Perceived minus true grasp-surface centre (cm, robot frame): the featurizer's box face centre "
        "(right face for side, top face for top) against the true one, the object at each position, yaw 0, "
        "kinect-sim's camera with full noise, the calibration off as kinect-sim publishes it (1.5 deg, 1 cm), "
        f"the thesis' box of the visible points. {summary['failed']} frames found no object.",
        "",
        "| style | mean x, y, z | mean |·| x, y, z | largest (norm) |",
        "|---|---|---|---|",
    ]
    for style in GRASP_STYLES:
        entry = summary[style]
        if entry["mean_cm"] is None:
            lines.append(f"| {style} | – | – | – |")
            continue
        lines.append(
            f"| {style} | {', '.join(_cm(entry['mean_cm'][a]) for a in AXES)} | "
            f"{', '.join(_plain(entry['mean_abs_cm'][a]) for a in AXES)} | {_plain(entry['max_cm'])} |"
        )
    lines += ["", "| object | position (m) | side x, y, z | top x, y, z |", "|---|---|---|---|"]
    for name, per_position in sorted(figures["perception_error_cm"].items()):
        for label, entry in per_position.items():
            if "error" in entry:
                lines.append(f"| {name} | {label} | {entry['error']} | |")
            else:
                lines.append(
                    f"| {name} | {label} | {', '.join(_cm(v) for v in entry['side'])} | "
                    f"{', '.join(_cm(v) for v in entry['top'])} |"
                )
    return lines


def _correction_lines(figures: dict[str, Any]) -> list[str]:
    """## The needed correction over the table: its mean, sd and slope per style and axis."""
    lines = [
        "",
        "## The needed correction over the table",
        "",
        "At each position beyond the stage-1 ones: the success region's centre minus its centre at the nearest "
        "stage-1 position, per object — what a caregiver must correct there. Its mean, its sd (n − 1, over "
        "objects and positions) and its least-squares slope against the distance from that stage-1 position "
        "(a line through zero: no correction is needed where stage 1 learned), in cm per 10 cm.",
        "",
        "| style | axis | mean (cm) | sd (cm) | slope (cm per 10 cm) |",
        "|---|---|---|---|---|",
    ]
    for style in GRASP_STYLES:
        for axis in AXES:
            lines.append(
                f"| {style} | {axis} | {_cm(figures['correction_mean_cm'][style][axis])} | "
                f"{_plain(figures['correction_sd_cm'][style][axis])} | "
                f"{_cm(figures['correction_slope_cm_per_10cm'][style][axis])} |"
            )
    return lines


def _body_error_lines(measurement: Measurement, figures: dict[str, Any]) -> list[str]:
    """## The body's errors: the palm error of the joint offsets, and where everything else is."""
    palm = figures["palm_error_cm"]
    return [
        "",
        "## The body's errors",
        "",
        f"At every reach goal the model plans on the workspace grid, the true palm (the body, with the joint "
        f"offsets of seed {measurement.config.seed}) minus the model's palm at the same joints: mean "
        f"**{_plain(palm['mean'])} cm**, largest **{_plain(palm['max'])} cm** (side {_plain(palm['side']['mean'])} / "
        f"{_plain(palm['side']['max'])} cm over {palm['side']['goals']} goals, top {_plain(palm['top']['mean'])} / "
        f"{_plain(palm['top']['max'])} cm over {palm['top']['goals']}).",
        "",
        "![palm error](palm_error.png)",
        "",
        "All figures and every cell, scan and frame: `fidelity.json`.",
        "",
    ]
