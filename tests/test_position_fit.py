"""The velocity at a common position (validation.analysis.position_fit) on synthetic trajectories
with a known answer: an exact polynomial, a drift field integrated from the same start at +-F_g
(where the straight-line slopes are biased and the common-position odd part is not), the error's
coverage under white noise, and the record round trip."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from validation.analysis.measure import fit_drift, odd_even
from validation.analysis.position_fit import (FIELD_UNITS, fit_fields, fit_from_fields, fit_trajectory,
                                              odd_even_at, velocity_at)


def test_exact_quadratic_gives_its_derivative_at_the_position():
    t = np.linspace(100.0, 900.0, 401)
    x = 12.0 - 2e-3 * (t - 100.0) - 1.5e-6 * (t - 100.0) ** 2
    fit = fit_trajectory(t, x)
    # x* = 11.0 is passed at the root of 12 - 2e-3 tau - 1.5e-6 tau^2 = 11
    tau = (-2e-3 + math.sqrt(4e-6 + 4 * 1.5e-6 * 1.0)) / (2 * 1.5e-6)
    v, se = velocity_at(fit, 11.0)
    assert v == pytest.approx(-2e-3 - 3e-6 * tau, rel=1e-9)
    assert se < 1e-12
    assert all(math.isnan(a) for a in velocity_at(fit, 12.5))  # beyond the window's positions


def _pair(v_even, v_odd, x0, t_end, n):
    """Trajectories dx/dt = v_even(x) -+ v_odd from x0 (the heavy run, F_g < 0, is the + v_odd one)."""
    t = np.linspace(0.0, t_end, n)
    heavy = solve_ivp(lambda _, y: [v_even(y[0]) + v_odd], (0, t_end), [x0], t_eval=t, rtol=1e-11, atol=1e-13).y[0]
    light = solve_ivp(lambda _, y: [v_even(y[0]) - v_odd], (0, t_end), [x0], t_eval=t, rtol=1e-11, atol=1e-13).y[0]
    return t, light, heavy


def test_common_position_removes_the_bias_of_two_slopes():
    """Near a wall the F_g-free drift changes fast with x (here -1e-5 (x/10)^3); the two runs at
    +-F_g drift apart, so the difference of their straight-line slopes is not 2 v_odd at one
    position. Evaluated at one x* on both fits the odd part is v_odd to 1 %. The numbers are those
    of the comparison's reduced case at 0.7 d (d = 20: v_even ~ -1.8e-4, v_odd ~ 7e-6, 8000 steps)."""
    v_even = lambda x: -1.8e-4 * (x / 13.0) ** 3  # noqa: E731
    v_odd = 7e-6
    t, light, heavy = _pair(v_even, v_odd, 14.0, 8000.0, 321)
    start = 40
    fl, fh = fit_drift(t, light, start, warn=False), fit_drift(t, heavy, start, warn=False)
    old, *_ = odd_even(fh.v, fh.stderr, fl.v, fl.stderr)
    x_star = 0.5 * (fl.x_mean + fh.x_mean)
    vo, so, ve, _ = odd_even_at(fit_trajectory(t, light, start), fit_trajectory(t, heavy, start), x_star)
    assert vo == pytest.approx(v_odd, rel=0.01)
    assert ve == pytest.approx(v_even(x_star), rel=0.01)
    assert abs(old - v_odd) > 0.1 * v_odd  # the straight lines at two positions are off by > 10 %


def test_error_covers_white_noise():
    """With white noise on a quadratic trajectory the reported error is the scatter of the
    estimate: the z-scores of 300 repetitions have a standard deviation within 0.8 ... 1.25."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1000.0, 320)
    truth_x = lambda tt: 10.0 - 5e-3 * tt + 2e-6 * tt ** 2  # noqa: E731
    x_star = float(truth_x(500.0))
    v_true = -5e-3 + 4e-6 * 500.0
    z = []
    for _ in range(300):
        x = truth_x(t) + rng.normal(0.0, 0.02, t.size)
        v, se = velocity_at(fit_trajectory(t, x, n_blocks=16), x_star)
        z.append((v - v_true) / se)
    assert 0.8 < np.std(z) < 1.25
    assert abs(np.mean(z)) < 0.25


def test_fields_round_trip_and_units():
    t = np.linspace(0.0, 10.0, 200)
    fit = fit_trajectory(t, 3.0 + 0.1 * t + 0.01 * t ** 2 + 0.001 * np.sin(7 * t))
    rec = fit_fields(fit)
    assert set(rec) == set(FIELD_UNITS)
    back = fit_from_fields(rec)
    assert velocity_at(back, 4.0) == pytest.approx(velocity_at(fit, 4.0), rel=1e-12)
    assert fit_from_fields({"vm": 1.0}) is None


def test_refusals_name_the_argument():
    t = np.linspace(0.0, 1.0, 100)
    with pytest.raises(ValueError, match="degree"):
        fit_trajectory(t, t, degree=0)
    with pytest.raises(ValueError, match="n_blocks"):
        fit_trajectory(t, t, n_blocks=2)
    with pytest.raises(ValueError, match="strictly increasing"):
        fit_trajectory(t[::-1], t)
    with pytest.raises(ValueError, match="needs at least"):
        fit_trajectory(t[:10], t[:10])
