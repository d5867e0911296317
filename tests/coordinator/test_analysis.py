"""Wilson intervals, the CV / feature / sweep tables and the verdicts, on built messages."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspling.services.coordinator.analysis import effects, metrics, statistics
from graspling.services.coordinator.experiment import plan
from graspling.shared.messages import AxisError, AxisSelection, EvaluateReply, SweepPoint, TrainReply, TrialRecord


def test_wilson_interval_matches_published_values():
    # Newcombe (1998), Table I: 81/263 -> 0.2553 .. 0.3662; and the edges stay inside [0, 1]
    lo, hi = statistics.wilson_interval(81, 263)
    assert lo == pytest.approx(0.2553, abs=1e-4) and hi == pytest.approx(0.3662, abs=1e-4)
    lo, hi = statistics.wilson_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.9287, abs=1e-4)
    lo, hi = statistics.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert statistics.wilson_interval(0, 0) is None
    with pytest.raises(ValueError):
        statistics.wilson_interval(3, 2)


def test_rate_text_and_dict():
    rate = statistics.Rate(35, 40)
    assert rate.as_dict()["rate"] == 0.875 and rate.as_dict()["n"] == 40
    assert rate.text().startswith("87.5 % (35/40; 95 % CI 73.9")


def _record(
    key: str,
    stage: str,
    condition: str,
    tactile: bool,
    true: bool | None,
    correction=None,
    pose=(0, 0, 0),
    run_id: str = "run",
    style: str = "side",
) -> TrialRecord:
    return TrialRecord(
        run_id=run_id,
        trial_key=key,
        stage=stage,
        condition=condition,
        style=style,
        object="o",
        object_set="novel",
        feature_names=["a"],
        tactile_success=tactile,
        true_success=true,
        pose=np.array(pose, dtype=float),
        features=np.zeros(1),
        offset=np.zeros(3),
        correction=None if correction is None else np.array(correction, dtype=float),
    )


def test_success_counts_the_ground_truth_and_agreement_counts_lifted_attempts():
    records = [
        _record("a", "test", "two-stage", True, True),
        _record("b", "test", "two-stage", True, False),
        _record("c", "test", "two-stage", False, False),
    ]
    assert statistics.rate_of(records).successes == 1
    assert statistics.rate_of(records, tactile=True).successes == 2
    agreement = metrics.verdict_agreement(records)
    assert (agreement.successes, agreement.n) == (2, 3)
    hardware = [_record("d", "test", "two-stage", True, None)]
    assert statistics.rate_of(hardware).successes == 1 and metrics.verdict_agreement(hardware).n == 0


def _axes(values):
    return [AxisError(axis=a, mean_cm=v, std_cm=v / 2) for a, v in zip("xyz", values, strict=True)]


def test_cv_and_sweep_tables_and_best_threshold():
    reply = EvaluateReply(
        n_trials=40,
        folds=3,
        repeats=10,
        axes=_axes([0.5, 0.6, 0.7]),
        seconds=1.0,
        sweep=[
            SweepPoint(threshold=0.02, axes=_axes([0.9, 0.9, 0.9]), feature_counts=[30, 20, 10]),
            SweepPoint(threshold=0.04, axes=_axes([0.4, 0.5, 0.6]), feature_counts=[8, 6, 4]),
            SweepPoint(threshold=0.06, axes=_axes([0.3, 0.9, 0.9]), feature_counts=[3, 2, 1]),
        ],
    )
    assert statistics.cv_means(reply) == {"x": 0.5, "y": 0.6, "z": 0.7}
    rows = statistics.sweep_table(reply)
    assert [r["threshold"] for r in rows] == [0.02, 0.04, 0.06] and rows[0]["features"] == {"x": 30, "y": 20, "z": 10}
    assert statistics.best_threshold(rows) == 0.04
    assert statistics.cv_means(None) is None and statistics.sweep_table(None) == []


def test_feature_table_merges_axes_and_lists_stage1_inputs_last():
    reply = TrainReply(
        model_id="m",
        style="side",
        stage="stage2",
        n_trials=40,
        axes=[
            AxisSelection(axis="x", features=["size_x", "stage1-offset-x"], weights=[0.2, 0.1]),
            AxisSelection(axis="y", features=["size_x", "pos_y", "stage1-offset-y"], weights=[0.05, 0.3, 0.01]),
            AxisSelection(axis="z", features=["stage1-offset-z"], weights=[0.02]),
        ],
    )
    table = dict(statistics.feature_table(reply))
    names = [name for name, _ in statistics.feature_table(reply)]
    assert names[:2] == ["pos_y", "size_x"] and names[2:] == ["stage1-offset-x", "stage1-offset-y", "stage1-offset-z"]
    assert table["size_x"] == [0.2, 0.05, None] and table["stage1-offset-z"] == [None, None, 0.02]


def test_the_correction_sweep_leaves_the_near_stage1_position_toward_minus_x_and_minus_y():
    config = plan.thesis()
    lines = plan.sweep_positions(config)
    near = config.fixed_positions[0]
    assert lines["x"][0] == lines["y"][0] == near  # §7.5: both lines start at the stage-1 position
    xs = [x for x, _ in lines["x"]]
    ys = [y for _, y in lines["y"]]
    assert all(b < a for a, b in zip(xs, xs[1:], strict=False)) and all(b < a for a, b in zip(ys, ys[1:], strict=False))
    assert near[0] - xs[-1] >= 0.10 and near[1] - ys[-1] >= 0.10  # at least 10 cm along each line
    assert {y for _, y in lines["x"]} == {near[1]} and {x for x, _ in lines["y"]} == {near[0]}


def test_correction_sweep_and_verdicts():
    config = plan.quick()
    lines = plan.sweep_positions(config)
    records = []
    for axis_index, axis in enumerate(("x", "y")):
        for step, (x, y) in enumerate(lines[axis]):
            correction = [0.0, 0.0, 0.0]
            correction[axis_index] = 0.01 * step
            records.append(
                _record(f"{axis}{step}", "test", f"correction-sweep-{axis}", True, True, correction, (x, y, 0.0))
            )
    sweep = metrics.correction_sweep(records, "side", config)
    assert [p["mean_abs_correction_cm"] for p in sweep["x"]] == pytest.approx([0.0, 1.0, 2.0])
    assert sweep["y"][0]["distance_cm"] == pytest.approx(0.0)
    verdicts = metrics.verdicts(
        {
            "side": {
                "novel_success": {"rate": 0.96, "n": 50},
                "two_stage_cv_cm": {"x": 0.5, "y": 0.5, "z": 0.5},
                "control_cv_cm": {"x": 1.0, "y": 0.4, "z": 1.0},
            }
        }
    )
    assert "meets" in verdicts[0] and "NOT on every axis" in verdicts[1] and "x, z" in verdicts[1]
    # a miss says how much the stage-1 input varied, from the run's own stage-2 attempts
    stage2 = {
        "stage1_prediction_sd_cm": {"x": 0.3, "y": 0.0, "z": 0.05},
        "final_offset_sd_cm": {"x": 0.8, "y": 0.04, "z": 0.7},
    }

    def verdict(two_stage_y: float) -> str:
        return metrics.verdicts(
            {
                "side": {
                    "novel_success": {"rate": 0.96, "n": 50},
                    "stage2": stage2,
                    "two_stage_cv_cm": {"x": 0.5, "y": two_stage_y, "z": 0.5},
                    "control_cv_cm": {"x": 1.0, "y": 0.4, "z": 1.0},
                }
            }
        )[1]

    assert "0.30 / 0.00 / 0.05 cm" in verdict(0.5)
    assert "Two-stage on y is 0.500 cm against 0.400 cm" in verdict(0.5) and "0.80 / 0.04 / 0.70 cm" in verdict(0.5)
    assert "every axis" in verdict(0.3) and "vary" not in verdict(0.3)


def test_the_thesis_run_states_whether_it_kept_to_ten_minutes():
    styles = {
        style: {"novel_success": {"rate": 1.0, "n": 50}, "two_stage_cv_cm": None, "control_cv_cm": None}
        for style in ("side", "top")
    }
    slow = metrics.verdicts(styles, {"config": {"name": "thesis"}, "wall_s": 660.0, "robots": ["a", "b"]})
    assert "11.0 min on 2 simulated robot(s) — NOT within the target of 10 min" in slow[0]
    fast = metrics.verdicts(styles, {"config": {"name": "thesis"}, "wall_s": 540.0, "robots": ["a"]})
    assert "— within the target" in fast[0]
    # other configs, or one style, have no time target
    assert not any("min on" in line for line in metrics.verdicts(styles, {"config": {"name": "quick"}, "wall_s": 9e3}))
    assert not any(
        "min on" in line
        for line in metrics.verdicts({"side": styles["side"]}, {"config": {"name": "thesis"}, "wall_s": 9e3})
    )


def test_figures_draw_a_perfect_rate_whose_interval_ends_a_rounding_error_past_it(tmp_path):
    from graspling.services.coordinator.analysis.report import figure_learning_curve, figure_success

    perfect = {"rate": 1.0, "n": 20, "successes": 20, "ci95": [0.839, 1.0000000000000002]}
    assert figure_learning_curve(
        tmp_path / "curve.png", "top", [{"stage2_trials": 10, "two_stage": perfect, "control": perfect}]
    )
    assert figure_success(tmp_path / "success.png", "top", {"novel_success": perfect})
    assert (tmp_path / "curve.png").stat().st_size > 1000 and (tmp_path / "success.png").stat().st_size > 1000


def test_stage2_summary_measures_the_spread_of_what_both_models_predict():
    # final offset = offset + correction over the held attempts; a failed attempt's push is not a label
    rows = [
        _record(f"run/side/stage2/caregiver/p{i}/0", "stage2", "caregiver", held, held, correction)
        for i, (held, correction) in enumerate(
            [(True, [0.01, 0.002, 0.0]), (True, [0.03, 0.002, 0.0]), (False, [0.5, 0.5, 0.5])]
        )
    ]
    summary = metrics.stage2_summary(rows, "side", "run")
    assert summary["final_offset_sd_cm"] == pytest.approx({"x": 1.0, "y": 0.0, "z": 0.0})
    assert summary["poses"] == 3 and summary["poses_held"] == 2


def _evaluation(fold_means, folds=3, repeats=2, n_trials=40):
    fold_means = np.asarray(fold_means, dtype=float)
    return EvaluateReply(
        n_trials=n_trials,
        folds=folds,
        repeats=repeats,
        axes=_axes(fold_means.mean(axis=0)),
        sweep=[],
        seconds=1.0,
        fold_mean_cm=fold_means,
    )


def _side_verdict(two_stage_cv_cm: tuple[float, float, float], **style_metrics) -> str:
    """The CV criterion's verdict line of a side run: two-stage at ``two_stage_cv_cm``, control at 0.5 cm."""
    data = {
        "novel_success": {"rate": 1.0, "n": 50},
        "two_stage_cv_cm": dict(zip("xyz", two_stage_cv_cm, strict=True)),
        "control_cv_cm": {"x": 0.5, "y": 0.5, "z": 0.5},
        **style_metrics,
    }
    return metrics.verdicts({"side": data})[1]


