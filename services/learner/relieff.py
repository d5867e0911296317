"""RReliefF: the relevance of each feature to a continuous target (Robnik-Šikonja & Kononenko, 1997).

The thesis (§5.2, Algorithm 1) uses ReliefF with 10 nearest hits and misses. Hits and misses are defined for
class labels only, and the thesis' labels are continuous offsets, so graspling uses the regression variant,
RReliefF, which replaces "is the neighbour of the same class" by the probability that the target differs,
estimated from the neighbours' target differences:

    N_dC     = sum_i sum_j d_ij diff(y, i, j)
    N_dA     = sum_i sum_j d_ij diff(A, i, j)
    N_dC&dA  = sum_i sum_j d_ij diff(y, i, j) diff(A, i, j)
    W[A]     = N_dC&dA / N_dC  -  (N_dA - N_dC&dA) / (m - N_dC)

where ``j`` runs over the ``k`` nearest neighbours of instance ``i`` (k = 10 as in the thesis), ``d_ij = 1/k``
(uniform, like the thesis' 1/10), ``diff`` is the absolute difference scaled by the range of the feature or
target over the fitted rows (the "normalised" features of Algorithm 1), and the neighbours are found by the
Manhattan distance over the normalised features. Every instance is visited once (``m = n``) instead of
``m`` random draws, so the weights are deterministic.

All of it is vectorised with numpy, and :func:`rrelieff_weights` computes the weights of many row subsets
(cross-validation folds) in one pass: the pairwise absolute differences are computed once, and every
subset's sums are matrix products over them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

THESIS_NEIGHBOURS = 10  # Algorithm 1: "Find 10 feature vectors closest to f_l"
THESIS_TOP = 20  # §5.4.3: "their weights are in the top-20 highest weights for each offset"
THESIS_COUNT = 7  # §5.4.3: "7 features were selected"

SelectionRule = Literal["top_k", "threshold", "thesis"]

# Bound on the elements of one chunk's largest temporary (subsets x rows x rows x targets), ~128 MB of f8.
_CHUNK_ELEMENTS = 1 << 24


def rrelieff_weights(
    features: np.ndarray,
    targets: np.ndarray,
    n_neighbors: int = THESIS_NEIGHBOURS,
    subsets: np.ndarray | None = None,
) -> np.ndarray:
    """RReliefF weights of every feature for every target column, on every row subset.

    ``features`` is (n, d), ``targets`` (n,) or (n, t). ``subsets`` is an optional boolean (s, n) array, one
    row per subset of the instances to fit on (e.g. the training rows of each cross-validation fold);
    without it the weights are fitted on all rows. Normalisation ranges and neighbours are computed inside
    each subset, so rows outside it never influence its weights.

    Returns (t, d) weights without ``subsets``, (s, t, d) with them. A feature that is constant over a
    subset gets weight 0; so does every feature when the target is constant.
    """
    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    single_target = y.ndim == 1
    if single_target:
        y = y[:, None]
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y):
        raise ValueError(f"features must be (n, d) and targets (n,) or (n, t); got {x.shape} and {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("features and targets must be finite")
    n_rows, n_features = x.shape
    n_targets = y.shape[1]
    single_subset = subsets is None
    masks = np.ones((1, n_rows), dtype=bool) if subsets is None else np.asarray(subsets, dtype=bool)
    if masks.ndim != 2 or masks.shape[1] != n_rows:
        raise ValueError(f"subsets must be (s, {n_rows}); got {masks.shape}")
    n_subsets = len(masks)

    inv_feature_range = _inverse_ranges(x, masks)  # (s, d)
    inv_target_range = _inverse_ranges(y, masks)  # (s, t)
    counts = masks.sum(axis=1)
    neighbours = np.minimum(n_neighbors, counts - 1)  # per subset; 0 when a subset has < 2 rows
    neighbour_weight = np.where(neighbours > 0, 1.0 / np.maximum(neighbours, 1), 0.0)

    n_dc = np.zeros((n_subsets, n_targets))
    n_da = np.zeros((n_subsets, n_features))
    n_dcda = np.zeros((n_subsets, n_targets, n_features))
    per_row = n_subsets * n_rows * max(n_targets, 1) + n_rows * n_features
    chunk = max(1, min(n_rows, _CHUNK_ELEMENTS // max(per_row, 1)))
    ranks_of = np.arange(n_rows)
    for start in range(0, n_rows, chunk):
        rows = slice(start, min(start + chunk, n_rows))
        feature_diff = np.abs(x[rows, None, :] - x[None, :, :])  # (c, n, d), raw
        target_diff = np.abs(y[rows, None, :] - y[None, :, :])  # (c, n, t), raw
        distance = np.einsum("cnd,sd->scn", feature_diff, inv_feature_range, optimize=True)
        distance[~np.broadcast_to(masks[:, None, :], distance.shape)] = np.inf
        own = np.arange(rows.start, rows.stop)
        distance[:, own - start, own] = np.inf  # an instance is not its own neighbour
        # Rank of every candidate by distance; a stable sort breaks ties by row index, deterministically.
        order = np.argsort(distance, axis=-1, kind="stable")
        ranks = np.empty_like(order)
        np.put_along_axis(ranks, order, np.broadcast_to(ranks_of, order.shape), axis=-1)
        weight = (ranks < neighbours[:, None, None]) * neighbour_weight[:, None, None]
        weight *= masks[:, rows, None]  # only instances inside the subset are visited
        scaled_target = target_diff[None, :, :, :] * inv_target_range[:, None, None, :]  # (s, c, n, t)
        weighted_target = weight[..., None] * scaled_target
        n_dc += weighted_target.sum(axis=(1, 2))
        n_da += np.einsum("scn,cnd->sd", weight, feature_diff, optimize=True)
        n_dcda += np.einsum("scnt,cnd->std", weighted_target, feature_diff, optimize=True)
    n_da *= inv_feature_range
    n_dcda *= inv_feature_range[:, None, :]

    visited = (counts * (neighbours > 0)).astype(np.float64)[:, None]  # m: instances with neighbours
    with np.errstate(divide="ignore", invalid="ignore"):
        first = np.where(n_dc[..., None] > 0, n_dcda / n_dc[..., None], 0.0)
        rest = (visited - n_dc)[..., None]
        second = np.where(rest > 0, (n_da[:, None, :] - n_dcda) / rest, 0.0)
    weights = first - second
    weights[np.broadcast_to((n_dc <= 0)[..., None], weights.shape)] = 0.0
    if single_target:
        weights = weights[:, :1, :]
    if single_subset:
        return np.asarray(weights[0])
    return weights


def _inverse_ranges(values: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """1 / (max - min) of every column over every subset's rows; 0 where the column is constant."""
    inside = masks[:, :, None]
    high = np.where(inside, values[None], -np.inf).max(axis=1)
    low = np.where(inside, values[None], np.inf).min(axis=1)
    spread = high - low
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(spread) & (spread > 0), 1.0 / spread, 0.0)


