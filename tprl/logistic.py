"""L2-regularized logistic regression with class-balanced sample weights, on numpy and scipy.

The model of the learned score fusion (``fusion_learned`` in
:mod:`tprl.matching`): the log-odds that a pair of faces is of one subject,
from the pair's distances.  :func:`fit_logistic` fits it; a
:class:`LogisticModel` evaluates it.

The features may be missing (NaN: a curve one of the faces cannot use).  A
missing value is imputed with the training median of its feature, then every
feature is standardized by its training mean and standard deviation (of the
imputed column), so that no NaN reaches the linear model and one penalty
suits every feature.  The fit minimizes

    (1/2) |w|^2 + C sum_i s_i log(1 + exp(-y_i (w . z_i + b)))

over the coefficients ``w`` of the standardized features ``z_i`` and the
intercept ``b`` (not penalized), with ``y_i = +1`` for a positive (genuine)
pair and ``-1`` for a negative (impostor) one, and the class-balanced sample
weights ``s_i = n / (2 n_{y_i})``: each class weighs as much as the other,
however many impostor pairs there are.  This is scikit-learn's
``LogisticRegression(C=C, class_weight="balanced")``; the solver is scipy's
``trust-exact`` Newton method on the exact gradient and Hessian of the strictly
convex objective, from zero: deterministic, and converged to a gradient of
:data:`GRADIENT_TOLERANCE`.

With balanced weights the intercept is that of equal priors: for data drawn
from a logistic model with intercept ``b0``, the fit tends to
``b0 + log(n_negative / n_positive)``, with the same coefficients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit

from .errors import TprlError

__all__ = ["GRADIENT_TOLERANCE", "LogisticModel", "fit_logistic"]

#: The fit stops when the largest component of the gradient of the objective (divided by the number of
#: samples) is below this.
GRADIENT_TOLERANCE = 1e-10
#: A fit whose gradient stays above this (the solver stopped on rounding) is not converged.
_ACCEPTED_GRADIENT = 1e-7


@dataclass(frozen=True, eq=False)
class LogisticModel:
    """A fitted logistic regression: log-odds of the positive class from raw features (NaN allowed).

    Attributes
    ----------
    coef : (F,) float64
        Coefficients of the standardized features.
    intercept : float
    mean, std : (F,) float64
        The training mean and standard deviation (positive) of each feature, after imputation.
    median : (F,) float64
        The training median of each feature, which replaces a missing (NaN) value.
    features : tuple of str
        The name of each feature, in order.
    C : float
        The inverse regularization strength it was fitted with.
    n_positive, n_negative : int
        The training samples of each class.
    log_loss : float
        Its class-balanced mean log-loss on the training samples (natural log; the penalty not included).
    """

    coef: np.ndarray
    intercept: float
    mean: np.ndarray
    std: np.ndarray
    median: np.ndarray
    features: tuple
    C: float
    n_positive: int
    n_negative: int
    log_loss: float

    def standardized(self, X) -> np.ndarray:
        """The features ``X`` (..., F), NaN imputed with the training medians, standardized."""
        X = np.asarray(X, dtype=np.float64)
        if X.shape[-1:] != self.coef.shape:
            raise ValueError(f"X must have {self.coef.size} features in its last axis (one per name in "
                             f"features); got shape {X.shape}")
        if np.isinf(X).any():
            raise ValueError("features must be finite or NaN (missing); got an infinite value")
        return (np.where(np.isnan(X), self.median, X) - self.mean) / self.std

    def log_odds(self, X) -> np.ndarray:
        """The log-odds of the positive class, (...,) float64, for features ``X`` (..., F)."""
        return self.standardized(X) @ self.coef + self.intercept


def fit_logistic(X, y, *, C: float, features=None) -> LogisticModel:
    """Fit a class-balanced, L2-regularized logistic regression (see the module's docstring).

    Parameters
    ----------
    X : (n, F) float64
        The features of the training samples; NaN where missing.  A feature
        missing from every sample gets median 0 and is constant after imputation:
        it gets standard deviation 1 and coefficient 0 (no effect).
    y : (n,) bool
        True for the positive class (genuine pairs).
    C : float
        Inverse regularization strength, positive.
    features : sequence of str, optional
        The features' names (default ``"x0"``, ``"x1"``, ...).

    Returns
    -------
    LogisticModel
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    if X.ndim != 2 or y.shape != (X.shape[0],):
        raise ValueError(f"X must be (n, F) and y (n,); got {X.shape} and {y.shape}")
    if y.dtype != bool:
        raise TypeError(f"y must be bool (True: positive); got {y.dtype}")
    if np.isinf(X).any():
        raise ValueError("features must be finite or NaN (missing); got an infinite value")
    if isinstance(C, bool) or not isinstance(C, (int, float)) or not math.isfinite(C) or C <= 0:
        raise ValueError(f"C must be a positive number; got {C!r}")
    features = tuple(f"x{i}" for i in range(X.shape[1])) if features is None else tuple(map(str, features))
    if len(features) != X.shape[1]:
        raise ValueError(f"{len(features)} feature names for {X.shape[1]} features")
    n, n_positive = len(y), int(y.sum())
    if n_positive == 0 or n_positive == n:
        raise TprlError(f"a logistic regression needs samples of both classes; got {n_positive} positive and "
                        f"{n - n_positive} negative")
    observed = ~np.isnan(X).all(axis=0)
    median = np.zeros(X.shape[1])
    median[observed] = np.nanmedian(X[:, observed], axis=0)
    filled = np.where(np.isnan(X), median, X)
    mean = filled.mean(axis=0)
    std = filled.std(axis=0)
    std = np.where(std > 0, std, 1.0)
    Z = np.hstack([(filled - mean) / std, np.ones((n, 1))])       # the last column: the intercept
    sign = np.where(y, 1.0, -1.0)
    s = np.where(y, n / (2.0 * n_positive), n / (2.0 * (n - n_positive))) / n   # sums to 1
    penalty = np.ones(Z.shape[1]) / (C * n)
    penalty[-1] = 0.0

    def objective(theta):
        margin = sign * (Z @ theta)
        loss = s @ np.logaddexp(0.0, -margin)
        gradient = Z.T @ (-s * sign * expit(-margin)) + penalty * theta
        return loss + 0.5 * penalty @ theta ** 2, gradient

    def hessian(theta):
        p = expit(Z @ theta)
        return (Z * (s * p * (1.0 - p))[:, None]).T @ Z + np.diag(penalty)

    found = minimize(objective, np.zeros(Z.shape[1]), jac=True, hess=hessian, method="trust-exact",
                     options={"gtol": GRADIENT_TOLERANCE, "maxiter": 1000})
    gradient = np.max(np.abs(objective(found.x)[1]))
    if not gradient <= _ACCEPTED_GRADIENT:
        raise TprlError(f"the logistic regression did not converge ({found.message}; largest gradient "
                        f"{gradient:.3g} after {found.nit} iterations)")
    theta = found.x
    log_loss = float(s @ np.logaddexp(0.0, -sign * (Z @ theta)))
    return LogisticModel(theta[:-1].copy(), float(theta[-1]), mean, std, median, features, float(C), n_positive,
                         n - n_positive, log_loss)
