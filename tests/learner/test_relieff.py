"""RReliefF: against a plain loop of the published algorithm, on data whose relevant features are known."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.learner.relieff import (
    RReliefF,
    feature_ranks,
    rrelieff_weights,
    selection_masks,
)


def reference_rrelieff(features: np.ndarray, target: np.ndarray, k: int) -> np.ndarray:
    """Robnik-Šikonja & Kononenko's RReliefF written as loops, every instance visited, uniform 1/k."""
    n, d = features.shape
    spread = features.max(axis=0) - features.min(axis=0)
    scale = np.where(spread > 0, 1 / np.where(spread > 0, spread, 1), 0.0)
    target_spread = target.max() - target.min()
    n_dc, n_da, n_dcda = 0.0, np.zeros(d), np.zeros(d)
    for i in range(n):
        distances = [np.inf if j == i else float(np.sum(np.abs(features[i] - features[j]) * scale)) for j in range(n)]
        neighbours = sorted(range(n), key=lambda j: (distances[j], j))[:k]
        for j in neighbours:
            d_target = abs(target[i] - target[j]) / target_spread
            d_features = np.abs(features[i] - features[j]) * scale
            n_dc += d_target / k
            n_da += d_features / k
            n_dcda += d_target * d_features / k
    return n_dcda / n_dc - (n_da - n_dcda) / (n - n_dc)


def test_matches_the_published_algorithm_written_as_loops():
    rng = np.random.default_rng(3)
    features = rng.normal(size=(25, 6))
    features[:, 4] = 1.0  # a constant feature
    target = features[:, 0] - 2 * features[:, 2] + 0.1 * rng.normal(size=25)
    vectorised = rrelieff_weights(features, target, n_neighbors=5)
    assert vectorised.shape == (1, 6)
    np.testing.assert_allclose(vectorised[0], reference_rrelieff(features, target, 5), atol=1e-12)
    assert vectorised[0, 4] == 0.0


def test_ranks_the_two_features_offset_x_depends_on_first():
    rng = np.random.default_rng(0)
    features = rng.uniform(size=(60, 127))
    offsets = np.stack(
        [
            0.02 * features[:, 5] + 0.02 * features[:, 17] + 0.0005 * rng.normal(size=60),  # x: A and B only
            0.03 * features[:, 40] - 0.01 * features[:, 3],
            0.02 * features[:, 100],
        ],
        axis=1,
    )
    weights = rrelieff_weights(features, offsets)
    assert weights.shape == (3, 127)
    assert set(np.argsort(-weights[0])[:2]) == {5, 17}
    assert np.argsort(-weights[2])[0] == 100
    assert np.argsort(-weights[1])[0] == 40


def test_subsets_are_fitted_as_if_alone():
    rng = np.random.default_rng(1)
    features = rng.uniform(size=(30, 8))
    targets = np.stack([features[:, 0] ** 2, np.sin(4 * features[:, 1])], axis=1)
    subsets = rng.uniform(size=(5, 30)) < 0.7
    batched = rrelieff_weights(features, targets, 10, subsets=subsets)
    assert batched.shape == (5, 2, 8)
    for subset, weights in zip(subsets, batched, strict=True):
        np.testing.assert_allclose(weights, rrelieff_weights(features[subset], targets[subset], 10), atol=1e-12)


def test_a_constant_target_gives_zero_weights_and_bad_input_is_refused():
    features = np.random.default_rng(2).uniform(size=(12, 4))
    assert np.all(rrelieff_weights(features, np.ones(12)) == 0)
    with pytest.raises(ValueError):
        rrelieff_weights(features, np.ones(11))
    bad = features.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError):
        rrelieff_weights(bad, np.ones(12))


def test_selection_rules():
    weights = np.array(
        [
            [0.9, 0.1, 0.5, 0.3, 0.0],
            [0.2, 0.8, 0.6, 0.1, 0.0],
            [0.5, 0.4, 0.7, 0.2, 0.1],
        ]
    )
    top2 = selection_masks(weights, "top_k", k=2)
    assert [set(np.flatnonzero(row)) for row in top2] == [{0, 2}, {1, 2}, {2, 0}]
    above = selection_masks(weights, "threshold", threshold=0.5)
    assert [set(np.flatnonzero(row)) for row in above] == [{0, 2}, {1, 2}, {0, 2}]
    # thesis: in every axis' top-3 -> only feature 2 is common to all; fill by best mean rank (0, then 1)
    thesis = selection_masks(weights, "thesis", k=3, top=2)
    assert all(set(np.flatnonzero(row)) == {2, 0, 1} for row in thesis)
    thesis = selection_masks(weights, "thesis", k=1, top=2)
    assert all(set(np.flatnonzero(row)) == {2} for row in thesis)
    ranks = feature_ranks(weights)
    assert ranks[0].tolist() == [0, 3, 1, 2, 4]


def test_transformer_interface():
    rng = np.random.default_rng(4)
    features = rng.uniform(size=(50, 10))
    offsets = np.stack([features[:, 3], features[:, 7], features[:, 3] + features[:, 7]], axis=1)
    selector = RReliefF(rule="top_k", k=1).fit(features, offsets)
    assert selector.weights_ is not None and selector.weights_.shape == (3, 10)
    assert selector.get_support(0, indices=True).tolist() == [3]
    assert selector.get_support(1, indices=True).tolist() == [7]
    np.testing.assert_array_equal(selector.transform(features, axis=1), features[:, [7]])
    with pytest.raises(RuntimeError):
        RReliefF().transform(features)
