"""Stage-1 exploration strategies: which offsets to try next on an object at a fixed position.

The thesis draws offsets at random (§6.6.2, "created by a pseudo-random algorithm") until a grasp
holds. ``RandomExplorer`` does exactly that. ``GuidedExplorer`` spends the same trials more wisely: a
Gaussian-process classifier over (offset, object context) estimates the probability that a grasp holds,
and each attempt takes the candidate offset with the highest expected success. Because the context
(the perceived bounding box and position) is part of its input, what it learned on one object carries
over to similar objects; before any success anywhere it fills the range space-first, away from the
offsets that already failed. ``OperatorExplorer`` is what the thesis' lab actually did: "the operator
gives offsets to the system for a successful grasp" (§6.6.2) — the robot reaches to the middle of the
range and a person moves the hand to where it grasps, before the grasp (the caregiver's correction, as
in stage 2), so a stage-1 label is the offset plus that push. All are plain numpy and scipy; nothing
here knows of a bus.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graspling.services.coordinator.experiment.plan import Box3

# Context scales: how far apart two objects must be, in each context dimension, to count as different.
SIZE_SCALE_M = 0.03  # m of bounding-box extent
POSITION_SCALE_M = 0.06  # m of bounding-box centre on the table


@dataclass(frozen=True)
class ExploreContext:
    """What the explorer may condition on: the style and what the robot perceived (never the truth)."""

    style: str
    object: str
    position_index: int
    bbox_center: tuple[float, float, float]  # m, robot frame, as perceived
    bbox_size: tuple[float, float, float]  # m

    def vector(self) -> np.ndarray:
        """The context as a scaled vector (sizes and table position)."""
        return np.concatenate(
            [np.asarray(self.bbox_size) / SIZE_SCALE_M, np.asarray(self.bbox_center[:2]) / POSITION_SCALE_M]
        )


class Explorer(Protocol):
    """A stage-1 strategy: propose an offset for a context, then learn the attempt's outcome."""

    name: str
    corrected: bool  # a person moves the hand before the grasp (the label is offset + correction)

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        """The offset (m, 3) to try next in ``context``."""
        ...

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        """Record the outcome of trying ``offset`` in ``context``."""
        ...


class RandomExplorer:
    """The thesis' explorer: offsets uniform in the style's range, independent of everything seen."""

    name = "random"
    corrected = False

    def __init__(self, ranges: dict[str, Box3]) -> None:
        self.ranges = ranges

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        return self.ranges[context.style].draw(rng)

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        return None  # random exploration learns nothing


class OperatorExplorer:
    """The thesis' lab: the robot reaches to the middle of the range, a person puts the hand where it grasps.

    The person is the caregiver of stage 2 (``caregiver/correct``: caregiver-sim, or someone at the
    terminal on hardware), who leaves a hand that is already good where it is and, after a failed grasp,
    moves it to their own best spot. The explorer itself learns nothing.
    """

    name = "operator"
    corrected = True

    def __init__(self, ranges: dict[str, Box3]) -> None:
        self.ranges = ranges

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        box = self.ranges[context.style]
        return np.asarray((np.asarray(box.low, dtype=float) + np.asarray(box.high, dtype=float)) / 2)

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        return None


@dataclass
class _History:
    inputs: list[np.ndarray] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    contexts: list[str] = field(default_factory=list)  # "object/position" of each row


