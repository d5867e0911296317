"""Success rates with Wilson intervals, and the tables read from the learner's replies: the CV errors,
their paired difference (the corrected resampled t-test), the relevant features and the threshold sweep.

Pure functions of records and reply messages: no bus, no robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspling.services.coordinator.experiment.plan import AXES
from graspling.shared.messages import EvaluateReply, TrainReply, TrialRecord

Z95 = 1.959963984540054  # standard normal quantile of 0.975

# ------------------------------------------------------------------------------------ statistics


@dataclass(frozen=True)
class Rate:
    """A success rate with its Wilson 95 % interval."""

    successes: int
    n: int

    @property
    def rate(self) -> float | None:
        return self.successes / self.n if self.n else None

    @property
    def ci95(self) -> tuple[float, float] | None:
        return wilson_interval(self.successes, self.n)

    def as_dict(self) -> dict[str, Any]:
        interval = self.ci95
        return {
            "rate": self.rate,
            "n": self.n,
            "successes": self.successes,
            "ci95": None if interval is None else [interval[0], interval[1]],
        }

    def text(self) -> str:
        if not self.n:
            return "—"
        rate, interval = self.rate, self.ci95
        assert rate is not None and interval is not None  # n, a count, is > 0 here
        lo, hi = interval
        return f"{100 * rate:.1f} % ({self.successes}/{self.n}; 95 % CI {100 * lo:.1f}–{100 * hi:.1f} %)"


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (None for n = 0).

    Unlike the normal approximation it stays inside [0, 1] and is honest at 0 % and 100 %: 50 of 50
    gives (0.929, 1.0), not a zero-width interval.
    """
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"{successes} successes out of {n}")
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def success_of(record: TrialRecord) -> bool:
    """The verdict the analysis counts: the ground truth where there is one, else the tactile verdict."""
    return bool(record.true_success) if record.true_success is not None else bool(record.tactile_success)


def rate_of(records: Iterable[TrialRecord], tactile: bool = False) -> Rate:
    rows = list(records)
    wins = sum(bool(r.tactile_success) if tactile else success_of(r) for r in rows)
    return Rate(wins, len(rows))


# --------------------------------------------------------------------------------------- tables


def cv_table(reply: EvaluateReply | None) -> dict[str, dict[str, float]] | None:
    """{axis: {"mean": cm, "std": cm}} of an evaluation, None if it did not run."""
    if reply is None:
        return None
    return {a.axis: {"mean": float(a.mean_cm), "std": float(a.std_cm)} for a in reply.axes}


def cv_means(reply: EvaluateReply | None) -> dict[str, float] | None:
    table = cv_table(reply)
    return None if table is None else {axis: table[axis]["mean"] for axis in AXES if axis in table}


def paired_cv_difference(first: EvaluateReply | None, second: EvaluateReply | None) -> dict[str, Any] | None:
    """``first`` minus ``second`` per axis, with the corrected resampled t-test of repeated k-fold CV.

    The two evaluations must be of the same trials with the same seed (same folds; the learner's
    ``fold_mean_cm`` rows then pair up). Folds of repeated cross-validation share training rows, so the
    plain t-test on their differences is far too confident; Nadeau & Bengio (2003) correct its variance
    by the test/train size ratio, in the repeated k-fold form of Bouckaert & Frank (2004):
    ``var = (1/J + 1/(k-1)) s^2`` over the J = k x repeats fold differences, with J - 1 degrees of freedom.
    scikit-learn and scipy have no such test, hence these few lines. Returns ``{axis: {"mean", "ci95":
    [lo, hi], "p"}}`` in cm, or None when either side lacks fold errors or their trial count, folds,
    repeats or held-out objects differ (the seed is not in the reply: the coordinator asks both with the
    run's). Leaving one object out, the folds are the K objects (J = k = K, one repeat): the same test
    pairs the two families object by object.
    """
    if first is None or second is None or first.fold_mean_cm is None or second.fold_mean_cm is None:
        return None
    if (
        (first.n_trials, first.folds, first.repeats) != (second.n_trials, second.folds, second.repeats)
        or first.fold_mean_cm.shape != second.fold_mean_cm.shape
        or list(first.fold_objects) != list(second.fold_objects)
        or len(first.fold_mean_cm) < 2
    ):
        return None
    from scipy import stats

    differences = first.fold_mean_cm - second.fold_mean_cm  # (J, 3)
    count = len(differences)
    mean = differences.mean(axis=0)
    spread = np.sqrt((1.0 / count + 1.0 / (first.folds - 1)) * differences.var(axis=0, ddof=1))
    quantile = float(stats.t.ppf(0.975, count - 1))
    out = {}
    for index, axis in enumerate(AXES):
        m, se = float(mean[index]), float(spread[index])
        # identical fold errors: no difference at all (p 1), or a constant one (p 0)
        p = float(2 * stats.t.sf(abs(m) / se, count - 1)) if se > 0 else float(m == 0)
        out[axis] = {"mean": m, "ci95": [m - quantile * se, m + quantile * se], "p": p}
    return out


def feature_table(reply: TrainReply | None) -> list[tuple[str, list[float | None]]]:
    """Relevant features of a trained model, as Tables 7.1 / 7.4: one row per feature selected on any
    axis, its ReliefF weight on each axis where it was selected (None elsewhere); best first."""
    if reply is None:
        return []
    weights: dict[str, list[float | None]] = {}
    best: dict[str, float] = {}
    for axis_index, axis in enumerate(reply.axes):
        for name, weight in zip(axis.features, axis.weights, strict=True):
            row = weights.setdefault(name, [None, None, None])
            row[axis_index] = float(weight)
            best[name] = max(best.get(name, -math.inf), float(weight))
    stage1_inputs = [n for n in weights if n.startswith("stage1")]
    ordered = sorted((n for n in weights if n not in stage1_inputs), key=lambda n: -best[n]) + sorted(stage1_inputs)
    return [(name, weights[name]) for name in ordered]


def sweep_table(reply: EvaluateReply | None) -> list[dict[str, Any]]:
    """Figures 7.2 / 7.3: per threshold, the CV error per axis (cm) and the features selected per axis."""
    if reply is None:
        return []
    rows = []
    for point in reply.sweep:
        rows.append(
            {
                "threshold": float(point.threshold),
                "error_cm": {a.axis: float(a.mean_cm) for a in point.axes},
                "features": dict(zip(AXES, (int(c) for c in point.feature_counts), strict=False)),
            }
        )
    return sorted(rows, key=lambda row: row["threshold"])


def best_threshold(rows: Sequence[dict[str, Any]]) -> float | None:
    """The threshold with the lowest mean error over the three axes."""
    if not rows:
        return None
    return float(min(rows, key=lambda row: float(np.mean(list(row["error_cm"].values()))))["threshold"])
