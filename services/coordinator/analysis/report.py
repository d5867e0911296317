"""The run's report: ``report.md`` with the thesis' tables beside this run's, and the figures as PNGs.

``write_report(folder, metrics)`` needs only the metrics dict (``metrics.json``), so a report can be
rebuilt from a finished run folder: ``python -m graspling.services.coordinator.analysis.report runs/<id>``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from graspling.services.coordinator.analysis.effects import OBJECT_EFFECT_ALPHA, POSITION_EFFECT_ALPHA  # noqa: E402
from graspling.services.coordinator.analysis.metrics import verdicts  # noqa: E402
from graspling.services.coordinator.analysis.report_tables import cm_text as _cm  # noqa: E402
from graspling.services.coordinator.analysis.report_tables import (  # noqa: E402
    label_error_cell,
    learning_curve_rows,
    loo_rows,
)
from graspling.services.coordinator.analysis.report_tables import rate_text as _rate  # noqa: E402
from graspling.services.coordinator.analysis.statistics import Rate  # noqa: E402
from graspling.services.coordinator.analysis.thesis import (  # noqa: E402
    THESIS_BEST_THRESHOLD,
    THESIS_CV_CM,
    THESIS_FEATURES,
    THESIS_SUCCESS,
)
from graspling.services.coordinator.experiment.plan import AXES  # noqa: E402

AXIS_COLOURS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
TABLE_NUMBERS = {"side": ("7.1", "7.2", "7.3"), "top": ("7.4", "7.5", "7.6")}
SWEEP_FIGURE = {"side": "7.2", "top": "7.3"}


def _moved(spread: dict[str, Any] | None) -> str:
    if not spread:
        return ""
    return (
        f" When the caregiver corrected, the reach had moved the object by a median of {spread['median']:.2f} cm "
        f"(90 % within {spread['p90']:.2f} cm, at most {spread['max']:.2f} cm; {spread['n']} corrections)."
    )


def _redrawn(count: int) -> str:
    if not count:
        return ""
    return f" ({count} of the poses new ones, drawn for poses given up without a grasp)"


def _refusals(count: int) -> str:
    if not count:
        return ""
    return (
        f" The caregiver refused {count} attempt{'s' if count != 1 else ''}: the reach had knocked the object away, "
        "so its offsets are no label and the pose was given up (a new one drawn, `stage2_redraws` allowing)."
    )


def _reach_refusals(count: int) -> str:
    if not count:
        return ""
    return (
        f" The arm refused {count} reach{'es' if count != 1 else ''} (unreachable): nothing moved, the caregiver "
        "had no hand to correct, and the pose was given up too."
    )


def _thesis_rate(style: str, condition: str) -> str:
    found = THESIS_SUCCESS.get(style, {}).get(condition)
    return "—" if found is None else Rate(*found).text()


# ------------------------------------------------------------------------------------------ figures


def figure_sweep(path: Path, style: str, sweep: list[dict[str, Any]]) -> bool:
    """Figures 7.2 / 7.3: CV error and the number of relevant features versus the relevancy threshold."""
    if not sweep:
        return False
    thresholds = [row["threshold"] for row in sweep]
    fig, (errors, counts) = plt.subplots(1, 2, figsize=(9, 3.4))
    for axis in AXES:
        errors.plot(
            thresholds,
            [row["error_cm"].get(axis, math.nan) for row in sweep],
            "o-",
            color=AXIS_COLOURS[axis],
            label=f"offset_{axis}",
        )
        counts.plot(
            thresholds,
            [row["features"].get(axis, math.nan) for row in sweep],
            "o-",
            color=AXIS_COLOURS[axis],
            label=f"offset_{axis}",
        )
    errors.axvline(THESIS_BEST_THRESHOLD, color="grey", ls=":", lw=1, label="thesis' best (0.04)")
    errors.set(xlabel="relevancy threshold", ylabel="CV error (cm)", title=f"{style}: error vs threshold")
    counts.set(xlabel="relevancy threshold", ylabel="relevant features", title=f"{style}: features vs threshold")
    errors.legend(fontsize=7)
    counts.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_correction(path: Path, style: str, sweep: dict[str, list[dict[str, Any]]]) -> bool:
    """Figure 7.6: the stage-2 correction along x (y) as the object leaves a stage-1 position along x (y)."""
    if not any(sweep.get(axis) for axis in ("x", "y")):
        return False
    fig, panels = plt.subplots(1, 2, figsize=(9, 3.4))
    for panel, axis in zip(panels, ("x", "y"), strict=True):
        points = sweep.get(axis, [])
        if not points:
            panel.set_visible(False)
            continue
        steps = list(range(1, len(points) + 1))
        panel.plot(
            steps,
            [p["mean_abs_correction_cm"] for p in points],
            "o-",
            color=AXIS_COLOURS[axis],
            label=f"|correction {axis}|",
        )
        panel.plot(
            steps, [p["mean_correction_norm_cm"] for p in points], "s--", color="grey", lw=1, label="|correction| (3-D)"
        )
        panel.set_xticks(
            steps, [f"{i}\n{p['position_m']:+.2f} m" for i, p in zip(steps, points, strict=True)], fontsize=7
        )
        panel.set(
            xlabel=f"position along {axis} (1 = the stage-1 position)",
            ylabel="correction (cm)",
            title=f"{style}: correction in {axis}",
        )
        panel.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _bar(fraction: float) -> float:
    """An error bar's length in percent: a Wilson bound at 100 % can sit a rounding error past the rate,
    and matplotlib refuses a negative length."""
    return max(0.0, 100 * fraction)


def figure_learning_curve(path: Path, style: str, curve: list[dict[str, Any]]) -> bool:
    """Novel-object success versus stage-2 training trials, two-stage against control, Wilson bars."""
    if not curve:
        return False
    fig, panel = plt.subplots(figsize=(5.5, 3.4))
    for name, colour in (("two_stage", "tab:blue"), ("control", "tab:orange")):
        xs, ys, lows, highs = [], [], [], []
        for point in curve:
            data = point.get(name)
            if not data or not data.get("n"):
                continue
            xs.append(point["stage2_trials"])
            ys.append(100 * data["rate"])
            lows.append(_bar(data["rate"] - data["ci95"][0]))
            highs.append(_bar(data["ci95"][1] - data["rate"]))
        if xs:
            panel.errorbar(xs, ys, yerr=[lows, highs], fmt="o-", capsize=3, color=colour, label=name.replace("_", "-"))
    panel.set(
        xlabel="stage-2 training trials",
        ylabel="novel-object success (%)",
        ylim=(0, 105),
        title=f"{style}: learning curve",
    )
    panel.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_success(path: Path, style: str, data: dict[str, Any]) -> bool:
    """Success rates of every test condition with their Wilson 95 % intervals."""
    conditions = [
        ("stage-1 only\n(fixed pos.)", data.get("stage1_fixed_success")),
        ("two-stage", data.get("novel_success")),
        ("control", data.get("control_success")),
        ("hand-coded", data.get("handcoded_success")),
    ]
    bars: list[tuple[str, dict[str, Any]]] = [(label, d) for label, d in conditions if d and d.get("n")]
    if not bars:
        return False
    fig, panel = plt.subplots(figsize=(5.5, 3.4))
    rates = [100 * d["rate"] for _, d in bars]
    errors = [[_bar(d["rate"] - d["ci95"][0]) for _, d in bars], [_bar(d["ci95"][1] - d["rate"]) for _, d in bars]]
    colours = ["tab:grey", "tab:blue", "tab:orange", "tab:red"][: len(bars)]
    panel.bar(range(len(bars)), rates, yerr=errors, capsize=4, color=colours)
    panel.set_xticks(range(len(bars)), [label for label, _ in bars], fontsize=8)
    panel.set(ylabel="success (%)", ylim=(0, 105), title=f"{style}: novel objects")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure_exploration(path: Path, style: str, exploration: dict[str, Any]) -> bool:
    """Stage-1 attempts until the first success, per object and position, for each strategy."""
    if not exploration:
        return False
    fig, panel = plt.subplots(figsize=(5.5, 3.4))
    for name, data in exploration.items():
        tries = sorted(t for t in data["attempts_to_first_success"] if t is not None)
        if tries:
            panel.step(
                tries,
                [i / len(data["attempts_to_first_success"]) for i in range(1, len(tries) + 1)],
                where="post",
                label=f"{name} ({_cm(data['attempts_per_success'], 2)} attempts/success)",
            )
    panel.set(
        xlabel="attempts",
        ylabel="share of object-positions with a success",
        title=f"{style}: stage-1 exploration",
        ylim=(0, 1.05),
    )
    panel.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# ------------------------------------------------------------------------------------------- report


def _difference_rows(style: str, data: dict[str, Any]) -> list[str]:
    """Two-stage minus control per axis, beside the thesis' difference of means, with the paired test."""
    difference = data.get("cv_difference_cm")
    if not difference:
        return []
    thesis = THESIS_CV_CM[style]
    rows = [
        "Two-stage minus control, paired over the same folds (negative: two-stage lower; 95 % interval and p "
        "of the corrected resampled t-test, docs/learner.md):",
        "",
        "| axis | thesis | this run | 95 % interval | p |",
        "|---|---|---|---|---|",
    ]
    for axis in AXES:
        d = difference[axis]
        rows.append(
            f"| {axis.upper()} | {thesis['two_stage'][axis][0] - thesis['control'][axis][0]:+.4f} | "
            f"{d['mean']:+.3f} | {d['ci95'][0]:+.3f} … {d['ci95'][1]:+.3f} | {d['p']:.3g} |"
        )
    return rows + [""]