class GuidedExplorer:
    """Expected success from a GP classifier over (scaled offset, scaled context); argmax over candidates.

    Thread-safe: parallel robots share one explorer per style, so every success anywhere guides all.
    ``max_history`` bounds the classifier's training set (the newest rows) to keep each fit fast.
    """

    name = "guided"
    corrected = False

    def __init__(
        self, ranges: dict[str, Box3], candidates: int = 256, max_history: int = 300, success_repulsion: float = 0.5
    ) -> None:
        self.ranges = ranges
        self.candidates = candidates
        self.max_history = max_history
        # once this context has a success, further proposals keep this far (scaled units) from it, so a
        # config asking for several successes per position spreads them (the thesis' data varies offsets)
        self.success_repulsion = success_repulsion
        self._histories: dict[str, _History] = {}
        self._lock = threading.Lock()

    # ------------------------------------------------------------------------------------------ api

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        box = self.ranges[context.style]
        low, high = np.asarray(box.low), np.asarray(box.high)
        offsets = rng.uniform(low, high, size=(self.candidates, 3))
        with self._lock:
            history = self._histories.get(context.style, _History())
            inputs = np.array(history.inputs) if history.inputs else np.zeros((0, 8))
            labels = np.array(history.labels, dtype=int)
            here = np.array([c == _context_id(context) for c in history.contexts], dtype=bool)
        scaled = self._inputs(offsets, context)
        if len(labels) and labels.min() != labels.max():
            score = self._expected_success(inputs, labels, scaled)
        elif len(labels) and labels.min() == 1:
            score = -self._nearest(inputs, scaled)  # only successes so far: stay close to them
        else:
            score = self._space_filling(inputs, labels, scaled)
        if here.any() and (labels[here] == 1).any():
            successes = inputs[here & (labels == 1), :3]
            nearest = np.min(np.linalg.norm(scaled[:, None, :3] - successes[None, :, :3], axis=2), axis=1)
            score = score - (nearest < self.success_repulsion) * 1.0
        return np.asarray(offsets[int(np.argmax(score))], dtype=float)

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        row = self._inputs(np.asarray(offset, dtype=float)[None, :], context)[0]
        with self._lock:
            history = self._histories.setdefault(context.style, _History())
            history.inputs.append(row)
            history.labels.append(int(success))
            history.contexts.append(_context_id(context))
            if len(history.inputs) > self.max_history:
                del history.inputs[0], history.labels[0], history.contexts[0]

    # ------------------------------------------------------------------------------------ internals

    def _inputs(self, offsets: np.ndarray, context: ExploreContext) -> np.ndarray:
        """Offsets scaled to [0, 1] per axis of the style's range, followed by the scaled context."""
        box = self.ranges[context.style]
        low, high = np.asarray(box.low), np.asarray(box.high)
        scaled_offsets = (offsets - low) / np.maximum(high - low, 1e-9)
        context_vector = np.broadcast_to(context.vector(), (len(offsets), 5))
        return np.hstack([scaled_offsets, context_vector])

    @staticmethod
    def _expected_success(inputs: np.ndarray, labels: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """P(grasp holds) at each candidate, from a Laplace GP classifier fitted to the history."""
        return LaplaceGPClassifier.fitted(inputs, labels).predict_proba(candidates)

    @staticmethod
    def _space_filling(inputs: np.ndarray, labels: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """No success seen yet: prefer the candidate farthest from every failed try of similar objects."""
        if len(inputs) == 0:
            centre = np.full(3, 0.5)
            return np.asarray(-np.linalg.norm(candidates[:, :3] - centre, axis=1))  # start in the middle of the range
        return GuidedExplorer._nearest(inputs[labels == 0], candidates)

    @staticmethod
    def _nearest(rows: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """Each candidate's distance to the nearest row, in offset space widened by the context gap
        (a try on another object says less about this one)."""
        context_gap = np.linalg.norm(candidates[:1, 3:] - rows[:, 3:], axis=1)
        offset_gap = np.linalg.norm(candidates[:, None, :3] - rows[None, :, :3], axis=2)
        return np.asarray(np.sqrt(offset_gap**2 + (0.5 * context_gap[None, :]) ** 2).min(axis=1))


class LaplaceGPClassifier:
    """Binary GP classification with a logistic likelihood and the Laplace approximation.

    Rasmussen & Williams, *Gaussian Processes for Machine Learning*, Algorithms 3.1 (mode finding) and
    3.2 (prediction, with the probit approximation of the logistic). The kernel is a squared exponential
    over the explorer's scaled inputs, with a signal variance and one length scale for the offsets and one
    for the context; ``fitted`` picks them from a small grid by the Laplace marginal likelihood. Written
    out in numpy because a general optimiser over every hyper-parameter (scikit-learn's classifier) costs
    seconds per attempt at a few hundred rows, and an explorer is asked once per attempt.
    """

    OFFSET_SCALES = (0.12, 0.2, 0.35)  # in units of the offset range
    CONTEXT_SCALE = 1.5  # in the context's "one object apart" units
    SIGNAL_VARIANCE = 6.0

    def __init__(
        self, offset_scale: float, context_scale: float = CONTEXT_SCALE, signal_variance: float = SIGNAL_VARIANCE
    ) -> None:
        self.scales = np.array([offset_scale] * 3 + [context_scale] * 5)
        self.signal_variance = signal_variance
        self.log_marginal = -math.inf

    def kernel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a, b = a / self.scales, b / self.scales
        squared = (a**2).sum(1)[:, None] + (b**2).sum(1)[None, :] - 2 * a @ b.T
        return np.asarray(self.signal_variance * np.exp(-0.5 * np.maximum(squared, 0.0)))

    def fit(self, inputs: np.ndarray, labels: np.ndarray, iterations: int = 30) -> LaplaceGPClassifier:
        """Find the posterior mode of the latent function (Newton's method, Algorithm 3.1)."""
        self.inputs = inputs
        y = np.where(labels > 0, 1.0, -1.0)
        t = (y + 1) / 2
        n = len(y)
        covariance = self.kernel(inputs, inputs) + 1e-8 * np.eye(n)
        latent = np.zeros(n)
        objective = -math.inf
        for _ in range(iterations):
            pi = 1.0 / (1.0 + np.exp(-latent))
            w = pi * (1 - pi)
            w_sqrt = np.sqrt(w)
            b_matrix = np.eye(n) + w_sqrt[:, None] * covariance * w_sqrt[None, :]
            lower = np.linalg.cholesky(b_matrix)
            b = w * latent + (t - pi)
            a = b - w_sqrt * _cho_solve(lower, w_sqrt * (covariance @ b))
            latent = covariance @ a
            new_objective = -0.5 * a @ latent - np.sum(np.logaddexp(0.0, -y * latent))
            if abs(new_objective - objective) < 1e-6:
                objective = new_objective
                break
            objective = new_objective
        pi = 1.0 / (1.0 + np.exp(-latent))
        self._w_sqrt = np.sqrt(pi * (1 - pi))
        b_matrix = np.eye(n) + self._w_sqrt[:, None] * covariance * self._w_sqrt[None, :]
        self._lower = np.linalg.cholesky(b_matrix)
        self._gradient = t - pi
        self.log_marginal = float(objective - np.log(np.diag(self._lower)).sum())
        return self

    def predict_proba(self, points: np.ndarray) -> np.ndarray:
        """P(y = 1) at ``points`` (Algorithm 3.2 with the probit approximation)."""
        cross = self.kernel(self.inputs, points)
        mean = cross.T @ self._gradient
        from scipy.linalg import solve_triangular

        v = solve_triangular(self._lower, self._w_sqrt[:, None] * cross, lower=True)
        variance = np.maximum(self.signal_variance - (v**2).sum(0), 1e-12)
        return np.asarray(1.0 / (1.0 + np.exp(-mean / np.sqrt(1.0 + math.pi * variance / 8.0))))

    @classmethod
    def fitted(cls, inputs: np.ndarray, labels: np.ndarray) -> LaplaceGPClassifier:
        """The best of the length-scale grid by Laplace marginal likelihood."""
        models = [cls(scale).fit(inputs, labels) for scale in cls.OFFSET_SCALES]
        return max(models, key=lambda model: model.log_marginal)


def _cho_solve(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve (L L^T) x = rhs for a lower-triangular L."""
    from scipy.linalg import solve_triangular

    return np.asarray(solve_triangular(lower.T, solve_triangular(lower, rhs, lower=True), lower=False))


def _context_id(context: ExploreContext) -> str:
    return f"{context.object}/{context.position_index}"


def make_explorer(name: str, ranges: dict[str, Box3], candidates: int = 256) -> Explorer:
    """An explorer by name: ``random`` (the thesis), ``guided`` (GP classifier) or ``operator`` (a person)."""
    if name == "random":
        return RandomExplorer(ranges)
    if name == "guided":
        return GuidedExplorer(ranges, candidates=candidates)
    if name == "operator":
        return OperatorExplorer(ranges)
    raise KeyError(f"no exploration strategy {name!r}; known: random, guided, operator")


def attempts_per_success(attempts: int, successes: int) -> float | None:
    """Attempts spent per success found (None when nothing succeeded)."""
    return attempts / successes if successes else None
