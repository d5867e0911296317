"""Gaussian-process regression for one offset axis (thesis §5.3), fitted by scikit-learn, solved by numpy.

The kernel is the thesis' squared-exponential covariance plus white noise,

    k(x, x') = c * exp(-|x - x'|^2 / (2 l^2)) + s_n^2 delta(x, x')

written in scikit-learn as ``ConstantKernel(c) * RBF(l) + WhiteKernel(s_n^2)``, either isotropic (one ``l``,
the thesis' form) or ARD (one ``l`` per input). Inputs are standardised (zero mean, unit variance over the
training rows) and targets normalised (``normalize_y``), so the kernel's bounds do not depend on units.

Hyper-parameters are fitted with :class:`sklearn.gaussian_process.GaussianProcessRegressor` (L-BFGS on the
log marginal likelihood, with restarts from random points inside the bounds). Everything after that — the
Cholesky factor, the posterior mean and standard deviation — is computed by :func:`factorize` and
:func:`posterior`, plain numpy that is vectorised over a leading "fold" axis, so that cross-validation can
solve thousands of small GPs at once. Those functions reproduce
``GaussianProcessRegressor(kernel, optimizer=None, normalize_y=True).fit(X, y).predict(X*, return_std=True)``
(tests/learner/test_gpr.py holds them to it), including scikit-learn's ``alpha = 1e-10`` diagonal jitter and
its predictive variance, which contains the white-noise term (the spread of a new observation).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from threadpoolctl import threadpool_limits

# scikit-learn is imported where a fit needs it (``import_sklearn``), not here: its import is most of
# the learner's start-up time (1.7 of 2.1 CPU seconds), and the service answers before it is loaded.

KernelKind = Literal["isotropic", "ard"]

JITTER = 1e-10  # scikit-learn's default GaussianProcessRegressor(alpha=...): added to the diagonal
# Bounds in standardised units: inputs have unit variance and targets unit variance, so a length scale
# below 0.01 (a hundredth of a standard deviation) or a signal variance outside 1e-3..1e3 is not physical.
CONSTANT_BOUNDS = (1e-3, 1e3)
LENGTH_SCALE_BOUNDS = (1e-2, 1e3)
NOISE_BOUNDS = (1e-6, 1e1)


@dataclass(frozen=True)
class KernelParams:
    """Fitted hyper-parameters of ``Constant * RBF + White`` in standardised units."""

    constant: float  # signal variance c (of the normalised target)
    length_scales: tuple[float, ...]  # one value (isotropic) or one per input (ARD), standardised units
    noise: float  # white-noise variance s_n^2 (of the normalised target)

    @property
    def kind(self) -> KernelKind:
        return "isotropic" if len(self.length_scales) == 1 else "ard"

    def sklearn_kernel(self, fixed: bool = True) -> Any:
        """This kernel as a scikit-learn object (hyper-parameters fixed, or free inside the bounds)."""
        scales: float | np.ndarray = (
            self.length_scales[0] if len(self.length_scales) == 1 else np.array(self.length_scales)
        )
        Constant, RBF, WhiteKernel = _kernels()
        if fixed:
            return Constant(self.constant, "fixed") * RBF(scales, "fixed") + WhiteKernel(self.noise, "fixed")
        return Constant(self.constant, CONSTANT_BOUNDS) * RBF(scales, LENGTH_SCALE_BOUNDS) + WhiteKernel(
            self.noise, NOISE_BOUNDS
        )

    def scales_for(self, n_inputs: int) -> np.ndarray:
        """The length scale of every one of ``n_inputs`` inputs (an isotropic value repeated)."""
        if len(self.length_scales) == 1:
            return np.full(n_inputs, self.length_scales[0])
        if len(self.length_scales) != n_inputs:
            raise ValueError(f"{len(self.length_scales)} ARD length scales for {n_inputs} inputs")
        return np.asarray(self.length_scales, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {"constant": self.constant, "length_scales": list(self.length_scales), "noise": self.noise}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KernelParams:
        return cls(float(data["constant"]), tuple(float(v) for v in data["length_scales"]), float(data["noise"]))


def import_sklearn() -> None:
    """Load scikit-learn's Gaussian-process modules now (the service does so once it answers)."""
    _kernels()
    import sklearn.gaussian_process  # noqa: F401


