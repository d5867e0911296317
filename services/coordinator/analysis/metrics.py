"""metrics.json's analysis of chapter 7, per style, from a run's journal — success rates per condition,
the CV tables and their difference, the relevant features, the threshold sweep, stage 1's exploration,
stage 2's corrections, the correction sweep, the learning curve and the effect tests — and the
done-criteria read from it (``verdicts``).

Everything here is a pure function of journaled records and step replies (no bus, no robot), so the
report of a finished run can be rebuilt from its folder alone. The statistics live in ``statistics``
and ``effects``, the thesis' own numbers in ``thesis``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from graspling.services.coordinator.analysis.effects import (
    OBJECT_EFFECT_ALPHA,
    POSITION_EFFECT_ALPHA,
    object_effect,
    position_effect,
)
from graspling.services.coordinator.analysis.held_out import (
    LOO_FAMILIES,
    loo_cv,
    stage1_label_error,
    strategy_conditions,
)
from graspling.services.coordinator.analysis.statistics import (
    Rate,
    best_threshold,
    cv_means,
    cv_table,
    feature_table,
    paired_cv_difference,
    rate_of,
    sweep_table,
)
from graspling.services.coordinator.experiment.plan import (
    AXES,
    ExperimentConfig,
    distance_to_fixed,
    is_redraw,
    sweep_positions,
)
from graspling.shared.caregiver_knowledge import Knowledge
from graspling.shared.messages import TrialRecord

# ----------------------------------------------------------------------------------- the analysis


def by(records: Iterable[TrialRecord], **match: Any) -> list[TrialRecord]:
    """The records whose fields equal every ``match`` value."""
    return [r for r in records if all(getattr(r, key) == value for key, value in match.items())]


def stage1_exploration(records: Sequence[TrialRecord], style: str, strategies: Sequence[str]) -> dict[str, Any]:
    """Attempts per success of each strategy (its tries, probes and label reaches alike), and each
    strategy's running count for the figure."""
    out: dict[str, Any] = {}
    for strategy in strategies:
        conditions = strategy_conditions(strategy)
        rows = [r for r in records if r.style == style and r.stage == "stage1" and r.condition in conditions]
        successes = sum(bool(r.tactile_success) for r in rows)
        per_group: dict[str, list[bool]] = defaultdict(list)
        for record in sorted(rows, key=lambda r: r.trial_key):
            per_group[record.trial_key.rsplit("/", 1)[0]].append(bool(record.tactile_success))
        out[strategy] = {
            "attempts": len(rows),
            "successes": successes,
            "attempts_per_success": (len(rows) / successes) if successes else None,
            "pairs": len(per_group),
            "pairs_without_success": sum(1 for outcomes in per_group.values() if not any(outcomes)),
            "attempts_to_first_success": [
                outcomes.index(True) + 1 if True in outcomes else None for outcomes in per_group.values()
            ],
        }
    return out


