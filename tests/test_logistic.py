"""The learned fusion's logistic regression: recovery of a known model, optimality, imputation, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from tprl.errors import TprlError
from tprl.logistic import fit_logistic

#: A known model on standardized features, and the features' raw scales and offsets.
TRUE_COEF = np.array([1.5, -0.5, 2.0, 0.0])
TRUE_INTERCEPT = -2.0
SCALE, OFFSET = np.array([1.0, 2.0, 0.5, 3.0]), np.array([0.0, 1.0, 2.0, 3.0])


def _known_model_samples(rng, n):
    X = rng.normal(size=(n, 4)) * SCALE + OFFSET
    Z = (X - X.mean(axis=0)) / X.std(axis=0)
    y = rng.random(n) < expit(Z @ TRUE_COEF + TRUE_INTERCEPT)
    return X, y


def test_the_fit_recovers_a_known_logistic_model(rng):
    X, y = _known_model_samples(rng, 50_000)
    model = fit_logistic(X, y, C=1.0)
    # standard errors about 0.02 at this n; the penalty (1 / (C n)) is negligible
    np.testing.assert_allclose(model.coef, TRUE_COEF, atol=0.08)
    # class-balanced weights: the intercept of equal priors, shifted by the log of the class ratio
    assert model.intercept == pytest.approx(TRUE_INTERCEPT + np.log((~y).sum() / y.sum()), abs=0.08)
    np.testing.assert_allclose(model.mean, X.mean(axis=0))
    np.testing.assert_allclose(model.std, X.std(axis=0))
    assert (model.n_positive, model.n_negative) == (int(y.sum()), int((~y).sum()))
    assert 0 < model.log_loss < np.log(2)
    # deterministic: the same data give the same model, bit for bit
    again = fit_logistic(X, y, C=1.0)
    assert again.coef.tobytes() == model.coef.tobytes() and again.intercept == model.intercept


def test_the_fit_is_the_minimum_of_the_penalized_balanced_log_loss(rng):
    X, y = _known_model_samples(rng, 300)
    C = 0.05
    model = fit_logistic(X, y, C=C)
    # stationarity: w = C sum_i s_i (t_i - p_i) z_i and sum_i s_i (t_i - p_i) = 0, s_i = n / (2 n_class)
    Z = (X - model.mean) / model.std
    residual = y - expit(Z @ model.coef + model.intercept)
    s = np.where(y, len(y) / (2 * y.sum()), len(y) / (2 * (~y).sum()))
    np.testing.assert_allclose(model.coef, C * Z.T @ (s * residual), atol=1e-7)
    assert abs(s @ residual) < 1e-6
    # a stronger penalty shrinks the coefficients
    assert np.linalg.norm(fit_logistic(X, y, C=C / 100).coef) < 0.2 * np.linalg.norm(model.coef)


def test_missing_features_are_imputed_with_the_training_medians(rng):
    X, y = _known_model_samples(rng, 2000)
    X[rng.random(X.shape) < 0.2] = np.nan
    X[:, 3] = np.nan                                   # a feature never observed
    model = fit_logistic(X, y, C=1.0, features=("a", "b", "c", "d"))
    assert model.features == ("a", "b", "c", "d")
    np.testing.assert_array_equal(model.median[:3], np.nanmedian(X[:, :3], axis=0))
    assert (model.median[3], model.std[3], model.coef[3]) == (0.0, 1.0, 0.0)
    assert np.isfinite(model.coef).all() and np.isfinite(model.intercept)
    filled = np.where(np.isnan(X), model.median, X)
    np.testing.assert_allclose(model.mean, filled.mean(axis=0))
    assert np.isfinite(model.log_odds(X)).all()
    np.testing.assert_array_equal(model.log_odds(X), model.log_odds(filled))
    # the fit is the fit of the imputed features
    np.testing.assert_allclose(fit_logistic(filled, y, C=1.0).coef, model.coef, atol=1e-9)
    # one sample (F,) or a batch (..., F)
    assert model.log_odds(X[0]) == pytest.approx(model.log_odds(X[:1])[0])
    assert model.log_odds(X.reshape(2, 1000, 4)).shape == (2, 1000)


def test_bad_input(rng):
    X, y = _known_model_samples(rng, 50)
    with pytest.raises(TprlError, match="needs samples of both classes; got 0 positive and 50 negative"):
        fit_logistic(X, np.zeros(50, bool), C=1.0)
    with pytest.raises(ValueError, match="C must be a positive number"):
        fit_logistic(X, y, C=0.0)
    with pytest.raises(TypeError, match="y must be bool"):
        fit_logistic(X, y.astype(int), C=1.0)
    with pytest.raises(ValueError, match="X must be"):
        fit_logistic(X[:, 0], y, C=1.0)
    with pytest.raises(ValueError, match="3 feature names for 4 features"):
        fit_logistic(X, y, C=1.0, features=("a", "b", "c"))
    bad = X.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="finite or NaN"):
        fit_logistic(bad, y, C=1.0)
    model = fit_logistic(X, y, C=1.0)
    with pytest.raises(ValueError, match="must have 4 features in its last axis"):
        model.log_odds(X[:, :3])
    with pytest.raises(ValueError, match="finite or NaN"):
        model.log_odds(bad)