def _object_effect_rows(data: dict[str, Any]) -> list[str]:
    """Whether the labels depend on the object per axis (one-way ANOVA): where the final offsets do not,
    the two families have nothing object-specific to learn and their difference above is noise."""
    effect = data.get("object_effect") or {}
    finals, stage1 = effect.get("stage2_final"), effect.get("stage1")
    if not finals:
        return []

    def cell(part: dict[str, Any] | None, axis: str) -> str:
        values = (part or {}).get(axis) or {}
        if values.get("p") is None:
            return "— (constant)" if part else "—"
        return f"{values['p']:.2g} ({values['eta2']:.2f})"

    rows = [
        f"Do the labels depend on the object? One-way ANOVA over the training objects "
        f"({(stage1 or {}).get('objects', 0)} in stage 1, {finals['objects']} with a held stage-2 attempt): p, "
        "and in brackets the share of the labels' variance between objects (η²). Where the final offsets "
        f"do not (p ≥ {OBJECT_EFFECT_ALPHA}), stage 1 has nothing object-specific to pass on, and two-stage "
        "and control differ by noise.",
        "",
        "| axis | stage-1 labels | stage-2 final offsets |",
        "|---|---|---|",
    ]
    rows += [f"| {axis.upper()} | {cell(stage1, axis)} | {cell(finals, axis)} |" for axis in AXES]
    return rows + [""]


