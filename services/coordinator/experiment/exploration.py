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
in stage 2), so a stage-1 label is the offset plus that push. ``RegionExplorer`` goes beyond the thesis: with the
same budget it keeps reaching after the first success to bound the success region along each axis, and
its label is the region's estimated centre rather than whichever point of it held first. All are plain
numpy and scipy; nothing here knows of a bus.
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
    """A stage-1 strategy: propose an offset for a context, learn the attempt's outcome, say when it is done.

    Stage 1 tries an object-position pair until ``done`` (or its budget is spent). Where ``label_reach``
    is False the pair's label is a held try itself (``label`` says which offset: the first that held);
    where it is True ``label`` is an offset not necessarily tried, and stage 1 reaches there once more
    (within the budget) so that the label is a grasp that held, not a guess.
    """

    name: str
    corrected: bool  # a person moves the hand before the grasp (the label is offset + correction)
    label_reach: bool  # the label needs a reach of its own (it is an estimate, not a try that held)

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        """The offset (m, 3) to try next in ``context``."""
        ...

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        """Record the outcome of trying ``offset`` in ``context``."""
        ...

    def done(self, context: ExploreContext) -> bool:
        """Whether ``context``'s object-position pair needs no more exploration tries."""
        ...

    def label(self, context: ExploreContext) -> np.ndarray | None:
        """The pair's stage-1 label offset (m, 3), or None while nothing has held there."""
        ...


class _HeldOffsets:
    """The offsets that held per style and object-position pair: today's stop rule and label.

    The thesis' explorers stop a pair at ``successes`` held grasps (``stage1_successes``) and label it
    with what held; thread-safe because parallel robots report to one explorer.
    """

    def __init__(self, successes: int) -> None:
        self.successes = successes
        self._held: dict[tuple[str, str], list[np.ndarray]] = {}
        self._lock = threading.Lock()

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        if success:
            with self._lock:
                self._held.setdefault(_pair(context), []).append(np.asarray(offset, dtype=float).copy())

    def done(self, context: ExploreContext) -> bool:
        with self._lock:
            return len(self._held.get(_pair(context), [])) >= self.successes

    def label(self, context: ExploreContext) -> np.ndarray | None:
        """The first offset that held (the operator's push, if any, is in that trial's record)."""
        with self._lock:
            held = self._held.get(_pair(context))
            return None if not held else held[0].copy()


class _LabelledByWhatHeld:
    """``done`` and ``label`` of the thesis' explorers: a pair is done at its successes, labelled by them."""

    _held: _HeldOffsets

    def done(self, context: ExploreContext) -> bool:
        return self._held.done(context)

    def label(self, context: ExploreContext) -> np.ndarray | None:
        return self._held.label(context)


class RandomExplorer(_LabelledByWhatHeld):
    """The thesis' explorer: offsets uniform in the style's range, independent of everything seen."""

    name = "random"
    corrected = False
    label_reach = False

    def __init__(self, ranges: dict[str, Box3], successes: int = 1) -> None:
        self.ranges = ranges
        self._held = _HeldOffsets(successes)

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        return np.asarray(self.ranges[context.style].draw(rng), dtype=float)

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        self._held.observe(context, offset, success)  # random proposals learn nothing; the stop rule counts


class OperatorExplorer(_LabelledByWhatHeld):
    """The thesis' lab: the robot holds its hand near the object, a person puts the hand where it grasps.

    The robot reaches to the middle of the range in x and y and to its top in z: above the object's
    middle, so that the side-turned hand (it spans ~7 cm) clears the table beside a short object (at the
    middle, the arm refused the reach for objects up to 8 cm tall: "the hand would go into the table"),
    and the person moves it down to their spot.

    The person is the caregiver of stage 2 (``caregiver/correct``: caregiver-sim, or someone at the
    terminal on hardware), who moves the hand to where *this* object grasps (caregiver-sim: the centre of
    its measured success region, docs/caregiver.md) and, after a failed grasp, tries again with fresh
    eye-hand noise. The explorer itself learns nothing.
    """

    name = "operator"
    corrected = True
    label_reach = False

    def __init__(self, ranges: dict[str, Box3], successes: int = 1) -> None:
        self.ranges = ranges
        self._held = _HeldOffsets(successes)

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        return operator_start(self.ranges[context.style])

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        self._held.observe(context, offset, success)


def operator_start(box: Box3) -> np.ndarray:
    """Where the operator's stage 1 holds the hand before the person moves it (m, from the perceived grasp
    surface): the middle of the style's range in x and y, its top in z (:class:`OperatorExplorer`)."""
    low, high = np.asarray(box.low, dtype=float), np.asarray(box.high, dtype=float)
    return np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, high[2]])


@dataclass
class _History:
    inputs: list[np.ndarray] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    contexts: list[str] = field(default_factory=list)  # "object/position" of each row