def test_the_paired_cv_difference_corrects_for_folds_that_share_their_training_rows():
    from scipy import stats

    rng = np.random.default_rng(5)
    control = rng.uniform(0.4, 0.6, (6, 3))
    shift = np.array([-0.2, 0.0, 0.01])  # x clearly lower; y identical; z a hair higher, within the noise
    two_stage = control + shift + np.array([1, 1, 1]) * rng.normal(0, 0.02, (6, 1)) * [1, 0, 1]
    difference = statistics.paired_cv_difference(_evaluation(two_stage), _evaluation(control))
    d = two_stage - control
    # Nadeau & Bengio's corrected variance for 3 folds x 2 repeats: (1/6 + 1/2) s^2, 5 degrees of freedom
    se = np.sqrt((1 / 6 + 1 / 2) * d.var(axis=0, ddof=1))
    for axis, column in (("x", 0), ("z", 2)):
        assert difference[axis]["mean"] == pytest.approx(d[:, column].mean())
        half = stats.t.ppf(0.975, 5) * se[column]
        assert difference[axis]["ci95"] == pytest.approx([d[:, column].mean() - half, d[:, column].mean() + half])
    assert difference["x"]["ci95"][1] < 0 and difference["x"]["p"] < 0.01
    assert difference["y"] == {"mean": 0.0, "ci95": [0.0, 0.0], "p": 1.0}
    assert difference["z"]["ci95"][0] < 0 < difference["z"]["ci95"][1]
    # the uncorrected test would be more sure than the folds allow
    assert difference["z"]["p"] > 2 * stats.t.sf(abs(d[:, 2].mean()) / (d[:, 2].std(ddof=1) / np.sqrt(6)), 5)
    # other folds (another trial count), or an evaluation without fold errors, pair with nothing
    assert statistics.paired_cv_difference(_evaluation(two_stage, n_trials=39), _evaluation(control)) is None
    without = replace(_evaluation(two_stage), fold_mean_cm=None)
    assert statistics.paired_cv_difference(without, _evaluation(control)) is None
    # the verdict names the axes whose whole interval lies below zero
    line = _side_verdict((0.3, 0.5, 0.51), cv_difference_cm=difference)
    assert "NOT on every axis" in line and "clearly lower on x." in line and "y +0.000 cm (+0.000 … +0.000)" in line