def _kernels() -> tuple[Any, Any, Any]:
    from sklearn.gaussian_process.kernels import RBF, WhiteKernel
    from sklearn.gaussian_process.kernels import ConstantKernel as Constant

    return Constant, RBF, WhiteKernel


def one_blas_thread() -> threadpool_limits:
    """A context in which BLAS runs on one thread.

    These matrices are tiny (tens of rows): a second BLAS thread only adds hand-over cost, and on a shared
    2-core machine it made every L-BFGS fit 3-4x slower (measured). The learner's service sets this for
    the whole process; the heavy functions here set it themselves so they are fast when called directly.
    """
    return threadpool_limits(limits=1, user_api="blas")


def initial_params(n_inputs: int, kind: KernelKind) -> KernelParams:
    """Where the optimiser starts: unit signal, unit length scale(s), a tenth of the variance as noise."""
    scales = (1.0,) if kind == "isotropic" or n_inputs <= 1 else (1.0,) * n_inputs
    return KernelParams(1.0, scales, 0.1)


def standardize(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column means and standard deviations (ddof 0, 1 where constant), as scikit-learn's StandardScaler."""
    mean = values.mean(axis=0)
    scale = values.std(axis=0)
    return mean, np.where(scale > 0, scale, 1.0)


def fit_params(
    inputs: np.ndarray, targets: np.ndarray, kind: KernelKind = "isotropic", restarts: int = 4, seed: int = 0
) -> tuple[KernelParams, float]:
    """Maximum-marginal-likelihood hyper-parameters for (standardised here) ``inputs`` → ``targets``.

    Returns the parameters and the log marginal likelihood they reach. ``restarts`` extra L-BFGS runs start
    from random points inside the bounds (scikit-learn's ``n_restarts_optimizer``), seeded by ``seed``.
    An input matrix with no columns (no feature selected) is fitted as one constant column, which is the
    same GP: every pair of rows is at distance zero.
    """
    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    no_inputs = x.shape[1] == 0
    if no_inputs:
        x = np.zeros((len(x), 1))
        kind = "isotropic"
    mean, scale = standardize(x)
    start = initial_params(x.shape[1], kind)
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor

    model = GaussianProcessRegressor(
        start.sklearn_kernel(fixed=False),
        alpha=JITTER,
        normalize_y=True,
        n_restarts_optimizer=restarts,
        random_state=seed,
    )
    with warnings.catch_warnings(), one_blas_thread():
        # A hyper-parameter at its bound (e.g. an irrelevant ARD input's length scale at 1e3) is an
        # answer, not a fault; the bounds are documented above.
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit((x - mean) / scale, y)
    kernel = model.kernel_
    constant = float(kernel.k1.k1.constant_value)
    scales = np.atleast_1d(kernel.k1.k2.length_scale).astype(np.float64)
    noise = float(kernel.k2.noise_level)
    if no_inputs:
        scales = scales[:1]
    return KernelParams(constant, tuple(float(s) for s in scales), noise), float(model.log_marginal_likelihood_value_)


# ---------------------------------------------------------------------------------- batched posterior


@dataclass(frozen=True)
class Factorization:
    """Everything a batch of GPs needs to predict: standardisation, scaled inputs, Cholesky factor, weights.

    Shapes carry a leading batch axis ``b`` (folds); ``n`` training rows (padded rows are masked out), ``d``
    inputs.
    """

    input_mean: np.ndarray  # (b, d)
    input_scale: np.ndarray  # (b, d) standard deviation times length scale; inf where an input is off
    target_mean: np.ndarray  # (b,)
    target_scale: np.ndarray  # (b,)
    scaled_inputs: np.ndarray  # (b, n, d) training inputs, standardised and divided by the length scales
    row_mask: np.ndarray  # (b, n) 1.0 for real training rows, 0.0 for padding
    constant: np.ndarray  # (b,)
    noise: np.ndarray  # (b,)
    inverse_cholesky: np.ndarray  # (b, n, n) inverse of the lower Cholesky factor of K + (noise + jitter) I
    weights: np.ndarray  # (b, n) K^-1 y (normalised targets)


def factorize(
    inputs: np.ndarray,
    targets: np.ndarray,
    length_scales: np.ndarray,
    constant: np.ndarray,
    noise: np.ndarray,
    row_mask: np.ndarray | None = None,
    input_mask: np.ndarray | None = None,
) -> Factorization:
    """Condition a batch of GPs with fixed hyper-parameters on their training rows.

    ``inputs`` (b, n, d) raw values, ``targets`` (b, n); ``length_scales`` (b, d) or broadcastable;
    ``constant`` and ``noise`` (b,). ``row_mask`` (b, n) marks each GP's real training rows (others are
    padding and do not influence it); ``input_mask`` (b, d) marks the inputs each GP uses (the others are
    ignored, as if the column were absent). Standardisation statistics come from each GP's own rows.
    """
    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    batch, n_rows, n_inputs = x.shape
    rows = np.ones((batch, n_rows)) if row_mask is None else np.asarray(row_mask, dtype=np.float64)
    used = np.ones((batch, n_inputs), bool) if input_mask is None else np.asarray(input_mask, dtype=bool)
    counts = rows.sum(axis=1)
    input_mean = np.einsum("bn,bnd->bd", rows, x) / counts[:, None]
    input_std = np.sqrt(np.einsum("bn,bnd->bd", rows, (x - input_mean[:, None, :]) ** 2) / counts[:, None])
    input_std = np.where(input_std > 0, input_std, 1.0)
    scales = np.broadcast_to(np.asarray(length_scales, dtype=np.float64), (batch, n_inputs))
    input_scale = np.where(used, input_std * scales, np.inf)  # an unused input divides to 0
    scaled = np.where(used[:, None, :], (x - input_mean[:, None, :]) / input_scale[:, None, :], 0.0)
    target_mean = (rows * y).sum(axis=1) / counts
    target_std = np.sqrt((rows * (y - target_mean[:, None]) ** 2).sum(axis=1) / counts)
    target_scale = np.where(target_std > 0, target_std, 1.0)
    normalised = rows * (y - target_mean[:, None]) / target_scale[:, None]

    constant = np.broadcast_to(np.asarray(constant, dtype=np.float64), (batch,))
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), (batch,))
    covariance = constant[:, None, None] * np.exp(-0.5 * _squared_distances(scaled, scaled))
    covariance *= rows[:, :, None] * rows[:, None, :]
    diagonal = np.where(rows > 0, noise[:, None] + JITTER, 1.0)  # padding: an isolated unit variance
    covariance[:, np.arange(n_rows), np.arange(n_rows)] += diagonal
    cholesky = np.linalg.cholesky(covariance)
    # numpy's inverse loops over the batch in C (scipy's batched triangular solves loop in Python, ~1 ms
    # per matrix); the inverse of a Cholesky factor of these well-conditioned matrices is accurate to
    # ~1e-12 relative, which the tests hold against scikit-learn's cho_solve.
    inverse_cholesky = np.linalg.inv(cholesky)
    weights = np.einsum("bnk,bn->bk", inverse_cholesky, np.einsum("bkn,bn->bk", inverse_cholesky, normalised))
    return Factorization(
        input_mean, input_scale, target_mean, target_scale, scaled, rows, constant, noise, inverse_cholesky, weights
    )


