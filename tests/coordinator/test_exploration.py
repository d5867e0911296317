"""The stage-1 explorers: random stays in its range; the GP-guided one finds a hidden region sooner."""

from __future__ import annotations

import numpy as np

from graspling.services.coordinator.experiment.exploration import (
    ExploreContext,
    GuidedExplorer,
    LaplaceGPClassifier,
    RandomExplorer,
)
from graspling.services.coordinator.experiment.plan import Box3, rng_for

RANGES = {"side": Box3((-0.03, -0.01, -0.03), (0.03, 0.03, 0.03))}


def _context(name: str, size_z: float) -> ExploreContext:
    return ExploreContext("side", name, 0, (-0.3, 0.16, 0.0), (0.06, 0.06, size_z))


def _good(context: ExploreContext) -> np.ndarray:
    return np.array([0.01, 0.012, -0.25 * context.bbox_size[2] + 0.01])  # depends on the object's height


def _run(explorer, contexts, tolerance=0.009, max_attempts=60, seed=0) -> list[int]:
    tries = []
    for context in contexts:
        for attempt in range(max_attempts):
            offset = explorer.propose(context, rng_for(seed, context.object, attempt))
            success = bool(np.all(np.abs(offset - _good(context)) < tolerance))
            explorer.observe(context, offset, success)
            if success:
                break
        tries.append(attempt + 1)
    return tries


def test_random_explorer_is_seeded_and_in_range():
    explorer = RandomExplorer(RANGES)
    first = explorer.propose(_context("a", 0.1), rng_for(0, "a", 0))
    assert np.array_equal(first, explorer.propose(_context("a", 0.1), rng_for(0, "a", 0)))
    draws = np.array([explorer.propose(_context("a", 0.1), rng_for(0, "a", i)) for i in range(200)])
    assert RANGES["side"].contains(draws.min(0)) and RANGES["side"].contains(draws.max(0))


def test_guided_explorer_needs_fewer_attempts_than_random():
    contexts = [_context(f"o{i}", z) for i, z in enumerate([0.06, 0.08, 0.10, 0.12, 0.14, 0.07, 0.09, 0.11])]
    random_tries = _run(RandomExplorer(RANGES), contexts)
    guided_tries = _run(GuidedExplorer(RANGES, candidates=256), contexts)
    # over the later objects the guided explorer transfers what it learned on the first ones
    assert sum(guided_tries) < sum(random_tries)
    assert np.mean(guided_tries[4:]) < np.mean(random_tries[4:])


def test_laplace_classifier_separates_two_clusters():
    rng = np.random.default_rng(0)
    inside = rng.uniform(0.4, 0.6, (20, 8))
    outside = rng.uniform(0.0, 0.2, (20, 8))
    model = LaplaceGPClassifier.fitted(np.vstack([inside, outside]), np.array([1] * 20 + [0] * 20))
    p = model.predict_proba(np.array([[0.5] * 8, [0.1] * 8]))
    assert p[0] > 0.7 and p[1] < 0.3
    assert np.isfinite(model.log_marginal)