def _position_effect_rows(data: dict[str, Any]) -> list[str]:
    """Whether the labels depend on where the object stood per axis (a linear regression on the pose's x
    and y): what a model could learn from the position features rather than from the object."""
    effect = data.get("position_effect") or {}
    finals, stage1 = effect.get("stage2_final"), effect.get("stage1")
    if not finals and not stage1:
        return []

    def cell(part: dict[str, Any] | None, axis: str) -> str:
        values = (part or {}).get(axis) or {}
        if values.get("p") is None:
            return "— (constant)" if part else "— (not testable)"
        return f"{values['p']:.2g} ({values['r2']:.2f})"

    rows = [
        "Do the labels depend on where the object stood? A linear regression of each axis' labels on the "
        "pose's x and y, F-tested (at stage 1's two fixed positions it is a two-group test): p, and in brackets "
        f"R², the share of the labels' variance the position explains; p < {POSITION_EFFECT_ALPHA}: they follow "
        "the position.",
        "",
        "| axis | stage-1 labels | stage-2 final offsets |",
        "|---|---|---|",
    ]
    rows += [f"| {axis.upper()} | {cell(stage1, axis)} | {cell(finals, axis)} |" for axis in AXES]
    return rows + [""]


def _cv_rows(style: str, data: dict[str, Any], family: str) -> list[str]:
    table = (data.get("cv_tables_cm") or {}).get(family)
    thesis = THESIS_CV_CM[style][family]
    rows = []
    for axis in AXES:
        ours = (table or {}).get(axis, {})
        rows.append(
            f"| {axis.upper()} | {thesis[axis][0]:.4f} | {thesis[axis][1]:.4f} | "
            f"{_cm(ours.get('mean'))} | {_cm(ours.get('std'))} |"
        )
    return rows