def feature_ranks(weights: np.ndarray) -> np.ndarray:
    """Rank (0 = most relevant) of every feature along the last axis; ties broken by feature index."""
    order = np.argsort(-weights, axis=-1, kind="stable")
    ranks = np.empty_like(order)
    np.put_along_axis(ranks, order, np.broadcast_to(np.arange(weights.shape[-1]), order.shape), axis=-1)
    return ranks


def selection_masks(
    weights: np.ndarray,
    rule: SelectionRule,
    k: int = THESIS_COUNT,
    threshold: float = 0.04,
    top: int = THESIS_TOP,
) -> np.ndarray:
    """Which features each axis keeps under a selection rule, as a boolean array shaped like ``weights``.

    ``weights`` is (..., t, d): any leading axes (e.g. folds), then one row per target axis.

    * ``top_k``: each axis keeps its own ``k`` highest weights.
    * ``threshold``: each axis keeps the features whose weight is >= ``threshold``.
    * ``thesis`` (§5.4.3): one set for all axes — the features that are in the ``top`` (20) of every
      axis' ranking, best mean rank first, ``k`` (7) of them; when fewer than ``k`` are common to all
      top lists the set is filled with the remaining features of best mean rank.
    """
    weights = np.asarray(weights, dtype=np.float64)
    n_features = weights.shape[-1]
    if rule == "threshold":
        return weights >= threshold
    ranks = feature_ranks(weights)
    if rule == "top_k":
        return np.asarray(ranks < min(k, n_features))
    if rule == "thesis":
        common = (ranks < top).all(axis=-2)  # (..., d)
        mean_rank = ranks.mean(axis=-2)
        # Common features sort before all others; inside each group the best mean rank comes first.
        score = np.where(common, mean_rank, mean_rank + n_features)
        chosen = feature_ranks(-score) < min(k, n_features)
        return np.broadcast_to(chosen[..., None, :], weights.shape).copy()
    raise ValueError(f"unknown selection rule {rule!r}; use top_k, threshold or thesis")


@dataclass
class RReliefF:
    """A scikit-learn-style transformer: RReliefF weights per target axis and a feature selection.

    >>> selector = RReliefF(rule="top_k", k=2).fit(features, offsets)   # offsets (n, 3)
    >>> selector.weights_          # (3, d): one weight vector per axis
    >>> selector.support_          # (3, d) booleans: the features each axis keeps
    >>> selector.transform(features, axis=0)   # the columns axis 0 keeps
    """

    n_neighbors: int = THESIS_NEIGHBOURS
    rule: SelectionRule = "thesis"
    k: int = THESIS_COUNT  # features per axis for top_k / in the one set for thesis
    threshold: float = 0.04  # relevancy threshold for rule = threshold
    top: int = THESIS_TOP  # ranking depth of the thesis rule
    weights_: np.ndarray | None = None
    support_: np.ndarray | None = None

    def fit(self, features: np.ndarray, targets: np.ndarray) -> RReliefF:
        """Compute the weights of every feature for every target column, then the selection."""
        targets = np.asarray(targets, dtype=np.float64)
        weights = rrelieff_weights(features, targets, self.n_neighbors)
        self.weights_ = weights
        self.support_ = selection_masks(weights, self.rule, self.k, self.threshold, self.top)
        return self

    def get_support(self, axis: int = 0, indices: bool = False) -> np.ndarray:
        """The features axis ``axis`` keeps: a boolean mask, or their indices ordered by weight."""
        support, weights = self._fitted()
        if not indices:
            return np.asarray(support[axis])
        chosen = np.flatnonzero(support[axis])
        return chosen[np.argsort(-weights[axis, chosen], kind="stable")]

    def transform(self, features: np.ndarray, axis: int = 0) -> np.ndarray:
        """The columns of ``features`` that axis ``axis`` keeps, most relevant first."""
        return np.asarray(features)[:, self.get_support(axis, indices=True)]

    def fit_transform(self, features: np.ndarray, targets: np.ndarray, axis: int = 0) -> np.ndarray:
        """:meth:`fit`, then :meth:`transform` for one axis."""
        return self.fit(features, targets).transform(features, axis)

    def _fitted(self) -> tuple[np.ndarray, np.ndarray]:
        if self.weights_ is None or self.support_ is None:
            raise RuntimeError("RReliefF is not fitted yet; call fit(features, targets) first")
        return self.support_, self.weights_