class GuidedExplorer(_LabelledByWhatHeld):
    """Expected success from a GP classifier over (scaled offset, scaled context); argmax over candidates.

    Thread-safe: parallel robots share one explorer per style, so every success anywhere guides all.
    ``max_history`` bounds the classifier's training set (the newest rows) to keep each fit fast.
    """

    name = "guided"
    corrected = False
    label_reach = False

    def __init__(
        self,
        ranges: dict[str, Box3],
        candidates: int = 256,
        max_history: int = 300,
        success_repulsion: float = 0.5,
        successes: int = 1,
    ) -> None:
        self.ranges = ranges
        self._held = _HeldOffsets(successes)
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
        self._held.observe(context, offset, success)
        row = self._inputs(np.asarray(offset, dtype=float)[None, :], context)[0]
        with self._lock:
            history = self._histories.setdefault(context.style, _History())
            history.inputs.append(row)
            history.labels.append(int(success))
            history.contexts.append(_context_id(context))
            if len(history.inputs) > self.max_history:
                del history.inputs[0], history.labels[0], history.contexts[0]

    def any_success(self, style: str) -> bool:
        """Whether a grasp of ``style`` has held anywhere in the history (so the classifier has a target)."""
        with self._lock:
            history = self._histories.get(style)
            return history is not None and 1 in history.labels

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


def _pair(context: ExploreContext) -> tuple[str, str]:
    """The style and object-position pair a try belongs to (what stage 1 budgets and labels)."""
    return context.style, _context_id(context)


@dataclass(frozen=True)
class RegionBounds:
    """What one pair's tries say about its success region, per axis (m, arrays of 3).

    ``inner_*`` is the extent of the tries that held: the region reaches at least this far. ``outer_*``
    is the nearest *clean* failure beyond it — one whose other two coordinates lie within the held
    extent, so that (the region being an axis-aligned box) it failed because of this axis alone — or
    the range's end: the region's edge lies in [outer_low, inner_low] and [inner_high, outer_high].
    """

    inner_low: np.ndarray
    inner_high: np.ndarray
    outer_low: np.ndarray
    outer_high: np.ndarray

    def centre(self) -> np.ndarray:
        """The region's centre with each edge at the middle of its bracket."""
        return np.asarray((self.inner_low + self.outer_low + self.inner_high + self.outer_high) / 4)

    def uncertainty(self) -> np.ndarray:
        """The largest error ``centre`` can have on each axis (m): half of each edge's bracket, averaged."""
        return np.asarray(((self.inner_low - self.outer_low) + (self.outer_high - self.inner_high)) / 4)


def region_bounds(held: np.ndarray, failed: np.ndarray, box: Box3) -> RegionBounds:
    """Brackets of a success region's edges from held (n, 3) and failed (m, 3) offsets inside ``box``."""
    inner_low, inner_high = held.min(axis=0), held.max(axis=0)
    outer_low, outer_high = np.array(box.low, dtype=float), np.array(box.high, dtype=float)
    inside = (failed >= inner_low - 1e-9) & (failed <= inner_high + 1e-9)  # per failure and axis
    for axis in range(3):
        others = np.delete(inside, axis, axis=1).all(axis=1)
        below = failed[others & (failed[:, axis] < inner_low[axis]), axis]
        above = failed[others & (failed[:, axis] > inner_high[axis]), axis]
        if len(below):
            outer_low[axis] = max(outer_low[axis], below.max())
        if len(above):
            outer_high[axis] = min(outer_high[axis], above.min())
    return RegionBounds(inner_low, inner_high, outer_low, outer_high)


@dataclass
class _PairTries:
    offsets: list[np.ndarray] = field(default_factory=list)  # m, every try of one object-position pair
    held: list[bool] = field(default_factory=list)