def _held_at(pose_xy, final, stage="stage2", key="k", style="side"):
    """A held attempt whose label (offset + correction, m) is ``final``, with the object at ``pose_xy``."""
    offset = np.array([0.0, 0.01, 0.02])
    correction = None if stage == "stage1" else np.asarray(final, dtype=float) - offset
    record = _record(f"run/{style}/{stage}/c/{key}/0", stage, "c", True, True, correction, (*pose_xy, 0.0))
    return replace(record, style=style, offset=offset if stage != "stage1" else np.asarray(final, dtype=float))


def test_the_position_effect_finds_a_label_that_follows_x_and_not_one_that_does_not():
    from sklearn.linear_model import LinearRegression

    rng = np.random.default_rng(11)
    poses = np.column_stack([rng.uniform(-0.385, -0.345, 30), rng.uniform(0.13, 0.19, 30)])
    rows = []
    for index, (x, y) in enumerate(poses):
        # x: 0.5 cm of label per cm of pose x, above 1 mm noise; y: noise alone; z: the same everywhere
        final = np.array([0.5 * (x + 0.365) + rng.normal(0, 0.001), rng.normal(0, 0.002), 0.02])
        rows.append(_held_at((x, y), final, key=f"p{index}"))
    effect = effects.position_effect(rows, "side", "run")
    finals = effect["stage2_final"]
    assert (finals["n"], finals["positions"], finals["predictors"]) == (30, 30, 2)
    assert finals["x"]["p"] < 1e-6 and finals["x"]["r2"] > 0.8
    assert finals["y"]["p"] > 0.05
    assert finals["z"] == {"p": None, "r2": None}
    assert effect["stage1"] is None  # no stage-1 trials
    # R² as scikit-learn's least squares gives it, and p the F-test of that R² with 2 and 27 dof
    from scipy import stats

    labels = np.array([100 * np.add(r.offset, r.correction) for r in rows])
    r2 = LinearRegression().fit(poses, labels[:, 0]).score(poses, labels[:, 0])
    assert finals["x"]["r2"] == pytest.approx(r2)
    r2_y = LinearRegression().fit(poses, labels[:, 1]).score(poses, labels[:, 1])
    assert finals["y"]["p"] == pytest.approx(stats.f.sf((r2_y / 2) / ((1 - r2_y) / 27), 2, 27))
    # in the report's verdict, beside the object's
    line = _side_verdict((0.51, 0.51, 0.3), position_effect=effect)
    assert "depend on where the object stood (linear regression on the pose's x and y)? x: p = " in line
    assert "On x they follow the position." in line


