"""The numpy GP against scikit-learn's GaussianProcessRegressor(optimizer=None), and its batching."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor

from graspling.services.learner.gpr import (
    JITTER,
    AxisGP,
    KernelParams,
    choose_kernel,
    factorize,
    posterior,
    standardize,
)


def sklearn_prediction(params: KernelParams, inputs, targets, test_inputs):
    mean, scale = standardize(inputs)
    model = GaussianProcessRegressor(params.sklearn_kernel(), alpha=JITTER, normalize_y=True, optimizer=None).fit(
        (inputs - mean) / scale, targets
    )
    return model.predict((test_inputs - mean) / scale, return_std=True)


@pytest.fixture
def rows():
    rng = np.random.default_rng(0)
    inputs = rng.normal(size=(27, 5)) * [1.0, 2.0, 3.0, 0.1, 10.0] + [0, 1, 2, 3, 4]
    targets = 0.02 * inputs[:, 0] + 0.01 * np.sin(inputs[:, 1]) + 0.002 * rng.normal(size=27)
    return inputs, targets, rng.normal(size=(13, 5)) * 2


@pytest.mark.parametrize(
    "params",
    [
        KernelParams(0.8, (1.7,), 0.05),
        KernelParams(2.5, (0.6, 3.0, 40.0, 1.2, 900.0), 1e-5),
    ],
)
def test_posterior_matches_sklearn_without_optimizer(rows, params):
    inputs, targets, test_inputs = rows
    gp = AxisGP(params, inputs, targets)
    mean, std = gp.predict(test_inputs)
    expected_mean, expected_std = sklearn_prediction(params, inputs, targets, test_inputs)
    np.testing.assert_allclose(mean, expected_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(std, expected_std, rtol=1e-9, atol=1e-12)


def test_fitted_hyper_parameters_are_sklearns_and_fit_the_data(rows):
    inputs, targets, test_inputs = rows
    for kind in ("isotropic", "ard"):
        gp = AxisGP.fit(inputs, targets, kind, restarts=2, seed=1)
        assert len(gp.params.length_scales) == (1 if kind == "isotropic" else 5)
        mean, std = gp.predict(test_inputs)
        expected_mean, expected_std = sklearn_prediction(gp.params, inputs, targets, test_inputs)
        np.testing.assert_allclose(mean, expected_mean, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(std, expected_std, rtol=1e-9, atol=1e-12)
        in_sample, _ = gp.predict(inputs)
        assert np.abs(in_sample - targets).mean() < 0.5 * np.abs(targets - targets.mean()).mean()


def test_padding_and_unused_inputs_do_not_change_a_gp(rows):
    inputs, targets, test_inputs = rows
    params = KernelParams(1.3, (1.1,), 0.02)
    # Reference: rows 0..19 only, inputs 0, 2, 3 only.
    used_rows, used_inputs = np.arange(20), [0, 2, 3]
    expected_mean, expected_std = sklearn_prediction(
        params, inputs[np.ix_(used_rows, used_inputs)], targets[used_rows], test_inputs[:, used_inputs]
    )
    row_mask = np.zeros((1, 27), bool)
    row_mask[0, used_rows] = True
    input_mask = np.zeros((1, 5), bool)
    input_mask[0, used_inputs] = True
    factor = factorize(
        inputs[None], targets[None], np.full((1, 5), 1.1), np.array([1.3]), np.array([0.02]), row_mask, input_mask
    )
    mean, std = posterior(factor, test_inputs[None])
    np.testing.assert_allclose(mean[0], expected_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(std[0], expected_std, rtol=1e-9, atol=1e-12)


def test_a_gp_without_inputs_predicts_the_mean(rows):
    _, targets, _ = rows
    gp = AxisGP.fit(np.zeros((27, 0)), targets, restarts=0)
    mean, std = gp.predict(np.zeros((3, 0)))
    np.testing.assert_allclose(mean, targets.mean(), rtol=1e-3)
    assert np.all(std > 0)


def test_json_round_trip_predicts_bitwise_equal(rows):
    inputs, targets, test_inputs = rows
    gp = AxisGP.fit(inputs, targets, "ard", restarts=1)
    again = AxisGP.from_dict(json.loads(json.dumps(gp.to_dict())))
    assert again.params == gp.params
    for left, right in zip(gp.predict(test_inputs), again.predict(test_inputs), strict=True):
        assert np.array_equal(left, right)


def test_kernel_choice_prefers_ard_when_most_inputs_are_noise():
    rng = np.random.default_rng(5)
    inputs = rng.normal(size=(40, 6))
    targets = np.sin(2 * inputs[:, 0]) + 0.05 * rng.normal(size=40)  # only input 0 matters
    choice, scores = choose_kernel(inputs, targets, seed=0)
    assert choice == "ard" and scores["ard"] < scores["isotropic"]
    choice, _ = choose_kernel(inputs[:, :1], targets)
    assert choice == "isotropic"  # one input: nothing to choose
