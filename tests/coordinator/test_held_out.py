"""What a new object costs: leave-one-object-out CV in metrics.json, and the stage-1 labels scored against
the success regions the caregiver measured — on built replies, records and knowledge."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from graspling.services.coordinator.analysis import held_out, metrics, statistics
from graspling.services.coordinator.experiment import plan
from graspling.shared.caregiver_knowledge import Knowledge, RegionEntry
from graspling.shared.messages import AxisError, EvaluateReply, TrialRecord

OBJECTS = ["ball", "box", "can", "cup", "jar"]


def _loo(fold_means, objects=OBJECTS, n_trials=20):
    """A leave-one-object-out reply: one fold per object, one repeat, the given per-object errors (cm)."""
    fold_means = np.asarray(fold_means, dtype=float)
    return EvaluateReply(
        n_trials=n_trials,
        folds=len(objects),
        repeats=1,
        axes=[
            AxisError(axis=a, mean_cm=float(m), std_cm=0.1) for a, m in zip("xyz", fold_means.mean(axis=0), strict=True)
        ],
        sweep=[],
        seconds=1.0,
        fold_mean_cm=fold_means,
        fold_objects=list(objects),
    )


def test_loo_cv_averages_over_objects_and_pairs_two_stage_with_control_object_by_object():
    rng = np.random.default_rng(1)
    control = rng.uniform(0.5, 1.5, (5, 3))
    two_stage = control + np.array([-0.3, 0.0, 0.05]) + rng.normal(0, 0.05, (5, 3)) * [1, 0, 1]
    two_stage[2, 0] += 4.0  # "can" is an outlier for two-stage on x
    stage1 = rng.uniform(0.2, 0.4, (5, 3))
    result = held_out.loo_cv(
        {"loo_two_stage": _loo(two_stage), "loo_control": _loo(control), "loo_stage1": _loo(stage1)}
    )
    assert result["two_stage"] == pytest.approx(dict(zip("xyz", two_stage.mean(axis=0), strict=True)))
    assert result["stage1"] == pytest.approx(dict(zip("xyz", stage1.mean(axis=0), strict=True)))
    assert result["per_object"]["two_stage"]["can"]["x"] == pytest.approx(two_stage[2, 0])
    assert max(result["per_object"]["two_stage"], key=lambda o: result["per_object"]["two_stage"][o]["x"]) == "can"
    d = two_stage - control
    # the corrected resampled t-test with one fold per object: (1/5 + 1/4) s^2, 4 degrees of freedom
    half = stats.t.ppf(0.975, 4) * np.sqrt((1 / 5 + 1 / 4) * d.var(axis=0, ddof=1))
    for i, axis in enumerate("xyz"):
        found = result["difference"][axis]
        assert found["mean"] == pytest.approx(d[:, i].mean())
        assert found["mean"] == pytest.approx(result["two_stage"][axis] - result["control"][axis])
        assert found["ci95"] == pytest.approx([d[:, i].mean() - half[i], d[:, i].mean() + half[i]])
    assert result["difference"]["y"] == {"mean": 0.0, "ci95": [0.0, 0.0], "p": 1.0}


def test_loo_cv_pairs_nothing_when_the_families_held_out_other_objects():
    other = _loo(np.ones((5, 3)), objects=["ball", "box", "can", "cup", "mug"])
    result = held_out.loo_cv({"loo_two_stage": _loo(np.ones((5, 3))), "loo_control": other})
    assert result["difference"] is None and result["two_stage"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    assert result["stage1"] is None and result["per_object"]["stage1"] is None
    assert held_out.loo_cv({"loo_two_stage": None, "loo_control": None}) is None


def _stage1(obj, offset, tactile=True, correction=None, condition="explore-operator", x=-0.3, style="side"):
    return TrialRecord(
        run_id="run",
        trial_key=f"run/{style}/{condition}/{obj}@{x}/{len(offset)}-{tactile}-{correction is not None}",
        stage="stage1",
        condition=condition,
        style=style,
        object=obj,
        object_set="training",
        feature_names=["a"],
        tactile_success=tactile,
        true_success=tactile,
        pose=np.array([x, 0.1, 0.0]),
        features=np.zeros(1),
        offset=np.asarray(offset, dtype=float),
        correction=None if correction is None else np.asarray(correction, dtype=float),
    )


def _knowledge():
    """The ball's region centre measured at both fixed positions, the box's only without a perception."""

    def entry(obj, x, label):
        return RegionEntry("side", obj, (0.06, 0.06, 0.06), (x, 0.1), (0.05, 0.0, 0.0), (0.02, 0.02, 0.02), label)

    return Knowledge(
        [
            entry("ball", -0.3, (0.04, 0.00, 0.01)),
            entry("ball", -0.4, (0.06, 0.01, 0.01)),
            entry("box", -0.3, None),
        ]
    )


def test_stage1_labels_are_scored_against_the_measured_centre_at_their_position():
    records = [
        # the operator's label is the offset plus its push: (0.03, 0.01, 0.01) -> 1, 1, 0 cm off
        _stage1("ball", [0.02, 0.0, 0.0], correction=[0.01, 0.01, 0.01]),
        _stage1("ball", [0.06, 0.03, 0.01], x=-0.4),  # at the far position: 0, 2, 0 cm off its centre
        _stage1("ball", [0.5, 0.5, 0.5], tactile=False),  # did not hold: no label
        _stage1("box", [0.0, 0.0, 0.0]),  # no perceived centre measured
        _stage1("cup", [0.0, 0.0, 0.0]),  # never scanned
        _stage1("ball", [0.05, 0.0, 0.01], condition="label-region"),  # region's label reach: 1, 0, 0 off
        _stage1("ball", [0.9, 0.9, 0.9], condition="probe-region"),  # a probe that held teaches nothing
        _stage1("ball", [0.9, 0.9, 0.9], style="top"),  # another style
    ]
    result = held_out.stage1_label_error(records, "side", ("operator", "region", "random"), _knowledge())
    operator = result["operator"]
    assert (operator["n_labels"], operator["n_without_centre"]) == (4, 2)
    assert operator["x"] == pytest.approx(0.5) and operator["y"] == pytest.approx(1.5) and operator["z"] == 0.0
    assert operator["mean"] == pytest.approx((0.5 + 1.5 + 0.0) / 3)
    region = result["region"]
    assert (region["n_labels"], region["n_without_centre"]) == (1, 0)
    assert (region["x"], region["y"], region["z"]) == pytest.approx((1.0, 0.0, 0.0))
    assert result["random"] == {"x": None, "y": None, "z": None, "mean": None, "n_labels": 0, "n_without_centre": 0}
    assert held_out.stage1_label_error(records, "side", ("operator",), None) is None


def test_metrics_carry_the_label_error_only_with_knowledge_and_count_a_strategy_s_probes():
    config = plan.quick()
    strategies = ("operator", "region")
    records = [
        _stage1("ball", [0.04, 0.0, 0.01]),
        _stage1("ball", [0.01, 0.0, 0.0], tactile=False, condition="probe-region"),
        _stage1("ball", [0.05, 0.0, 0.01], condition="probe-region"),
        _stage1("ball", [0.04, 0.0, 0.01], condition="label-region"),
    ]
    config = replace(config, exploration=strategies)
    steps = {"side/evaluate/loo_two_stage": _loo(np.ones((5, 3))), "side/evaluate/loo_control": _loo(np.ones((5, 3)))}
    without = metrics.analyse(records, steps, config, "run", ("side",))["side"]
    assert without["stage1_label_error_cm"] is None
    assert without["loo_cv_cm"]["difference"]["x"]["mean"] == 0.0
    assert without["cv_settings"]["loo_two_stage"] == {"folds": 5, "repeats": 1, "n_trials": 20, "seconds": 1.0}
    assert without["stage1_exploration"]["region"]["attempts"] == 3
    assert without["stage1_exploration"]["region"]["successes"] == 2
    scored = metrics.analyse(records, steps, config, "run", ("side",), knowledge=_knowledge())["side"]
    assert scored["stage1_label_error_cm"]["operator"]["mean"] == pytest.approx(0.0)
    assert scored["stage1_label_error_cm"]["region"]["n_labels"] == 1  # the label reach, not the probe


def test_the_report_shows_the_loo_table_the_learning_curve_with_intervals_and_the_label_error(tmp_path):
    from graspling.services.coordinator.analysis.report import write_report

    rng = np.random.default_rng(2)
    control = rng.uniform(0.5, 1.5, (5, 3))
    steps = {"side/evaluate/loo_two_stage": _loo(control - 0.2), "side/evaluate/loo_control": _loo(control)}
    records = [_stage1("ball", [0.03, 0.01, 0.01]), _stage1("box", [0.0, 0.0, 0.0])]
    config = replace(plan.quick(), exploration=("operator", "random"))
    side = metrics.analyse(records, steps, config, "run", ("side",), knowledge=_knowledge())["side"]
    seven, five = statistics.Rate(7, 10).as_dict(), statistics.Rate(5, 10).as_dict()
    side["learning_curve"] = [{"stage2_trials": 10, "two_stage": seven, "control": five}]
    report = write_report(tmp_path, {"run_id": "r", "styles": {"side": side}}).read_text()
    assert "### Leaving one object out" in report
    loo = side["loo_cv_cm"]
    x = loo["difference"]["x"]
    assert (
        f"| X | — | {loo['two_stage']['x']:.3f} | {loo['control']['x']:.3f} | -0.200 | "
        f"{x['ci95'][0]:+.3f} … {x['ci95'][1]:+.3f} |" in report
    )
    assert "| 10 | 70.0 % (7/10; 95 % CI 39.7–89.2 %) | 50.0 % (5/10; 95 % CI 23.7–76.3 %) |" in report
    # the ball's label is 1, 1, 0 cm off its centre; the box has no measured perceived centre
    label_cell = "0.67 (1.00 / 1.00 / 0.00; 2 labels, 1 without a measured centre)"
    assert f"| operator | 2 | 2 | 1.00 | 0 of 2 | {label_cell} |" in report
    assert "| random | 0 | 0 | — | 0 of 0 | — |" in report
    bare = metrics.analyse(records, {}, config, "run", ("side",))
    text = write_report(tmp_path, {"run_id": "r", "styles": bare}).read_text()
    assert "### Leaving one object out" not in text and "— (no caregiver knowledge)" in text


def test_the_report_says_what_the_caregiver_went_by(tmp_path) -> None:
    from graspling.services.coordinator.analysis.report import write_report

    scanned = {"path": ".graspling/knowledge/ab.json", "how": "scanned", "catalog_sha256": "ab", "scan_s": 97.4}
    text = write_report(tmp_path, {"run_id": "r", "styles": {}, "caregiver_knowledge": scanned}).read_text()
    assert "this run scanned of the catalog's objects first (97 s)" in text and "ab.json" in text
    shipped = dict(scanned, how="shipped", scan_s=None)
    text = write_report(tmp_path, {"run_id": "r", "styles": {}, "caregiver_knowledge": shipped}).read_text()
    assert "caregiver-sim's own measured success regions" in text