def correction_sweep(
    records: Sequence[TrialRecord], style: str, config: ExperimentConfig
) -> dict[str, list[dict[str, Any]]]:
    """Figure 7.6: mean |correction| along an axis at each position of that axis' line (cm)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for axis_index, axis in enumerate(("x", "y")):
        rows = [
            r
            for r in records
            if r.style == style and r.condition == f"correction-sweep-{axis}" and r.correction is not None
        ]
        by_position: dict[float, list[TrialRecord]] = defaultdict(list)
        for record in rows:
            by_position[round(float(record.pose[axis_index]), 4)].append(record)
        line = [round(point[axis_index], 4) for point in sweep_positions(config)[axis]]
        order = [p for p in line if p in by_position] + sorted(p for p in by_position if p not in line)
        points = []
        for position in order:  # from the stage-1 position outwards
            group = by_position[position]
            corrections = [r.correction for r in group if r.correction is not None]  # all: rows were corrected
            magnitudes = [abs(float(c[axis_index])) * 100 for c in corrections]
            norms = [float(np.linalg.norm(c)) * 100 for c in corrections]
            x, y = float(group[0].pose[0]), float(group[0].pose[1])
            points.append(
                {
                    "position_m": position,
                    "distance_cm": 100 * distance_to_fixed(config, x, y),
                    "mean_abs_correction_cm": float(np.mean(magnitudes)),
                    "mean_correction_norm_cm": float(np.mean(norms)),
                    "n": len(group),
                    "success": rate_of(group).as_dict(),
                }
            )
        out[axis] = points
    return out


def stage2_summary(records: Sequence[TrialRecord], style: str, run_id: str) -> dict[str, Any]:
    rows = [r for r in records if r.style == style and r.stage == "stage2" and r.run_id == run_id]
    first = [r for r in rows if r.trial_key.endswith("/0")]
    poses = {r.trial_key.rsplit("/", 1)[0] for r in rows}
    held = {r.trial_key.rsplit("/", 1)[0] for r in rows if r.tactile_success}
    # only attempts whose hand was corrected: a refused reach or a caregiver's refusal (the reach had
    # knocked the object away) carries a zero correction that is no correction
    corrections = (
        np.array(
            [
                r.correction
                for r in rows
                if r.correction is not None
                and not (r.tactile_summary.get("refused") or r.tactile_summary.get("caregiver_refused"))
            ]
        ).reshape(-1, 3)
        * 100
    )
    predictions = np.array([r.stage1_prediction for r in rows if r.stage1_prediction is not None]).reshape(-1, 3) * 100
    finals = (
        np.array(
            [np.add(r.offset, r.correction) for r in rows if r.tactile_success and r.correction is not None]
        ).reshape(-1, 3)
        * 100
    )
    return {
        "poses": len(poses),
        "attempts": len(rows),
        "poses_held": len(held),
        # new poses drawn for poses given up without a grasp (ExperimentConfig.stage2_redraws)
        "poses_redrawn": sum(1 for pose in poses if is_redraw(pose.rsplit("/", 1)[-1])),
        "first_correction_success": rate_of(first, tactile=True).as_dict(),
        "caregiver_refused": sum(1 for r in rows if r.tactile_summary.get("caregiver_refused")),
        # reaches the arm refused (unreachable: e.g. the hand would go into the table); never corrected
        "reach_refused": sum(1 for r in rows if r.tactile_summary.get("refused")),
        # how far the reach had moved the object when the caregiver corrected (farther than the caregiver's
        # knocked_m, it refuses): what the refusal threshold cuts into
        "object_moved_cm": _spread(
            [100 * r.tactile_summary["object_moved_m"] for r in rows if "object_moved_m" in r.tactile_summary]
        ),
        "mean_abs_correction_cm": (
            {axis: float(np.mean(np.abs(corrections[:, i]))) for i, axis in enumerate(AXES)}
            if len(corrections)
            else None
        ),
        # how much the stage-1 input of the stage-2 models varies: near 0, it tells them little
        "stage1_prediction_sd_cm": (
            {axis: float(np.std(predictions[:, i])) for i, axis in enumerate(AXES)} if len(predictions) else None
        ),
        # how much the final offsets (what two-stage and control predict in CV) vary: near 0, neither
        # model has anything to learn on that axis and their errors differ by noise
        "final_offset_sd_cm": (
            {axis: float(np.std(finals[:, i])) for i, axis in enumerate(AXES)} if len(finals) else None
        ),
    }


def verdict_agreement(records: Sequence[TrialRecord]) -> Rate:
    """How often the tactile verdict matched the ground truth, over attempts that lifted (sim only)."""
    rows = [
        r
        for r in records
        if r.true_success is not None and not any(name.startswith("refused") for name in r.tactile_summary)
    ]
    return Rate(sum(bool(r.tactile_success) == bool(r.true_success) for r in rows), len(rows))


def learning_curve(
    records: Sequence[TrialRecord], style: str, run_id: str, config: ExperimentConfig, n_stage2_full: int
) -> list[dict[str, Any]]:
    """Novel-object success versus the number of stage-2 training trials, two-stage and control."""
    points = []
    for size in config.curve_sizes:
        curve_run = f"{run_id}.curve-{size}"
        rows = [r for r in records if r.run_id == curve_run and r.style == style and r.stage == "test"]
        if rows:
            points.append(
                {
                    "stage2_trials": size,
                    "two_stage": rate_of(by(rows, condition="two-stage")).as_dict(),
                    "control": rate_of(by(rows, condition="control")).as_dict(),
                }
            )
    main = [r for r in records if r.run_id == run_id and r.style == style and r.stage == "test"]
    if by(main, condition="two-stage"):
        points.append(
            {
                "stage2_trials": n_stage2_full,
                "two_stage": rate_of(by(main, condition="two-stage")).as_dict(),
                "control": rate_of(by(main, condition="control")).as_dict(),
            }
        )
    return sorted(points, key=lambda p: p["stage2_trials"])


def analyse(
    records: Sequence[TrialRecord],
    steps: dict[str, Any],
    config: ExperimentConfig,
    run_id: str,
    styles: Sequence[str],
    knowledge: Knowledge | None = None,
) -> dict[str, Any]:
    """metrics.json's ``styles`` part: everything the report shows, per style. ``knowledge``: the success
    regions the caregiver measured, to score the stage-1 labels by (None: ``stage1_label_error_cm`` null)."""
    out: dict[str, Any] = {}
    names = ("stage1", "two_stage", "control", "sweep") + tuple(f"loo_{family}" for family in LOO_FAMILIES)
    for style in styles:
        main = [r for r in records if r.run_id == run_id and r.style == style]
        tests = by(main, stage="test")
        evaluations = {name: steps.get(f"{style}/evaluate/{name}") for name in names}
        trains = {stage: steps.get(f"{style}/train/{stage}") for stage in ("stage1", "stage2", "control")}
        exploration = stage1_exploration(records, style, config.exploration)
        stage2 = stage2_summary(records, style, run_id)
        sweep = sweep_table(evaluations["sweep"])
        style_records = [r for r in records if r.style == style]
        agreement = verdict_agreement(style_records)
        out[style] = {
            "stage1_cv_cm": cv_means(evaluations["stage1"]),
            "two_stage_cv_cm": cv_means(evaluations["two_stage"]),
            "control_cv_cm": cv_means(evaluations["control"]),
            # two-stage minus control per axis (negative: two-stage lower), paired over the same folds
            "cv_difference_cm": paired_cv_difference(evaluations["two_stage"], evaluations["control"]),
            "cv_tables_cm": {name: cv_table(evaluations[name]) for name in ("stage1", "two_stage", "control")},
            # leaving one object out: what a new object costs each family, two-stage minus control over objects
            "loo_cv_cm": loo_cv(evaluations),
            "cv_settings": {
                name: (
                    {
                        "folds": reply.folds,
                        "repeats": reply.repeats,
                        "n_trials": reply.n_trials,
                        "seconds": reply.seconds,
                    }
                    if reply is not None
                    else None
                )
                for name, reply in evaluations.items()
            },
            "novel_success": rate_of(by(tests, condition="two-stage")).as_dict(),
            "control_success": rate_of(by(tests, condition="control")).as_dict(),
            "handcoded_success": rate_of(by(tests, condition="hand-coded")).as_dict(),
            "stage1_fixed_success": rate_of(by(tests, condition="stage1-only")).as_dict(),
            "novel_success_tactile": rate_of(by(tests, condition="two-stage"), tactile=True).as_dict(),
            "stage1_attempts_per_success": {name: data["attempts_per_success"] for name, data in exploration.items()},
            "stage1_exploration": exploration,
            "stage1_label_error_cm": stage1_label_error(records, style, config.exploration, knowledge),
            "stage2": stage2,
            "object_effect": object_effect(records, style, run_id),
            "position_effect": position_effect(records, style, run_id),
            "verdict_agreement": agreement.rate,
            "verdict_agreement_n": agreement.n,
            "features": {
                stage: [{"feature": name, "weights": weights} for name, weights in feature_table(reply)]
                for stage, reply in trains.items()
            },
            "threshold_sweep": sweep,
            "best_threshold": best_threshold(sweep),
            "correction_sweep": correction_sweep(main, style, config),
            "learning_curve": learning_curve(records, style, run_id, config, stage2["attempts"]),
            "trials": _counts(style_records, run_id),
        }
    return out


def _spread(values: Sequence[float]) -> dict[str, float | int] | None:
    """n, median, 90th percentile and maximum of some magnitudes; None without any."""
    if not values:
        return None
    data = np.asarray(values, dtype=float)
    return {
        "n": len(data),
        "median": float(np.median(data)),
        "p90": float(np.percentile(data, 90)),
        "max": float(data.max()),
    }


def _counts(records: Sequence[TrialRecord], run_id: str) -> dict[str, int]:
    """Attempts per stage/condition; those of sibling runs (learning-curve points) prefixed by their suffix."""
    counts: dict[str, int] = defaultdict(int)
    for record in records:
        sibling = (
            record.run_id[len(run_id) + 1 :] if record.run_id != run_id and "explore-" not in record.run_id else ""
        )
        counts[f"{sibling + '/' if sibling else ''}{record.stage}/{record.condition}"] += 1
    return dict(sorted(counts.items()))


THESIS_WALL_TARGET_S = 600.0  # the thesis config, both styles, on a 2-core machine
# two-stage novel-object success the faithful lab aims at, per style over >= 50 trials (the thesis: 87.5 %)
NOVEL_SUCCESS_TARGET = 0.90


def verdicts(metrics: dict[str, Any], run: dict[str, Any] | None = None) -> list[str]:
    """The done-criteria, checked plainly, one sentence each: per style from ``metrics`` (metrics.json's
    ``styles``); the run's wall time too when ``run`` (the whole metrics.json) is of the thesis config
    with both styles."""
    lines = []
    if run is not None and run.get("config", {}).get("name") == "thesis" and set(metrics) == {"side", "top"}:
        wall = float(run.get("wall_s", 0.0))
        lines.append(
            f"the thesis config, both styles, took {wall / 60:.1f} min on {len(run.get('robots', []))} "
            f"simulated robot(s) — {'within' if wall <= THESIS_WALL_TARGET_S else 'NOT within'} the "
            f"target of {THESIS_WALL_TARGET_S / 60:.0f} min."
        )
    for style, data in metrics.items():
        novel = data["novel_success"]
        if novel["n"]:
            ok = novel["rate"] >= NOVEL_SUCCESS_TARGET and novel["n"] >= 50
            lines.append(
                f"{style}: two-stage novel-object success {100 * novel['rate']:.1f} % over {novel['n']} "
                f"trials — {'meets' if ok else 'does NOT meet'} the target of >= "
                f"{100 * NOVEL_SUCCESS_TARGET:.0f} % over >= 50."
            )
        two, control = data["two_stage_cv_cm"], data["control_cv_cm"]
        if two and control:
            below = [axis for axis in AXES if two.get(axis, math.inf) < control.get(axis, -math.inf)]
            missed = [axis for axis in AXES if axis not in below]
            stage2 = data.get("stage2") or {}
            spread, finals = stage2.get("stage1_prediction_sd_cm"), stage2.get("final_offset_sd_cm")
            why = ""
            if missed:
                why = (
                    " Two-stage on "
                    + "; on ".join(
                        f"{axis} is {two.get(axis, math.nan):.3f} cm against {control.get(axis, math.nan):.3f} cm"
                        for axis in missed
                    )
                    + "."
                )
            if missed and finals:
                why += (
                    f" The final offsets both predict vary by "
                    f"{' / '.join(f'{finals[axis]:.2f}' for axis in AXES)} cm (sd, x / y / z)."
                )
            effect = (data.get("object_effect") or {}).get("stage2_final")
            if missed and effect:
                why += " " + _object_effect_sentence(effect, (data.get("object_effect") or {}).get("stage1"), missed)
            by_position = (data.get("position_effect") or {}).get("stage2_final")
            if missed and by_position:
                why += " " + _position_effect_sentence(by_position, missed)
            if missed and spread:
                why += (
                    f" The stage-1 predictions over the stage-2 attempts vary by only "
                    f"{' / '.join(f'{spread[axis]:.2f}' for axis in AXES)} cm (sd, x / y / z); see "
                    f'docs/experiment.md, "Two-stage against the control group".'
                )
            difference = data.get("cv_difference_cm")
            if difference:
                clear = [axis for axis in AXES if difference[axis]["ci95"][1] < 0]
                why += (
                    " Two-stage minus control, with the 95 % interval of the corrected resampled t-test: "
                    + "; ".join(
                        f"{axis} {difference[axis]['mean']:+.3f} cm ({difference[axis]['ci95'][0]:+.3f}"
                        f" … {difference[axis]['ci95'][1]:+.3f})"
                        for axis in AXES
                    )
                    + f" — clearly lower on {', '.join(clear) if clear else 'no axis'}."
                )
            lines.append(
                f"{style}: two-stage CV error is below the control's on "
                f"{', '.join(below) if below else 'no axis'}"
                f"{' (every axis)' if len(below) == 3 else ' — NOT on every axis'}.{why}"
            )
    return lines


def _object_effect_sentence(finals: dict[str, Any], stage1: dict[str, Any] | None, axes: Sequence[str]) -> str:
    """What the one-way ANOVA says of the missed ``axes``: do the labels depend on the object at all?"""

    def p_text(effect: dict[str, Any] | None, axis: str) -> str:
        p = (effect or {}).get(axis, {}).get("p")
        return "—" if p is None else f"{p:.2g}"

    flat = [a for a in axes if (finals[a]["p"] is None or finals[a]["p"] >= OBJECT_EFFECT_ALPHA)]
    parts = [f"{a}: final offsets p = {p_text(finals, a)}, stage-1 labels p = {p_text(stage1, a)}" for a in axes]
    text = "Do the labels depend on the object (one-way ANOVA over the training objects)? " + "; ".join(parts)
    if flat:
        text += (
            f". On {', '.join(flat)} the final offsets do not depend on the object: neither model has "
            "anything object-specific to learn there, so the two errors differ by noise."
        )
    else:
        text += "."
    return text


def _position_effect_sentence(finals: dict[str, Any], axes: Sequence[str]) -> str:
    """What the regression on the pose says of the missed ``axes``: do the final offsets follow the position?"""
    parts = []
    for axis in axes:
        values = finals.get(axis) or {}
        p, r2 = values.get("p"), values.get("r2")
        parts.append(f"{axis}: p = —" if p is None else f"{axis}: p = {p:.2g}, R² = {r2:.2f}")
    following = [
        a for a in axes if (finals.get(a) or {}).get("p") is not None and finals[a]["p"] < POSITION_EFFECT_ALPHA
    ]
    text = (
        "Do the final offsets depend on where the object stood (linear regression on the pose's x and y)? "
        + "; ".join(parts)
    )
    if following:
        text += f". On {', '.join(following)} they follow the position."
    else:
        text += "."
    return text
