"""Extrapolation of a resolution series (validation.analysis.extrapolation) on synthetic data with a known
answer: f(h) = f_inf + c h^2 with known noise gives back f_inf, the order and every setting's error
within their stated standard errors; exact fits, a series not yet asymptotic, refusals."""
from __future__ import annotations

import math

import numpy as np
import pytest

from validation.analysis.extrapolation import fit_resolution, relative_error
from validation.analysis.measure import block_mean

SCALES = np.array([1.0, 1.5, 2.0, 3.0, 4.0])  # h = 1/s


def test_noisy_quadratic_series_gives_back_f_inf_and_the_errors_within_their_standard_errors():
    f_inf, c, sigma = 0.9, 0.4, 2e-3
    true = f_inf + c * SCALES ** -2.0
    rng = np.random.default_rng(7)
    z_inf, z_err, orders = [], [], []
    for _ in range(200):
        f = true + rng.normal(0.0, sigma, len(SCALES))
        fit = fit_resolution(SCALES, f, np.full(len(SCALES), sigma))
        assert fit is not None and fit.weighted and fit.dof == 2 and fit.scales == tuple(SCALES)
        z_inf.append(abs(fit.f_inf - f_inf) / fit.f_inf_se)
        orders.append(fit.p)
        for j in range(len(SCALES)):
            e, se = relative_error(f[j], sigma, fit.f_inf, fit.f_inf_se)
            assert e != 0.0 and se > 0.0  # the finest setting too: a real error with a bar
            z_err.append(abs(e - (true[j] / f_inf - 1.0)) / se)
    z_inf, z_err = np.array(z_inf), np.array(z_err)
    # the stated standard error is the real one: ~68 % within 1 se (a little more: the Birge
    # ratio only ever widens it), ~95 % within 2 se
    assert 0.6 <= np.mean(z_inf < 1) <= 0.85, np.mean(z_inf < 1)
    assert np.mean(z_inf < 2) >= 0.9
    # errors: conservative (a point of the fit is correlated with f_inf), never overconfident
    assert np.mean(z_err < 1) >= 0.68 and np.mean(z_err < 2) >= 0.95
    assert np.median(orders) == pytest.approx(2.0, abs=0.05)


def test_exact_series_three_points_and_the_unweighted_error():
    f = 1.0 + 0.7 * SCALES ** -1.0
    fit = fit_resolution(SCALES[:3], f[:3])
    assert fit.f_inf == pytest.approx(1.0, rel=1e-7) and fit.p == pytest.approx(1.0, rel=1e-6)
    assert fit.dof == 0 and math.isnan(fit.f_inf_se)  # an exact fit says nothing of its uncertainty
    fit = fit_resolution(SCALES[:3], f[:3], [1e-3] * 3)
    assert fit.weighted and 0 < fit.f_inf_se < 0.1  # ... the points' errors do
    fit = fit_resolution(SCALES, f)  # unweighted, 2 dof: the residuals (zero here) give the error
    assert fit.f_inf_se == pytest.approx(0.0, abs=1e-6) and fit(4.0) == pytest.approx(f[-1])


def test_the_coarsest_scales_are_dropped_until_the_series_is_asymptotic():
    # shear-like: s = 1 sits below the power law through the finer points (D crosses the limit late)
    f = 0.9 + 0.2 * SCALES ** -1.2
    f[0] = 1.052
    fit = fit_resolution(SCALES, f)
    assert fit.scales == (1.5, 2.0, 3.0, 4.0)
    assert fit.f_inf == pytest.approx(0.9, rel=1e-6) and fit.p == pytest.approx(1.2, rel=1e-5)


def test_a_weighted_fit_drops_a_coarse_scale_its_errors_cannot_explain():
    """The H100 shear series's shape: D falls 1.052, 1.025, 0.989, 0.955, 0.938 with errors of
    1e-3 to 1e-4. The five-point fit finds a valid-looking order (about 0.5) but a chi^2 hundreds of
    times its degrees of freedom: s = 1 is off the power law of the finer four. The fit drops it and
    gives the law through s >= 1.5 back."""
    f = 0.9 + 0.2 * SCALES ** -1.2
    f[0] = 1.052
    se = np.array([1.1e-3, 6e-4, 3.6e-4, 2.6e-4, 1.0e-4])
    fit = fit_resolution(SCALES, f, se)
    assert fit.weighted and fit.scales == (1.5, 2.0, 3.0, 4.0)
    assert fit.f_inf == pytest.approx(0.9, rel=1e-6) and fit.p == pytest.approx(1.2, rel=1e-5)
    # the same points with errors 100 x larger explain the offset of s = 1: all five are kept
    assert fit_resolution(SCALES, f, 100 * se).scales == tuple(SCALES)


def test_no_fit_outside_the_asymptotic_range_and_refusals():
    # increments that grow with resolution: no order, no limit
    assert fit_resolution([1.0, 1.5, 2.0], [1.05, 1.03, 0.989]) is None
    assert fit_resolution([1.0, 2.0], [1.2, 1.1]) is None  # two points
    fit = fit_resolution([1.0, 2.0, 3.0, 4.0], [1.2, math.nan, 1 + 0.2 / 3, 1.05])  # NaN left out
    assert fit.scales == (1.0, 3.0, 4.0) and fit.f_inf == pytest.approx(1.0, rel=1e-6)
    with pytest.raises(ValueError, match="lengths differ"):
        fit_resolution([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="> 0"):
        fit_resolution([0.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="distinct"):
        fit_resolution([1.0, 2.0, 2.0], [1.0, 2.0, 3.0])


def test_relative_error_propagates_both_errors():
    e, se = relative_error(1.1, 0.01, 1.0, 0.02)
    assert e == pytest.approx(0.1) and se == pytest.approx(math.hypot(0.01, 1.1 * 0.02))
    assert relative_error(2.0, 0.0, 2.0, 0.0) == (0.0, 0.0)
    with pytest.raises(ValueError, match="non-zero"):
        relative_error(1.0, 0.1, 0.0, 0.1)


def test_block_mean_is_the_batch_means_error():
    x = np.repeat([1.0, 2.0, 3.0, 4.0], 5)  # four blocks, each constant
    m, se = block_mean(x, 4)
    assert m == pytest.approx(2.5) and se == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    with pytest.raises(ValueError, match="2 \\* n_blocks"):
        block_mean(x[:7], 4)