class RegionExplorer:
    """Find a grasp as the guided explorer does, then bound its success region; label it with the centre.

    Why brackets and not the GP's most certain success: a success region is, to the resolution stage 1
    can afford, an axis-aligned box of offsets (each axis has its own "too shallow / too deep" edges).
    For a box, every held try lies inside it and a failure whose other two coordinates are inside the
    held extent lies beyond an edge of the remaining axis, so the held tries and those failures bracket
    each of the six edges (:func:`region_bounds`); the centre of the bracketed edges comes with a
    guaranteed error bound, which is what makes a stop rule honest. A GP classifier's argmax of P(held)
    has no such bound and slides with its length scale and with where the tries happened to fall.

    Before the pair's first success the proposals are the thesis' uniform draws until a grasp of the
    style has held anywhere, then the guided explorer's (which carries over what other objects taught
    it); not its space-filling start, whose farthest-from-every-failure picks crowd the range's corners
    while success regions lie inside it. After the first success, each try is a probe along one axis
    through the current centre estimate (kept inside the held extent, so a failure is clean), at the
    middle of the widest edge bracket: the middle is where a binary outcome tells most about an edge
    whose place in the bracket is unknown, and the widest bracket contributes most to the centre's
    error. For a region symmetric per axis (a box, an ellipsoid) the middle of such a chord is the
    region's centre on that axis, whichever line it is measured on.

    A pair is ``done`` once the centre is pinned — its error bound is at most ``centre_tolerance_m`` on
    every axis — or when one try of the ``budget`` is left for the label reach, or, with nothing held,
    when the budget is spent. The label is the estimated centre, kept inside the held extent so that
    the label reach lands where grasps held; where a reach there already failed, the held try nearest
    the centre instead.
    """

    name = "region"
    corrected = False
    label_reach = True

    def __init__(
        self,
        ranges: dict[str, Box3],
        candidates: int = 256,
        budget: int = 15,
        centre_tolerance_m: float = 0.004,
    ) -> None:
        self.ranges = ranges
        self.budget = budget  # tries per pair, the label reach included (stage1_max_attempts)
        # 4 mm, a worst case (the typical error is about half): a sixth of the body's own palm miss (p95
        # 2.5 cm). On synthetic boxes 1-6 cm wide in the 5 cm side range it stops about half the pairs
        # early at a ~2 mm mean error; 2.5 mm stops almost none for the same error, 5 mm most for ~2.5 mm
        self.centre_tolerance_m = centre_tolerance_m
        self._search = GuidedExplorer(ranges, candidates=candidates)
        self._pairs: dict[tuple[str, str], _PairTries] = {}
        self._lock = threading.Lock()

    def propose(self, context: ExploreContext, rng: np.random.Generator) -> np.ndarray:
        bounds = self.bounds(context)
        if bounds is None:
            if self._search.any_success(context.style):
                return self._search.propose(context, rng)
            return np.asarray(self.ranges[context.style].draw(rng), dtype=float)
        if self.done(context):
            label = self.label(context)
            assert label is not None  # something held, so there is a label
            return label
        gaps = np.stack([bounds.inner_low - bounds.outer_low, bounds.outer_high - bounds.inner_high])
        side, axis = np.unravel_index(int(np.argmax(gaps)), gaps.shape)
        probe = self._anchor(bounds)
        inner = bounds.inner_low if side == 0 else bounds.inner_high
        outer = bounds.outer_low if side == 0 else bounds.outer_high
        probe[axis] = (inner[axis] + outer[axis]) / 2
        return probe

    def observe(self, context: ExploreContext, offset: np.ndarray, success: bool) -> None:
        self._search.observe(context, offset, success)
        with self._lock:
            tries = self._pairs.setdefault(_pair(context), _PairTries())
            tries.offsets.append(np.asarray(offset, dtype=float).copy())
            tries.held.append(bool(success))

    def done(self, context: ExploreContext) -> bool:
        bounds = self.bounds(context)
        tries = self.tries(context)
        if bounds is None:
            return tries >= self.budget
        if tries >= self.budget - 1:
            return True
        return bool(bounds.uncertainty().max() <= self.centre_tolerance_m)

    def label(self, context: ExploreContext) -> np.ndarray | None:
        bounds = self.bounds(context)
        if bounds is None:
            return None
        centre = self._anchor(bounds)
        offsets, held = self._arrays(context)
        failed = offsets[~held]
        if len(failed) and np.linalg.norm(failed - centre, axis=1).min() <= self.centre_tolerance_m:
            successes = offsets[held]
            return np.asarray(successes[int(np.argmin(np.linalg.norm(successes - centre, axis=1)))])
        return centre

    def bounds(self, context: ExploreContext) -> RegionBounds | None:
        """The pair's edge brackets so far; None while nothing has held there."""
        offsets, held = self._arrays(context)
        if not held.any():
            return None
        return region_bounds(offsets[held], offsets[~held], self.ranges[context.style])

    def tries(self, context: ExploreContext) -> int:
        """How many tries the pair has had (the label reach included, once observed)."""
        with self._lock:
            return len(self._pairs.get(_pair(context), _PairTries()).offsets)

    def _arrays(self, context: ExploreContext) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            tries = self._pairs.get(_pair(context), _PairTries())
            offsets = np.array(tries.offsets, dtype=float).reshape(-1, 3)
            return offsets, np.array(tries.held, dtype=bool)

    @staticmethod
    def _anchor(bounds: RegionBounds) -> np.ndarray:
        """The centre estimate, moved into the held extent (inside a box region by construction)."""
        return np.asarray(np.clip(bounds.centre(), bounds.inner_low, bounds.inner_high), dtype=float)


def make_explorer(
    name: str, ranges: dict[str, Box3], candidates: int = 256, successes: int = 1, budget: int = 15
) -> Explorer:
    """An explorer by name: ``random`` (the thesis), ``guided`` (GP classifier), ``operator`` (a person) or
    ``region`` (bounds the success region, labels its centre).

    ``successes`` is where the first three stop a pair (``stage1_successes``); ``budget`` is the tries
    per pair the region explorer plans with, its label reach included (``stage1_max_attempts``).
    """
    if name == "random":
        return RandomExplorer(ranges, successes)
    if name == "guided":
        return GuidedExplorer(ranges, candidates=candidates, successes=successes)
    if name == "operator":
        return OperatorExplorer(ranges, successes)
    if name == "region":
        return RegionExplorer(ranges, candidates=candidates, budget=budget)
    raise KeyError(f"no exploration strategy {name!r}; known: random, guided, operator, region")


def attempts_per_success(attempts: int, successes: int) -> float | None:
    """Attempts spent per success found (None when nothing succeeded)."""
    return attempts / successes if successes else None
