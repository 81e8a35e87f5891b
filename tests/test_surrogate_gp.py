"""The Gaussian process a two-part regressor's branches follow between their rows."""

from __future__ import annotations

import numpy as np

from lapmodel.surrogate.gp import LOG_BOUNDS, fit_gp


def _smooth(x: np.ndarray) -> np.ndarray:
    return np.sin(2.0 * x[:, 0]) + 0.5 * x[:, 1] ** 2 - 0.3 * x[:, 2]


def test_it_interpolates_a_smooth_surface_from_few_rows():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (40, 3))
    gp = fit_gp(x, 3.0 + 2.0 * _smooth(x))
    xs = rng.uniform(-1, 1, (500, 3))
    err = gp.mean(xs) - (3.0 + 2.0 * _smooth(xs))
    # 40 rows of a smooth function in three inputs: a few hundredths of its range of ~6
    assert np.sqrt(np.mean(err**2)) < 0.1
    # at the rows themselves, the small noise the likelihood picks leaves them nearly exact
    assert np.max(np.abs(gp.mean(x) - (3.0 + 2.0 * _smooth(x)))) < 0.02


def test_an_input_the_target_ignores_gets_a_long_length_scale():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (40, 3))
    gp = fit_gp(x, np.sin(2.0 * x[:, 0]))
    scales = np.exp(gp.log_theta[:3])
    assert scales[1] > 5 * scales[0] and scales[2] > 5 * scales[0]
    assert all(lo <= v <= hi for v, (lo, hi) in zip(gp.log_theta, LOG_BOUNDS, strict=True))


def test_noise_it_cannot_follow_is_smoothed_not_chased():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (60, 3))
    y = _smooth(x) + np.where(rng.uniform(size=60) < 0.5, 0.3, -0.3)   # a jump the surface cannot hold
    gp = fit_gp(x, y)
    assert np.exp(gp.log_theta[4]) > 1e-3   # the likelihood calls it noise
    xs = rng.uniform(-1, 1, (500, 3))
    assert np.sqrt(np.mean((gp.mean(xs) - _smooth(xs)) ** 2)) < 0.3


def test_the_fit_is_deterministic():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (30, 3))
    y = _smooth(x)
    a, b = fit_gp(x, y), fit_gp(x, y)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    np.testing.assert_array_equal(a.log_theta, b.log_theta)