def posterior(factor: Factorization, inputs: np.ndarray, with_std: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Predictive mean and standard deviation of a batch of GPs at ``inputs`` (b, m, d) raw values.

    ``with_std=False`` skips the variance (cross-validation needs only the mean) and returns None for it.
    """
    x = np.asarray(inputs, dtype=np.float64)
    scaled = (x - factor.input_mean[:, None, :]) / factor.input_scale[:, None, :]
    scaled = np.where(np.isfinite(factor.input_scale)[:, None, :], scaled, 0.0)
    cross = factor.constant[:, None, None] * np.exp(-0.5 * _squared_distances(scaled, factor.scaled_inputs))
    cross *= factor.row_mask[:, None, :]  # (b, m, n)
    mean = np.einsum("bmn,bn->bm", cross, factor.weights) * factor.target_scale[:, None]
    mean += factor.target_mean[:, None]
    if not with_std:
        return mean, None
    solved = np.einsum("bkn,bmn->bkm", factor.inverse_cholesky, cross)  # L^-1 K*^T
    variance = (factor.constant + factor.noise)[:, None] - np.einsum("bkm,bkm->bm", solved, solved)
    std = np.sqrt(np.maximum(variance, 0.0)) * factor.target_scale[:, None]
    return mean, std


def _squared_distances(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances between the rows of (b, m, d) and (b, n, d), clipped at zero."""
    cross = np.einsum("bmd,bnd->bmn", left, right)
    squared = (left**2).sum(axis=-1)[:, :, None] + (right**2).sum(axis=-1)[:, None, :] - 2.0 * cross
    return np.asarray(np.maximum(squared, 0.0))


# ------------------------------------------------------------------------------------- one-axis model


@dataclass
class AxisGP:
    """A GP for one axis: its training rows and fixed hyper-parameters, stored as data, solved on demand.

    Two AxisGPs built from equal data predict bitwise-equal results: nothing but these fields goes in.
    """

    params: KernelParams
    inputs: np.ndarray  # (n, d) raw training inputs
    targets: np.ndarray  # (n,) raw training targets
    log_marginal_likelihood: float = math.nan
    _factor: Factorization | None = None

    def __post_init__(self) -> None:
        # C order always, as from_dict builds them: numpy sums the same numbers in another layout in
        # another order, and a reloaded model must predict bitwise the same.
        self.inputs = np.array(self.inputs, dtype=np.float64, order="C")
        self.targets = np.array(self.targets, dtype=np.float64, order="C")

    def factor(self) -> Factorization:
        """The conditioned GP (computed once, then reused by every prediction)."""
        if self._factor is None:
            n_inputs = self.inputs.shape[1]
            self._factor = factorize(
                self.inputs[None],
                self.targets[None],
                self.params.scales_for(n_inputs)[None],
                np.array([self.params.constant]),
                np.array([self.params.noise]),
            )
        return self._factor

    def predict(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation (target units) at the rows of ``inputs`` (m, d)."""
        mean, std = posterior(self.factor(), np.asarray(inputs, dtype=np.float64)[None])
        assert std is not None
        return mean[0], std[0]

    @classmethod
    def fit(
        cls,
        inputs: np.ndarray,
        targets: np.ndarray,
        kind: KernelKind = "isotropic",
        restarts: int = 4,
        seed: int = 0,
    ) -> AxisGP:
        """Fit hyper-parameters by maximum marginal likelihood, then keep the rows."""
        inputs = np.array(inputs, dtype=np.float64)
        targets = np.array(targets, dtype=np.float64)
        params, likelihood = fit_params(inputs, targets, kind, restarts, seed)
        return cls(params, inputs, targets, likelihood)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kernel": "constant*rbf+white",
            "params": self.params.to_dict(),
            "inputs": self.inputs.tolist(),
            "targets": self.targets.tolist(),
            "log_marginal_likelihood": (
                None if math.isnan(self.log_marginal_likelihood) else self.log_marginal_likelihood
            ),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AxisGP:
        inputs = np.array(data["inputs"], dtype=np.float64)
        targets = np.array(data["targets"], dtype=np.float64)
        if inputs.ndim == 1:  # no inputs at all: json keeps [[], [], ...] as (n, 0) only when n > 0
            inputs = inputs.reshape(len(targets), -1)
        return cls(
            KernelParams.from_dict(data["params"]),
            inputs,
            targets,
            float(data.get("log_marginal_likelihood") or math.nan),
        )


def choose_kernel(
    inputs: np.ndarray, targets: np.ndarray, folds: int = 3, repeats: int = 2, seed: int = 0
) -> tuple[KernelKind, dict[str, float]]:
    """Isotropic or ARD, whichever predicts held-out rows better: k-fold CV with per-fold refits.

    Each fold refits the hyper-parameters on its training rows (one L-BFGS run from the default start, no
    restarts, to keep it cheap) and scores the mean absolute error on its test rows. Ties and anything
    within 2 % go to the isotropic kernel: fewer hyper-parameters, the thesis' form. Returns the choice and
    both mean errors (target units).
    """
    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    if x.shape[1] <= 1 or len(y) < 2 * folds:
        return "isotropic", {}
    rng = np.random.default_rng(seed)
    errors: dict[str, list[float]] = {"isotropic": [], "ard": []}
    for _ in range(repeats):
        parts = np.array_split(rng.permutation(len(y)), folds)
        for test in parts:
            train = np.setdiff1d(np.arange(len(y)), test)
            for kind in ("isotropic", "ard"):
                gp = AxisGP.fit(x[train], y[train], kind, restarts=0)
                mean, _ = gp.predict(x[test])
                errors[kind].extend(np.abs(mean - y[test]).tolist())
    scores = {kind: float(np.mean(v)) for kind, v in errors.items()}
    return ("ard" if scores["ard"] < 0.98 * scores["isotropic"] else "isotropic"), scores
