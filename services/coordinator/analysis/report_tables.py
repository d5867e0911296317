"""The report's plain-text cells and the tables of what a new object costs: leaving one object out, the
learning curve with its intervals, and the stage-1 labels' distance from the measured success regions.

Markdown lines from metrics.json's figures (``report.py`` places them); nothing is computed here.
"""

from __future__ import annotations

import math
from typing import Any

from graspling.services.coordinator.analysis.statistics import Rate
from graspling.services.coordinator.experiment.plan import AXES

FAMILY_TITLES = {"stage1": "stage 1", "two_stage": "two-stage", "control": "control"}


def cm_text(value: float | None, digits: int = 3) -> str:
    """A number to ``digits`` decimals; a dash for None or NaN."""
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def rate_text(data: dict[str, Any] | None) -> str:
    """A success rate as ``87.5 % (35/40; 95 % CI 73.9–94.5 %)``; a dash without trials."""
    if not data or not data.get("n"):
        return "—"
    return Rate(int(data["successes"]), int(data["n"])).text()


def loo_rows(data: dict[str, Any]) -> list[str]:
    """Leaving one object out: each family's mean error over the held-out objects, two-stage minus control
    with its interval, and the objects that cost each family most."""
    loo = data.get("loo_cv_cm")
    if not loo:
        return []
    difference = loo.get("difference") or {}
    rows = [
        "### Leaving one object out",
        "",
        "Every trial of one training object held out per fold, one fold per object: the error on an object "
        "the models never saw (cm; the mean over the objects of each object's mean absolute error). Two-stage "
        "minus control is paired object by object, with the 95 % interval and p of the corrected resampled "
        't-test (docs/learner.md, "Leaving one object out").',
        "",
        "| axis | stage 1 | two-stage | control | two-stage − control | 95 % interval | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for axis in AXES:
        cells = [cm_text((loo.get(family) or {}).get(axis)) for family in FAMILY_TITLES]
        d = difference.get(axis)
        paired = ["—", "—", "—"] if not d else [f"{d['mean']:+.3f}", f"{d['ci95'][0]:+.3f} … {d['ci95'][1]:+.3f}"]
        if d:
            paired.append(f"{d['p']:.3g}")
        rows.append(f"| {axis.upper()} | " + " | ".join(cells + paired) + " |")
    worst = []
    for family, title in FAMILY_TITLES.items():
        per_object = (loo.get("per_object") or {}).get(family)
        if per_object:
            name = max(per_object, key=lambda obj: sum(per_object[obj].values()))
            mean = sum(per_object[name].values()) / len(AXES)
            worst.append(f"{title} {name} ({mean:.2f} cm over x, y, z)")
    if worst:
        rows += ["", "The object each family predicts worst when left out: " + "; ".join(worst) + "."]
    return rows + [""]


def learning_curve_rows(curve: list[dict[str, Any]]) -> list[str]:
    """Novel-object success per number of stage-2 training trials, two-stage beside control, with the
    Wilson 95 % intervals."""
    if not curve:
        return ["(no learning-curve points)"]
    rows = [
        "| stage-2 trials | two-stage success (95 % interval) | control success (95 % interval) |",
        "|---|---|---|",
    ]
    for point in curve:
        rows.append(
            f"| {point['stage2_trials']} | {rate_text(point.get('two_stage'))} | {rate_text(point.get('control'))} |"
        )
    return rows


def label_error_cell(errors: dict[str, Any] | None, strategy: str) -> str:
    """One strategy's stage-1 label error: the mean over x, y, z and each axis (cm), and how many labels."""
    if errors is None:
        return "— (no caregiver knowledge)"
    found = errors.get(strategy)
    if not found or found.get("mean") is None:
        return "—"
    text = f"{found['mean']:.2f} ({' / '.join(f'{found[axis]:.2f}' for axis in AXES)}; {found['n_labels']} labels"
    missing = found.get("n_without_centre", 0)
    return text + (f", {missing} without a measured centre)" if missing else ")")
