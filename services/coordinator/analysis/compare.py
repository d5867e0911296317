"""Several finished runs side by side: does two-stage beat the control over seeds, axis by axis?

    graspling compare runs/seed0 runs/seed1 runs/seed2      # a markdown table and its tally
    graspling compare runs/* --json

One run decides little on an axis where the two families differ by noise (docs/experiment.md, "Two-stage
against the control group"), so the question the thesis' Tables 7.3 / 7.6 answer is asked over seeds:
run the main command with ``--seed 0 … N`` and compare the folders. Each run's ``metrics.json`` already
holds the paired difference per axis (two-stage minus control, with the 95 % interval of the corrected
resampled t-test), whether the final offsets depend on the object (a one-way ANOVA) and whether they
depend on where the object stood (a linear regression on the pose); this module only reads them and
counts. Beside them: the same difference when one object is left out per fold (``loo_cv_cm``: per run,
with its interval over the held-out objects, and over the runs, with a t-interval over the seeds), each
run's learning curve with its intervals, and each stage-1 strategy's label error against the caregiver's
measured regions averaged over the runs. Bus-free: it needs nothing but the run folders.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspling.services.coordinator.analysis.effects import OBJECT_EFFECT_ALPHA, POSITION_EFFECT_ALPHA
from graspling.services.coordinator.analysis.report_tables import rate_text
from graspling.services.coordinator.experiment.plan import AXES
from graspling.shared.errors import error_document


@dataclasses.dataclass(frozen=True)
class AxisRun:
    """One style's axis in one run: two-stage minus control (cm), and whether the object and where it stood
    matter there."""

    run: str
    seed: int | None
    style: str
    axis: str
    difference_cm: float
    ci95_cm: tuple[float, float]
    object_p: float | None  # ANOVA p of the stage-2 final offsets over the training objects
    # regression p of the stage-2 final offsets on the pose's x and y (None: constant, untestable, or a run
    # from before metrics.json had it)
    position_p: float | None = None

    @property
    def lower(self) -> bool:
        return self.difference_cm < 0

    @property
    def clearly_lower(self) -> bool:
        return self.ci95_cm[1] < 0

    @property
    def clearly_higher(self) -> bool:
        return self.ci95_cm[0] > 0

    @property
    def object_matters(self) -> bool:
        return self.object_p is not None and self.object_p < OBJECT_EFFECT_ALPHA

    @property
    def position_matters(self) -> bool:
        return self.position_p is not None and self.position_p < POSITION_EFFECT_ALPHA


def load_metrics(folder: Path) -> dict[str, Any]:
    """A run folder's metrics.json; ValueError naming the folder if it has none or it is not a run's."""
    path = Path(folder) / "metrics.json"
    if not path.is_file():
        raise ValueError(f"{folder}: no metrics.json (not a finished run folder)")
    try:
        metrics = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error})") from None
    if not isinstance(metrics, dict) or not isinstance(metrics.get("styles"), dict):
        raise ValueError(f"{path}: no per-style figures")
    return metrics


def axis_runs(name: str, metrics: dict[str, Any]) -> list[AxisRun]:
    """Every style and axis of one run that has a paired difference."""
    seed = (metrics.get("config") or {}).get("seed")
    rows = []
    for style, figures in metrics["styles"].items():
        differences = figures.get("cv_difference_cm") or {}
        finals = (figures.get("object_effect") or {}).get("stage2_final") or {}
        by_position = (figures.get("position_effect") or {}).get("stage2_final") or {}
        for axis in AXES:
            found = differences.get(axis)
            if not found:
                continue
            low, high = found["ci95"]
            rows.append(
                AxisRun(
                    name,
                    seed,
                    style,
                    axis,
                    float(found["mean"]),
                    (float(low), float(high)),
                    _p(finals.get(axis)),
                    _p(by_position.get(axis)),
                )
            )
    return rows


def tally(rows: Sequence[AxisRun]) -> dict[str, Any]:
    """The counts over all axis-runs, and the runs that are below the control on every axis."""
    runs = sorted({r.run for r in rows})
    matters = [r for r in rows if r.object_matters]
    flat = [r for r in rows if not r.object_matters]
    placed = [r for r in rows if r.position_matters]
    return {
        "runs": len(runs),
        "axis_runs": len(rows),
        "lower": sum(r.lower for r in rows),
        "clearly_lower": sum(r.clearly_lower for r in rows),
        "clearly_higher": sum(r.clearly_higher for r in rows),
        "object_matters": {"axis_runs": len(matters), "lower": sum(r.lower for r in matters)},
        "object_does_not_matter": {"axis_runs": len(flat), "lower": sum(r.lower for r in flat)},
        "position_matters": {"axis_runs": len(placed), "lower": sum(r.lower for r in placed)},
        "lower_on_every_axis": [run for run in runs if all(r.lower for r in rows if r.run == run)],
        "per_axis": {
            f"{style} {axis}": {
                "lower": sum(r.lower for r in rows if (r.style, r.axis) == (style, axis)),
                "of": sum(1 for r in rows if (r.style, r.axis) == (style, axis)),
            }
            for style, axis in sorted({(r.style, r.axis) for r in rows})
        },
    }


def loo_runs(name: str, metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Every style and axis of one run with a leave-one-object-out difference (two-stage minus control, cm,
    paired over the held-out objects): ``{"run", "style", "axis", "mean", "ci95"}``."""
    rows = []
    for style, figures in metrics["styles"].items():
        difference = (figures.get("loo_cv_cm") or {}).get("difference") or {}
        for axis in AXES:
            found = difference.get(axis)
            if found:
                low, high = found["ci95"]
                rows.append(
                    {"run": name, "style": style, "axis": axis, "mean": float(found["mean"]), "ci95": [low, high]}
                )
    return rows


