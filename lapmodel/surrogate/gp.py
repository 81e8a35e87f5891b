"""Gaussian-process interpolation of a few dataset rows: what a regressor branch learns between them.

A Stackelberg dataset holds tens of solved rows of each order at the line, too few for a
network to learn a smooth surface from alone: fitted to the rows only, it bends between them
as its initial weights happen to fall. A Gaussian process (Rasmussen & Williams, "Gaussian
Processes for Machine Learning", MIT Press 2006, ch. 2 and 5) puts the smoothest surface
through them that its length scales allow, and the length scales are chosen by the rows'
marginal likelihood, not by hand. :func:`lapmodel.surrogate.train.train_two_part` asks the
process for its mean at points spread over the domain and fits the branch to those too, so the
network the race evaluates follows the process between the rows (and stays a network: the
race never evaluates the process).

Kernel: squared exponential with one length scale per input (ARD) and a noise term, on inputs
already scaled to [-1, 1] and a standardised target. The noise is not measurement noise (a
solve is deterministic) but what the smooth surface does not follow: the rows jump where the
follower's answer changes its kind inside one order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

LOG_BOUNDS = ((-4.0, 3.0),) * 3 + ((-3.0, 3.0), (-12.0, 0.0))
"""Bounds of the log hyperparameters: three length scales (scaled input units), the signal
variance and the noise variance (standardised target units)."""
STARTS = (0.2, 0.5, 1.0)
"""Initial length scales of the likelihood's local searches (fixed: the fit is deterministic)."""
JITTER = 1e-8


@dataclass(frozen=True, eq=False)
class GaussianProcess:
    """A fitted process: its rows, weights and hyperparameters.

    Attributes:
        x: the rows' inputs (n, 3), scaled.
        alpha: K^-1 (y - mean) / std, (n,).
        log_theta: log length scales (3), log signal variance, log noise variance.
        y_mean, y_std: the target's standardisation.
    """

    x: np.ndarray
    alpha: np.ndarray
    log_theta: np.ndarray
    y_mean: float
    y_std: float

    def mean(self, xs: np.ndarray) -> np.ndarray:
        """The posterior mean at inputs ``xs`` (m, 3), in the target's units."""
        return self.y_mean + self.y_std * (_kernel(xs, self.x, self.log_theta) @ self.alpha)


def _kernel(a: np.ndarray, b: np.ndarray, log_theta: np.ndarray) -> np.ndarray:
    scaled = 1.0 / np.exp(log_theta[:3])
    d2 = ((a[:, None, :] - b[None, :, :]) * scaled) ** 2
    return np.exp(log_theta[3]) * np.exp(-0.5 * d2.sum(axis=-1))


def _covariance(x: np.ndarray, log_theta: np.ndarray) -> np.ndarray:
    return _kernel(x, x, log_theta) + (np.exp(log_theta[4]) + JITTER) * np.eye(len(x))


def _negative_log_likelihood(log_theta: np.ndarray, x: np.ndarray, z: np.ndarray) -> float:
    try:
        c = cho_factor(_covariance(x, log_theta))
    except np.linalg.LinAlgError:
        return 1e10
    return float(0.5 * z @ cho_solve(c, z) + np.log(np.diag(c[0])).sum())


def fit_gp(x: np.ndarray, y: np.ndarray) -> GaussianProcess:
    """The process of rows ``(x, y)`` (x scaled, (n, 3); y one target, (n,)) whose
    hyperparameters maximise the marginal likelihood, best of :data:`STARTS`."""
    y_mean = float(np.mean(y))
    y_std = float(max(np.std(y), 1e-12))
    z = (y - y_mean) / y_std
    fits = [minimize(_negative_log_likelihood, np.r_[np.log([s, s, s]), 0.0, np.log(1e-2)], args=(x, z),
                     method="L-BFGS-B", bounds=LOG_BOUNDS) for s in STARTS]
    log_theta = min(fits, key=lambda f: f.fun).x
    alpha = cho_solve(cho_factor(_covariance(x, log_theta)), z)
    return GaussianProcess(x.copy(), alpha, log_theta, y_mean, y_std)