def _features_section(style: str, data: dict[str, Any], stage: str) -> list[str]:
    lines = [
        "| thesis feature | X | Y | Z | | this run's feature | X | Y | Z |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    thesis = THESIS_FEATURES[style][stage]
    ours = data.get("features", {}).get(stage, [])
    for index in range(max(len(thesis), len(ours))):
        left = ["", "", "", ""]
        if index < len(thesis):
            name, weights = thesis[index]
            left = [f"*{name}*"] + [_cm(w, 4) if w is not None else "–" for w in weights]
        right = ["", "", "", ""]
        if index < len(ours):
            weights = ours[index]["weights"]
            right = [f"`{ours[index]['feature']}`"] + [_cm(w, 4) if w is not None else "–" for w in weights]
        lines.append("| " + " | ".join(left) + " | | " + " | ".join(right) + " |")
    return lines


def _style_section(style: str, data: dict[str, Any], figures: dict[str, str]) -> list[str]:
    """One style's part of the report: its tables beside the thesis', its figures and its counts."""
    lines = [f"## {style.capitalize()} grasp", ""]
    lines += _success_section(style, data, figures)
    lines += _tables_section(style, data)
    lines += _figures_section(style, data, figures)
    lines += _exploration_section(data, figures)
    lines += _stage2_section(data)
    lines += _trials_section(data)
    return lines + [""]


def _success_section(style: str, data: dict[str, Any], figures: dict[str, str]) -> list[str]:
    """The success rates of every test condition beside the thesis', and how far touch agreed with the truth."""
    lines = [
        "### Success rates",
        "",
        "| test | thesis | this run |",
        "|---|---|---|",
        f"| stage-1 only, novel objects at the fixed positions (§7.2.2) | {_thesis_rate(style, 'stage1-only')} | "
        f"{_rate(data.get('stage1_fixed_success'))} |",
        f"| two-stage, novel objects at random positions | {_thesis_rate(style, 'two-stage')} | "
        f"{_rate(data.get('novel_success'))} |",
        f"| control group, same objects and poses | — | {_rate(data.get('control_success'))} |",
        f"| hand-coded behaviour, zero offsets (§7.6), same objects and poses | — | "
        f"{_rate(data.get('handcoded_success'))} |",
        f"| two-stage, the robot's tactile verdict | — | {_rate(data.get('novel_success_tactile'))} |",
        "",
    ]
    agreement = data.get("verdict_agreement")
    lines += [
        f"Success counts the ground truth (the object rose with the hand); the tactile verdict, all a real "
        f"robot has, agreed with it in {_cm(100 * agreement, 1) if agreement is not None else '—'} % of the "
        f"{data.get('verdict_agreement_n', 0)} attempts that lifted.",
        "",
    ]
    if "success" in figures:
        lines += [f"![success rates]({figures['success']})", ""]
    return lines


def _tables_section(style: str, data: dict[str, Any]) -> list[str]:
    """Tables 7.1-7.6: the relevant features, the CV errors of stage 1, two-stage and control, and the
    tests of their difference and of the labels' dependence on object and position."""
    t_feat, t_s1, t_two = TABLE_NUMBERS[style]
    lines = (
        [f"### Table {t_feat}: relevant features and their ReliefF weights", "", "(a) stage 1", ""]
        + _features_section(style, data, "stage1")
        + ["", "(b) stage 2", ""]
    )
    lines += _features_section(style, data, "stage2") + [""]
    settings = data.get("cv_settings", {})
    for number, family, title in ((t_s1, "stage1", "stage-1 only"), (t_two, "two_stage", "overall (two-stage)")):
        info = settings.get(family) or {}
        lines += [
            f"### Table {number}: CV errors of predicting offsets, {title} (cm)",
            "",
            f"{info.get('folds', '?')}-fold, {info.get('repeats', '?')} repeats on {info.get('n_trials', '?')} "
            f"trials (the thesis: 3-fold, 500 repeats).",
            "",
            "| axis | thesis μ | thesis σ | this run μ | this run σ |",
            "|---|---|---|---|---|",
        ]
        lines += _cv_rows(style, data, family) + [""]
        if family == "two_stage":
            lines += [
                "The control group (one GPR per axis on the stage-2 data, without the stage-1 prediction):",
                "",
                "| axis | thesis μ | thesis σ | this run μ | this run σ |",
                "|---|---|---|---|---|",
            ]
            lines += _cv_rows(style, data, "control") + [""]
            lines += _difference_rows(style, data)
            lines += _object_effect_rows(data)
            lines += _position_effect_rows(data)
            lines += loo_rows(data)
    return lines


def _figures_section(style: str, data: dict[str, Any], figures: dict[str, str]) -> list[str]:
    """Figures 7.2/7.3 (the relevancy threshold), 7.6 (the correction sweep) and the learning curve."""
    lines = [f"### Figure {SWEEP_FIGURE[style]}: relevancy threshold", ""]
    if "sweep" in figures:
        best = data.get("best_threshold")
        lines += [
            f"![threshold sweep]({figures['sweep']})",
            "",
            f"Lowest mean error at threshold {_cm(best, 2)} (the thesis: {THESIS_BEST_THRESHOLD}).",
        ]
    else:
        lines += ["(the sweep did not run)"]
    lines += ["", "### Figure 7.6: the stage-2 correction versus distance from the stage-1 positions", ""]
    if "correction" in figures:
        lines += [f"![correction sweep]({figures['correction']})", ""]
        for axis, points in data.get("correction_sweep", {}).items():
            values = ", ".join(f"{p['mean_abs_correction_cm']:.2f}" for p in points)
            lines.append(f"- along {axis}: mean |correction {axis}| = {values} cm")
    else:
        lines += ["(the sweep did not run)"]
    lines += ["", "### Learning curve", ""]
    if "curve" in figures:
        lines += [f"![learning curve]({figures['curve']})", ""]
    return lines + learning_curve_rows(data.get("learning_curve", []))


def _exploration_section(data: dict[str, Any], figures: dict[str, str]) -> list[str]:
    """Stage 1's exploration strategies side by side: attempts per success, and how far each one's labels
    sit from the success regions the caregiver measured (cm: the mean of x, y, z, then each axis)."""
    exploration = data.get("stage1_exploration", {})
    errors = data.get("stage1_label_error_cm")
    lines = [
        "",
        "### Stage-1 exploration strategies",
        "",
        "| strategy | attempts | successes | attempts per success | object-positions without a success "
        "| label error, cm (x / y / z) |",
        "|---|---|---|---|---|---|",
    ]
    for name, info in exploration.items():
        lines.append(
            f"| {name} | {info['attempts']} | {info['successes']} | {_cm(info['attempts_per_success'], 2)} | "
            f"{info['pairs_without_success']} of {info['pairs']} | {label_error_cell(errors, name)} |"
        )
    if "exploration" in figures:
        lines += ["", f"![exploration]({figures['exploration']})"]
    return lines


def _stage2_section(data: dict[str, Any]) -> list[str]:
    """Stage 2 in one paragraph: poses, attempts, held grasps, corrections and refusals."""
    stage2 = data.get("stage2", {})
    if not stage2:
        return []
    mean = stage2.get("mean_abs_correction_cm") or {}
    return [
        "",
        "### Stage 2",
        "",
        f"{stage2.get('poses', 0)} poses, {stage2.get('attempts', 0)} attempts, a grasp held at "
        f"{stage2.get('poses_held', 0)} poses"
        + _redrawn(stage2.get("poses_redrawn", 0))
        + "; the first correction held "
        f"in {_rate(stage2.get('first_correction_success'))}; mean |correction| "
        + ", ".join(f"{axis} {_cm(mean.get(axis), 2)} cm" for axis in AXES)
        + "."
        + _moved(stage2.get("object_moved_cm"))
        + _refusals(stage2.get("caregiver_refused", 0))
        + _reach_refusals(stage2.get("reach_refused", 0)),
    ]


def _trials_section(data: dict[str, Any]) -> list[str]:
    """The attempts by stage and condition, folded away."""
    trials = data.get("trials", {})
    if not trials:
        return []
    lines = [
        "",
        "<details><summary>attempts by stage and condition</summary>",
        "",
        "| stage/condition | attempts |",
        "|---|---|",
    ]
    return lines + [f"| {name} | {count} |" for name, count in trials.items()] + ["", "</details>"]


def _knowledge_lines(knowledge: dict[str, Any] | None) -> list[str]:
    """What the caregiver went by: the shipped scan of icub-sim's objects, an earlier scan of this
    catalog, or one this run made (docs/caregiver.md, "The person's knowledge")."""
    if not knowledge:
        return []
    said = {
        "shipped": "caregiver-sim's own measured success regions of icub-sim's objects",
        "cached": "the success regions an earlier run scanned of this catalog's objects",
        "scanned": "the success regions this run scanned of the catalog's objects first "
        f"({_cm(knowledge.get('scan_s'), 0)} s)",
    }.get(str(knowledge.get("how")), str(knowledge.get("how")))
    return [f"The caregiver went by {said}: `{knowledge.get('path')}`.", ""]


def write_report(folder: Path, metrics: dict[str, Any]) -> Path:
    """Write report.md and its PNG figures into ``folder``; returns the report's path."""
    folder.mkdir(parents=True, exist_ok=True)
    styles = metrics.get("styles", {})
    config_name = metrics.get("config", {}).get("name", "?")
    lines = [f"# graspling experiment `{metrics.get('run_id', '?')}` — config `{config_name}`", ""]
    wall = metrics.get("wall_s")
    lines += [
        f"Wall time {_cm(wall, 0)} s on {len(metrics.get('robots', []))} simulated robot(s); styles "
        f"{', '.join(styles) or '—'}; {metrics.get('retried_trials', 0)} attempts redone after a service "
        "was lost.",
        "",
        *_knowledge_lines(metrics.get("caregiver_knowledge")),
    ]
    checks = verdicts(styles, metrics)
    if checks:
        lines += ["## The figures, plainly", ""] + [f"- {line}" for line in checks] + [""]
    for style, data in styles.items():
        figures: dict[str, str] = {}
        makers: list[tuple[str, Callable[[Path, str, Any], bool], Any]] = [
            ("success", figure_success, data),
            ("sweep", figure_sweep, data.get("threshold_sweep", [])),
            ("correction", figure_correction, data.get("correction_sweep", {})),
            ("curve", figure_learning_curve, data.get("learning_curve", [])),
            ("exploration", figure_exploration, data.get("stage1_exploration", {})),
        ]
        for name, make, shown in makers:
            filename = f"{name}_{style}.png"
            if make(folder / filename, style, shown):
                figures[name] = filename
        lines += _style_section(style, data, figures)
    config = metrics.get("config", {})
    if config:
        lines += ["## Config", "", "```json", json.dumps(config, indent=1, default=str), "```", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: list[str] | None = None) -> int:
    """Rebuild report.md and the figures of a run folder from its metrics.json."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m graspling.services.coordinator.analysis.report RUN_FOLDER", file=sys.stderr)
        return 2
    folder = Path(args[0])
    metrics = json.loads((folder / "metrics.json").read_text())
    print(write_report(folder, metrics))
    return 0


if __name__ == "__main__":
    sys.exit(main())
