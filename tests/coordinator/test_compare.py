"""`graspling compare`: several runs' paired differences, counted the way docs/experiment.md counts them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspling.cli import main as graspling
from graspling.services.coordinator.analysis import compare


def _run_folder(tmp_path, name, seed, differences, object_p, position_p=None):
    """A run folder whose metrics.json holds only what compare reads (side style)."""
    folder = tmp_path / name
    folder.mkdir()
    side = {
        "cv_difference_cm": {
            axis: {"mean": mean, "ci95": [low, high], "p": 0.5} for axis, (mean, low, high) in differences.items()
        },
        "object_effect": {"stage2_final": {axis: {"p": p, "eta2": 0.1} for axis, p in object_p.items()}},
        "position_effect": {"stage2_final": {axis: {"p": p, "r2": 0.1} for axis, p in (position_p or {}).items()}},
        "novel_success": {"rate": 0.98, "n": 50, "successes": 49, "ci95": [0.9, 1.0]},
        "control_success": {"rate": 0.96, "n": 50, "successes": 48, "ci95": [0.86, 0.99]},
    }
    metrics = {"run_id": name, "config": {"seed": seed}, "styles": {"side": side}}
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_two_runs_are_tallied_per_axis_and_by_whether_the_object_matters(tmp_path):
    every = _run_folder(
        tmp_path,
        "s0",
        0,
        {"x": (-0.1, -0.2, -0.01), "y": (-0.02, -0.1, 0.06), "z": (-0.03, -0.2, 0.1)},
        {"x": 0.001, "y": 0.5, "z": 0.2},
        {"x": 0.3, "y": 0.002, "z": None},
    )
    tie = _run_folder(
        tmp_path,
        "s1",
        1,
        {"x": (-0.05, -0.1, 0.0), "y": (0.01, -0.05, 0.07), "z": (0.2, 0.05, 0.35)},
        {"x": 0.01, "y": 0.6, "z": 0.03},
    )
    result = compare.compare([every, tie])
    counts = result["tally"]
    assert counts["axis_runs"] == 6 and counts["lower"] == 4
    assert counts["clearly_lower"] == 1 and counts["clearly_higher"] == 1  # s0 x; s1 z
    assert counts["object_matters"] == {"axis_runs": 3, "lower": 2}  # s0 x, s1 x lower; s1 z higher
    assert counts["object_does_not_matter"] == {"axis_runs": 3, "lower": 2}
    assert counts["position_matters"] == {"axis_runs": 1, "lower": 1}  # s0 y; s1 has no position figures
    assert counts["lower_on_every_axis"] == ["s0"]
    assert counts["per_axis"]["side y"] == {"lower": 1, "of": 2}
    text = compare.markdown(result)
    assert (
        "| s0 | 0 | side | **-0.100 (-0.20 … -0.01)** obj 0.001 pos 0.3 | -0.020 (-0.10 … +0.06) obj 0.5 pos 0.002 |"
        in text
    )
    assert "3 of 3 | 49/50 / 48/50 |" in text
    assert "Where they depend on where the object stood: lower in 1 of 1." in text
    assert "lower in 4 of 6 axis-runs, clearly lower in 1; the control is clearly lower in 1" in text
    assert "Below the control on every axis: s0." in text


def test_a_folder_that_is_not_a_finished_run_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metrics.json").write_text("{not json")
    assert compare.main([str(tmp_path / "empty")]) == 2
    assert "no metrics.json" in capsys.readouterr().err
    assert compare.main([str(tmp_path / "broken")]) == 2
    assert "not JSON" in capsys.readouterr().err


def test_the_graspling_command_compares_run_folders(tmp_path, capsys):
    folder = _run_folder(tmp_path, "s0", 0, {"x": (-0.1, -0.2, -0.01)}, {"x": 0.001})
    assert graspling(["compare", str(folder), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["tally"]["lower_on_every_axis"] == ["s0"] and printed["runs"][0]["seed"] == 0


def _loo_folder(tmp_path, name, seed, loo_x, curve, label_error):
    """A run folder with a leave-one-object-out difference on x, a learning curve and a label error."""
    folder = _run_folder(tmp_path, name, seed, {"x": (-0.1, -0.2, -0.01)}, {"x": 0.001})
    metrics = json.loads((folder / "metrics.json").read_text())
    mean, low, high = loo_x
    metrics["styles"]["side"]["loo_cv_cm"] = {"difference": {"x": {"mean": mean, "ci95": [low, high], "p": 0.1}}}
    metrics["styles"]["side"]["learning_curve"] = [
        {"stage2_trials": n, "two_stage": {"rate": s / t, "n": t, "successes": s, "ci95": [0.5, 0.99]}, "control": None}
        for n, s, t in curve
    ]
    metrics["styles"]["side"]["stage1_label_error_cm"] = label_error
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_leaving_one_object_out_learning_curves_and_label_errors_are_compared_over_runs(tmp_path):
    from scipy import stats

    error = {"x": 1.0, "y": 2.0, "z": 3.0, "mean": 2.0, "n_labels": 20, "n_without_centre": 2}
    first = _loo_folder(tmp_path, "s0", 0, (-0.3, -0.5, -0.1), [(10, 8, 10), (40, 9, 10)], {"operator": error})
    second = _loo_folder(
        tmp_path,
        "s1",
        1,
        (-0.1, -0.4, 0.2),
        [(10, 6, 10)],
        {"operator": {**error, "x": 3.0, "mean": 2.5, "n_without_centre": 0}, "region": None},
    )
    third = _run_folder(tmp_path, "s2", 2, {"x": (-0.1, -0.2, -0.01)}, {"x": 0.001})  # from before: no LOO
    result = compare.compare([first, second, third])
    assert [(r["run"], r["mean"]) for r in result["loo_runs"]] == [("s0", -0.3), ("s1", -0.1)]
    over = result["loo_over_runs"]["side x"]
    half = stats.t.ppf(0.975, 1) * np.std([-0.3, -0.1], ddof=1) / np.sqrt(2)
    assert over["mean"] == pytest.approx(-0.2) and over["ci95"] == pytest.approx([-0.2 - half, -0.2 + half])
    assert (over["runs"], over["clearly_lower"]) == (2, 1)
    assert result["runs"][0]["learning_curve"]["side"][1]["stage2_trials"] == 40
    operator = result["label_error_over_runs"]["side"]["operator"]
    assert operator["x"] == pytest.approx(2.0) and operator["mean"] == pytest.approx(2.25)
    assert (operator["runs"], operator["labels"]) == (2, 38)
    assert "region" not in result["label_error_over_runs"]["side"]
    text = compare.markdown(result)
    assert "| s0 | side | **-0.300 (-0.50 … -0.10)** | — | — |" in text
    assert "| s1 | side | -0.100 (-0.40 … +0.20) | — | — |" in text
    assert (
        f"| over the runs | side | -0.200 ({-0.2 - half:+.2f} … {-0.2 + half:+.2f}; 1 of 2 runs clearly lower)" in text
    )
    assert "| s0 | side | 40 | 90.0 % (9/10; 95 % CI 59.6–98.2 %) | — |" in text
    assert "| side | operator | 2.00 | 2.00 | 3.00 | 2.25 | 2 | 38 |" in text
    # the tally of the k-fold differences is what it was
    assert result["tally"]["axis_runs"] == 3 and "Below the control on every axis: s0, s1, s2." in text


def test_runs_from_before_leave_the_new_sections_out(tmp_path):
    folder = _run_folder(tmp_path, "s0", 0, {"x": (-0.1, -0.2, -0.01)}, {"x": 0.001})
    result = compare.compare([folder])
    assert result["loo_runs"] == [] and result["loo_over_runs"] == {} and result["label_error_over_runs"] == {}
    text = compare.markdown(result)
    assert "Leaving one object out" not in text and "Learning curves" not in text and "Stage-1 labels" not in text