def test_the_position_effect_of_labels_independent_of_the_position_is_rarely_significant():
    # seeded: over 200 draws of pure noise the test says "depends" about as often as its 5 % level
    rng = np.random.default_rng(12)
    significant = 0
    for draw in range(200):
        rows = [
            _held_at((rng.uniform(-0.385, -0.345), rng.uniform(0.13, 0.19)), rng.normal(0, 0.005, 3), key=f"{draw}-{i}")
            for i in range(20)
        ]
        significant += effects.position_effect(rows, "side", "run")["stage2_final"]["y"]["p"] < 0.05
    assert 2 <= significant <= 20


def test_at_stage_one_s_two_positions_the_position_effect_is_the_two_group_t_test():
    from scipy import stats

    rng = np.random.default_rng(13)
    near, far = (-0.355, 0.165), (-0.38, 0.145)
    labels = {near: [], far: []}
    rows = []
    for position, shift in ((near, 0.0), (far, 0.01)):
        for i in range(8):
            final = np.array([shift + rng.normal(0, 0.002), rng.normal(0, 0.002), 0.02 + rng.normal(0, 0.002)])
            labels[position].append(100 * final)
            rows.append(_held_at(position, final, stage="stage1", key=f"{position[0]}-{i}"))
    stage1 = effects.position_effect(rows, "side", "run")["stage1"]
    assert (stage1["n"], stage1["positions"], stage1["predictors"]) == (16, 2, 1)
    for index, axis in enumerate("xyz"):
        groups = [np.array(labels[near])[:, index], np.array(labels[far])[:, index]]
        assert stage1[axis]["p"] == pytest.approx(stats.ttest_ind(*groups, equal_var=True).pvalue)
    assert stage1["x"]["p"] < 1e-6 and stage1["x"]["r2"] > 0.8