def over_runs(values: Sequence[float]) -> dict[str, Any]:
    """The mean of independent runs' figures with its 95 % t-interval (None for a single run)."""
    data = np.asarray(values, dtype=float)
    mean = float(data.mean())
    if len(data) < 2:
        return {"mean": mean, "ci95": None, "runs": len(data)}
    from scipy import stats

    half = float(stats.t.ppf(0.975, len(data) - 1) * data.std(ddof=1) / np.sqrt(len(data)))
    return {"mean": mean, "ci95": [mean - half, mean + half], "runs": len(data)}


def loo_over_runs(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per style and axis (``"side x"``), the leave-one-object-out difference over the runs: the runs'
    mean with its 95 % interval (runs are independent seeds: a plain t-interval), and how many runs'
    own intervals lie below zero."""
    out = {}
    for style, axis in sorted({(r["style"], r["axis"]) for r in rows}):
        mine = [r for r in rows if (r["style"], r["axis"]) == (style, axis)]
        out[f"{style} {axis}"] = {
            **over_runs([r["mean"] for r in mine]),
            "clearly_lower": sum(r["ci95"][1] < 0 for r in mine),
        }
    return out


def label_errors_over_runs(all_metrics: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``stage1_label_error_cm`` averaged over the runs that have it: per style and strategy ``{x, y, z,
    mean}`` (cm, the mean of the runs' means), ``runs`` and ``labels`` (scored labels over those runs)."""
    collected: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for metrics in all_metrics:
        for style, figures in metrics["styles"].items():
            for strategy, found in (figures.get("stage1_label_error_cm") or {}).items():
                if found and found.get("mean") is not None:
                    collected.setdefault((style, strategy), []).append(found)
    out: dict[str, dict[str, Any]] = {}
    for (style, strategy), found in sorted(collected.items()):
        out.setdefault(style, {})[strategy] = {
            **{key: float(np.mean([f[key] for f in found])) for key in (*AXES, "mean")},
            "runs": len(found),
            "labels": sum(int(f["n_labels"]) - int(f.get("n_without_centre", 0)) for f in found),
        }
    return out


def compare(folders: Sequence[Path]) -> dict[str, Any]:
    """Read the runs and compare them: ``{"runs": [...], "axis_runs": [...], "tally": {...}, "loo_runs":
    [...], "loo_over_runs": {...}, "label_error_over_runs": {...}}``; each run also lists its learning
    curve per style."""
    runs: list[dict[str, Any]] = []
    rows: list[AxisRun] = []
    loo: list[dict[str, Any]] = []
    every: list[dict[str, Any]] = []
    for folder in folders:
        metrics = load_metrics(folder)
        every.append(metrics)
        name = str(metrics.get("run_id") or Path(folder).name)
        if any(r["run"] == name for r in runs):
            name = f"{name} ({folder})"  # two folders of one run id stay apart
        runs.append(
            {
                "run": name,
                "folder": str(folder),
                "seed": (metrics.get("config") or {}).get("seed"),
                "novel_success": {
                    style: {
                        "two_stage": _successes(figures.get("novel_success")),
                        "control": _successes(figures.get("control_success")),
                    }
                    for style, figures in metrics["styles"].items()
                },
                "learning_curve": {
                    style: figures.get("learning_curve") or [] for style, figures in metrics["styles"].items()
                },
            }
        )
        rows += axis_runs(name, metrics)
        loo += loo_runs(name, metrics)
    return {
        "runs": runs,
        "axis_runs": [{**dataclasses.asdict(r), "ci95_cm": list(r.ci95_cm)} for r in rows],
        "tally": tally(rows),
        "loo_runs": loo,
        "loo_over_runs": loo_over_runs(loo),
        "label_error_over_runs": label_errors_over_runs(every),
    }


def markdown(comparison: dict[str, Any]) -> str:
    """The comparison as a markdown table (one row per run and style) and a plain tally."""
    rows = [AxisRun(**{**r, "ci95_cm": tuple(r["ci95_cm"])}) for r in comparison["axis_runs"]]
    lines = [
        "Two-stage minus control, mean absolute CV error in cm, with the 95 % interval of the paired test; "
        f"**bold**: the interval is below zero; `obj`: the ANOVA p of the final offsets over the objects "
        f"(< {OBJECT_EFFECT_ALPHA}: they depend on the object); `pos`: the regression p of the final offsets on "
        f"the pose's x and y (< {POSITION_EFFECT_ALPHA}: they depend on where the object stood).",
        "",
        "| run | seed | style | x | y | z | lower on | novel success two-stage / control |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in comparison["runs"]:
        for style, success in run["novel_success"].items():
            mine = {r.axis: r for r in rows if r.run == run["run"] and r.style == style}
            cells = [_cell(mine.get(axis)) for axis in AXES]
            lower = sum(r.lower for r in mine.values())
            lines.append(
                f"| {run['run']} | {run['seed'] if run['seed'] is not None else '—'} | {style} | "
                + " | ".join(cells)
                + f" | {lower} of {len(mine)} | {success['two_stage']} / {success['control']} |"
            )
    counts = comparison["tally"]
    matters, flat = counts["object_matters"], counts["object_does_not_matter"]
    placed = counts["position_matters"]
    every = counts["lower_on_every_axis"]
    lines += [
        "",
        f"Over {counts['runs']} runs, two-stage is lower in {counts['lower']} of {counts['axis_runs']} axis-runs, "
        f"clearly lower in {counts['clearly_lower']}; the control is clearly lower in {counts['clearly_higher']}.",
        f"Where the final offsets depend on the object: lower in {matters['lower']} of {matters['axis_runs']}; "
        f"where they do not: {flat['lower']} of {flat['axis_runs']}.",
        f"Where they depend on where the object stood: lower in {placed['lower']} of {placed['axis_runs']}.",
        "Per axis: " + "; ".join(f"{name} {v['lower']} of {v['of']}" for name, v in counts["per_axis"].items()) + ".",
        "Below the control on every axis: " + (", ".join(every) if every else "no run") + ".",
    ]
    lines += _loo_markdown(comparison) + _curve_markdown(comparison) + _label_error_markdown(comparison)
    return "\n".join(lines) + "\n"


def _interval(ci95: Sequence[float] | None) -> str:
    return "—" if ci95 is None else f"{ci95[0]:+.2f} … {ci95[1]:+.2f}"


def _loo_markdown(comparison: dict[str, Any]) -> list[str]:
    """Leaving one object out, per run and over the runs: two-stage minus control per style and axis."""
    rows = comparison.get("loo_runs") or []
    if not rows:
        return []
    lines = [
        "",
        "Leaving one object out: two-stage minus control (cm; the mean over the held-out objects, the 95 % "
        "interval of the paired test over them; **bold**: below zero). Over the runs: their mean, with the "
        "95 % t-interval over the runs.",
        "",
        "| run | style | x | y | z |",
        "|---|---|---|---|---|",
    ]
    for run in comparison["runs"]:
        for style in run["novel_success"]:
            mine = {r["axis"]: r for r in rows if (r["run"], r["style"]) == (run["run"], style)}
            if mine:
                lines.append(f"| {run['run']} | {style} | " + " | ".join(_loo_cell(mine.get(a)) for a in AXES) + " |")
    over = comparison.get("loo_over_runs") or {}
    for style in sorted({key.split(" ")[0] for key in over}):
        cells = []
        for axis in AXES:
            found = over.get(f"{style} {axis}")
            cells.append(
                "—"
                if not found
                else f"{found['mean']:+.3f} ({_interval(found['ci95'])}; {found['clearly_lower']} of "
                f"{found['runs']} runs clearly lower)"
            )
        lines.append(f"| over the runs | {style} | " + " | ".join(cells) + " |")
    return lines


def _loo_cell(row: dict[str, Any] | None) -> str:
    if row is None:
        return "—"
    text = f"{row['mean']:+.3f} ({_interval(row['ci95'])})"
    return f"**{text}**" if row["ci95"][1] < 0 else text


def _curve_markdown(comparison: dict[str, Any]) -> list[str]:
    """Each run's learning curve: novel-object success per stage-2 training trials, with Wilson intervals."""
    lines = [
        "",
        "Learning curves: novel-object success after training on n stage-2 trials (95 % interval).",
        "",
        "| run | style | stage-2 trials | two-stage | control |",
        "|---|---|---|---|---|",
    ]
    points = 0
    for run in comparison["runs"]:
        for style, curve in (run.get("learning_curve") or {}).items():
            for point in curve:
                points += 1
                lines.append(
                    f"| {run['run']} | {style} | {point['stage2_trials']} | {rate_text(point.get('two_stage'))} | "
                    f"{rate_text(point.get('control'))} |"
                )
    return lines if points else []


def _label_error_markdown(comparison: dict[str, Any]) -> list[str]:
    """Each stage-1 strategy's label error against the caregiver's measured regions, averaged over runs."""
    errors = comparison.get("label_error_over_runs") or {}
    if not errors:
        return []
    lines = [
        "",
        "Stage-1 labels against the success regions the caregiver measured: mean absolute distance (cm), "
        "averaged over the runs that have it.",
        "",
        "| style | strategy | x | y | z | mean | runs | labels |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for style, strategies in errors.items():
        for strategy, found in strategies.items():
            lines.append(
                f"| {style} | {strategy} | "
                + " | ".join(f"{found[key]:.2f}" for key in (*AXES, "mean"))
                + f" | {found['runs']} | {found['labels']} |"
            )
    return lines


def _cell(row: AxisRun | None) -> str:
    if row is None:
        return "—"
    text = f"{row.difference_cm:+.3f} ({row.ci95_cm[0]:+.2f} … {row.ci95_cm[1]:+.2f})"
    if row.clearly_lower:
        text = f"**{text}**"
    text += "" if row.object_p is None else f" obj {row.object_p:.2g}"
    return text + ("" if row.position_p is None else f" pos {row.position_p:.2g}")


def _p(effect: dict[str, Any] | None) -> float | None:
    if not effect or effect.get("p") is None:
        return None
    return float(effect["p"])


def _successes(rate: dict[str, Any] | None) -> str:
    if not rate or not rate.get("n"):
        return "—"
    return f"{rate['successes']}/{rate['n']}"


def main(argv: list[str] | None = None) -> int:
    """``graspling compare RUN_FOLDER …``: two-stage against the control over several runs."""
    parser = argparse.ArgumentParser(prog="graspling compare", description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="finished run folders (each with metrics.json)")
    parser.add_argument("--json", action="store_true", help="the comparison as JSON")
    args = parser.parse_args(argv)
    try:
        comparison = compare(args.folders)
    except ValueError as error:
        print(f"graspling compare: {error}", file=sys.stderr)
        if args.json:
            print(json.dumps(error_document("bad_input", str(error))))
        return 2
    print(json.dumps(comparison, indent=2) if args.json else markdown(comparison), end="" if not args.json else "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