def test_the_position_effect_of_degenerate_labels_is_not_testable_rather_than_a_crash():
    rng = np.random.default_rng(14)

    def effect(rows):
        return effects.position_effect(rows, "side", "run")["stage2_final"]

    assert effect([]) is None
    # every pose the same: nothing to regress on
    assert effect([_held_at((-0.36, 0.16), rng.normal(0, 0.01, 3), key=str(i)) for i in range(10)]) is None
    # two predictors and three labels leave no residual degree of freedom
    few = [
        _held_at((rng.uniform(-0.38, -0.35), rng.uniform(0.13, 0.19)), rng.normal(0, 0.01, 3), key=str(i))
        for i in range(3)
    ]
    assert effect(few) is None
    # a pose or a label that is not a number is left out, and with it nothing may be left
    assert effect([_held_at((np.nan, 0.16), rng.normal(0, 0.01, 3), key=str(i)) for i in range(10)]) is None
    assert effect([_held_at((-0.36 + 0.001 * i, 0.16), [np.nan, 0.0, 0.0], key=str(i)) for i in range(10)]) is None
    rows = [
        _held_at((rng.uniform(-0.38, -0.35), rng.uniform(0.13, 0.19)), rng.normal(0, 0.01, 3), key=str(i))
        for i in range(10)
    ]
    rows[0] = replace(rows[0], pose=np.array([np.nan, 0.16, 0.0]))
    kept = effect(rows)
    assert kept["n"] == 9 and all(0.0 <= kept[axis]["p"] <= 1.0 for axis in "xyz")
    # a label the position explains exactly: p 0, R² 1, no division by zero
    exact = [
        _held_at((x, 0.13 + 0.5 * (x + 0.385) ** 2), [x, 0.0, 0.0], key=str(i))
        for i, x in enumerate(np.linspace(-0.385, -0.345, 6))
    ]
    assert effect(exact)["x"] == {"p": 0.0, "r2": pytest.approx(1.0)}


def test_the_object_effect_tells_axes_that_depend_on_the_object_from_those_that_do_not():
    from scipy import stats

    rng = np.random.default_rng(3)
    rows, x_by_object = [], {}
    for i, name in enumerate(("can", "ball", "box", "bottle")):
        x_by_object[name] = []
        for pose in range(4):
            # x: 1 cm per object, far above the 1 mm noise; y: noise alone; z: the same everywhere
            final = np.array([0.01 * i + rng.normal(0, 0.001), rng.normal(0, 0.002), 0.02])
            stage1_offset = np.array([0.0, 0.01, 0.02])
            correction = final - stage1_offset
            rows.append(
                replace(
                    _record(f"run/side/stage2/caregiver/{name}{pose}/0", "stage2", "caregiver", True, True, correction),
                    object=name,
                    offset=stage1_offset,
                )
            )
            x_by_object[name].append(100 * final[0])
    # a failed push is not a label; another style's or run's trials are not this run's
    rows.append(
        replace(rows[0], trial_key="run/side/stage2/caregiver/can0/1", tactile_success=False, offset=np.ones(3))
    )
    rows.append(replace(rows[1], run_id="run.curve-10", offset=np.ones(3)))
    effect = effects.object_effect(rows, "side", "run")
    finals = effect["stage2_final"]
    assert finals["objects"] == 4 and finals["n"] == 16
    assert finals["x"]["p"] == pytest.approx(stats.f_oneway(*x_by_object.values()).pvalue)
    assert finals["x"]["p"] < 1e-6 and finals["x"]["eta2"] > 0.95
    assert finals["y"]["p"] > 0.05
    assert finals["z"] == {"p": None, "eta2": None}
    assert effect["stage1"] is None  # no stage-1 trials in this run
    assert effects.object_effect(rows, "top", "run") == {"stage1": None, "stage2_final": None}
    # a missed axis whose final offsets do not depend on the object is said to be noise
    line = _side_verdict((0.3, 0.51, 0.51), object_effect=effect)
    assert (
        "ANOVA over the training objects" in line
        and "y: final offsets p = " in line
        and "z: final offsets p = —" in line
    )
    assert "On y, z the final offsets do not depend on the object" in line
