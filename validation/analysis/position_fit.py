"""The migration velocity at a given position, from a curved trajectory.

A capsule that migrates at x_c moves to where the drift differs, so x_c(t) over a fit window is
curved and a straight-line slope (:func:`validation.analysis.measure.fit_drift`) is the mean
velocity over the positions the window covered, assigned to their mean. Two runs at +F_g and -F_g
started at the same x_c drift apart, so their slopes belong to different positions: where the
F_g-independent drift v_even(x) changes fast (near a wall) the difference of their slopes carries
``v_even'(x) (x_mean(-) - x_mean(+)) / 2`` besides the force-induced part, and the straight line's
residuals (the curvature) inflate its error.

Here x_c(t) over the window is fitted by a polynomial of low degree,
``x(t) = sum_k c_k u^k`` with ``u = (t - t_mid) / s`` (t_mid the window's mean time, s its half
length), and the velocity at any position x* the window covered is read off the fit:
``u*`` solves ``p(u*) = x*`` and ``v(x*) = p'(u*) / s``. Its error comes from the coefficients'
covariance by the delta method,
``dv/dc_k = (k u*^(k-1) - p''(u*) u*^k / p'(u*)) / s`` (the second term is the shift of u* with
c), with the covariance a block (cluster) sandwich ``A^-1 (sum_b g_b g_b^T) A^-1``, A = X^T X,
g_b = X_b^T (I - H_bb)^(-1/2) r_b over contiguous blocks b (correlated residuals such as a
tank-treading oscillation stay inside a block; H_bb the block's part of the hat matrix
X A^-1 X^T), the CR2 estimate of Bell & McCaffrey (2002), which is unbiased for uncorrelated
residuals of equal variance whatever the direction in which the coefficients are combined.

The force-induced part at one position is then ``v_odd(x*) = (v_-(x*) - v_+(x*)) / 2`` from the two
runs' fits (:func:`odd_even_at`), both evaluated at the same x*.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TrajectoryFit", "fit_trajectory", "velocity_at", "odd_even_at", "FIT_DEGREE", "fit_fields",
           "fit_from_fields", "FIELD_UNITS"]

#: degree of the trajectory polynomial: a quadratic absorbs the curvature of a drift that changes
#: linearly along the covered positions (the residuals fell ~10 x from a straight line on the
#: comparison's runs near the wall); a higher degree starts to fit the tank-treading oscillation
FIT_DEGREE = 2


@dataclass(frozen=True)
class TrajectoryFit:
    """A polynomial fit of x(t) over a window.

    Attributes:
        coef: (p,) float64, c_0 ... c_(p-1) of ``x = sum_k c_k u^k`` [units of x].
        cov: (p, p) float64, their block-sandwich covariance [units of x squared].
        t_mid: the window's mean time [T]; s: its half length (t_end - t_start) / 2 [T].
        x_lo, x_hi: the lowest and highest fitted x over the window [units of x].
        n: samples in the window; n_blocks: blocks of the covariance estimate.
    """
    coef: np.ndarray
    cov: np.ndarray
    t_mid: float
    s: float
    x_lo: float
    x_hi: float
    n: int
    n_blocks: int


def fit_trajectory(t, x, start: int = 0, *, degree: int = FIT_DEGREE, n_blocks: int = 8) -> TrajectoryFit:
    """Least-squares polynomial fit of x(t) over the samples ``[start:]`` (see the module docstring).

    Args:
        t: (n,) strictly increasing times [T], float.
        x: (n,) positions [L], float (one component, e.g. x_c).
        start: index of the window's first sample.
        degree: polynomial degree (>= 1).
        n_blocks: contiguous blocks of the covariance estimate (>= 4, each >= degree + 2 samples).

    Raises ValueError naming the argument on bad shapes, non-finite values, a non-increasing t or
    too few samples.
    """
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if t.ndim != 1 or x.shape != t.shape:
        raise ValueError(f"t and x must be 1-D of one length, got shapes {t.shape} and {x.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise ValueError("t and x must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
        raise ValueError(f"degree must be an integer >= 1, got degree={degree!r}")
    if isinstance(n_blocks, bool) or not isinstance(n_blocks, int) or n_blocks < 4:
        raise ValueError(f"n_blocks must be an integer >= 4, got n_blocks={n_blocks!r}")
    p = degree + 1
    tw, xw = t[start:], x[start:]
    n = len(tw)
    if n < n_blocks * (p + 1):
        raise ValueError(f"the window [start:] = [{start}:] holds {n} samples; a degree-{degree} fit with "
                         f"{n_blocks} blocks needs at least {n_blocks * (p + 1)}")
    t_mid = float(tw.mean())
    s = 0.5 * float(tw[-1] - tw[0])
    u = (tw - t_mid) / s
    X = np.vander(u, p, increasing=True)
    coef, *_ = np.linalg.lstsq(X, xw, rcond=None)
    r = xw - X @ coef
    a_inv = np.linalg.inv(X.T @ X)
    meat = np.zeros((p, p))
    edges = np.linspace(0, n, n_blocks + 1).round().astype(int)
    for lo, hi in zip(edges[:-1], edges[1:]):
        xb = X[lo:hi]
        # CR2: the block's residuals scaled by (I - H_bb)^(-1/2), which undoes the fit's pull on them
        w, q = np.linalg.eigh(np.eye(hi - lo) - xb @ a_inv @ xb.T)
        g = xb.T @ (q @ ((q.T @ r[lo:hi]) / np.sqrt(np.clip(w, 1e-12, None))))
        meat += np.outer(g, g)
    cov = a_inv @ meat @ a_inv
    fitted = X @ coef
    return TrajectoryFit(coef=coef, cov=0.5 * (cov + cov.T), t_mid=t_mid, s=s, x_lo=float(fitted.min()),
                         x_hi=float(fitted.max()), n=n, n_blocks=n_blocks)


def velocity_at(fit: TrajectoryFit, x_star: float) -> tuple[float, float]:
    """dx/dt where the fitted trajectory passes ``x_star`` [units of x / T] and its standard error;
    (nan, nan) when the window did not cover x_star or the fit does not pass it once there (a
    turning point: the particle came to rest)."""
    x_star = float(x_star)
    if not (fit.x_lo <= x_star <= fit.x_hi):
        return math.nan, math.nan
    c = np.asarray(fit.coef, dtype=np.float64)
    poly = np.polynomial.Polynomial(c)
    roots = (poly - x_star).roots()
    real = [float(z.real) for z in roots if abs(z.imag) < 1e-9 and -1.0 - 1e-9 <= z.real <= 1.0 + 1e-9]
    if len(real) != 1:
        return math.nan, math.nan
    u = real[0]
    d1, d2 = float(poly.deriv(1)(u)), float(poly.deriv(2)(u)) if len(c) > 2 else 0.0
    if d1 == 0.0:
        return math.nan, math.nan
    k = np.arange(len(c), dtype=np.float64)
    uk = u ** k
    dk = np.where(k > 0, k * u ** np.maximum(k - 1, 0), 0.0)
    grad = (dk - d2 * uk / d1) / fit.s
    var = float(grad @ np.asarray(fit.cov) @ grad)
    return d1 / fit.s, math.sqrt(max(var, 0.0))


def odd_even_at(fit_plus: TrajectoryFit, fit_minus: TrajectoryFit, x_star: float) -> tuple[float, float, float, float]:
    """(v_odd, se_odd, v_even, se_even) at one position from the runs at +|F_g| and -|F_g|:
    ``v_odd = (v_-(x*) - v_+(x*)) / 2`` (the heavy particle's force-induced drift for F_g < 0),
    ``v_even = (v_-(x*) + v_+(x*)) / 2``, errors of independent runs ``sqrt(se_+^2 + se_-^2) / 2``;
    NaN where either window missed x*."""
    vp, sp = velocity_at(fit_plus, x_star)
    vm, sm = velocity_at(fit_minus, x_star)
    se = 0.5 * math.hypot(sp, sm)
    return 0.5 * (vm - vp), se, 0.5 * (vm + vp), se


#: result fields of a run's trajectory fit (:func:`fit_fields`) and their units
FIELD_UNITS = {"x_fit_t_mid": "T", "x_fit_s": "T", "x_fit_x_lo": "L", "x_fit_x_hi": "L", "x_fit_n_blocks": "1",
               **{f"x_fit_c{k}": "L" for k in range(FIT_DEGREE + 1)},
               **{f"x_fit_cov{i}{j}": "L^2" for i in range(FIT_DEGREE + 1) for j in range(i, FIT_DEGREE + 1)}}


def fit_fields(fit: TrajectoryFit) -> dict:
    """The fit as flat scalars for a run's result record (keys :data:`FIELD_UNITS`), so that a
    report can read the velocity at any covered position without the run's trajectory file."""
    if len(fit.coef) != FIT_DEGREE + 1:
        raise ValueError(f"fit_fields stores degree-{FIT_DEGREE} fits, got {len(fit.coef) - 1}")
    out = {"x_fit_t_mid": fit.t_mid, "x_fit_s": fit.s, "x_fit_x_lo": fit.x_lo, "x_fit_x_hi": fit.x_hi,
           "x_fit_n_blocks": fit.n_blocks}
    p = len(fit.coef)
    out.update({f"x_fit_c{k}": float(fit.coef[k]) for k in range(p)})
    out.update({f"x_fit_cov{i}{j}": float(fit.cov[i, j]) for i in range(p) for j in range(i, p)})
    return out


def fit_from_fields(rec: dict) -> TrajectoryFit | None:
    """The :class:`TrajectoryFit` stored by :func:`fit_fields` in a result record, None when the
    record has none (measured before the fit was recorded) or a field is not finite."""
    p = FIT_DEGREE + 1
    try:
        coef = np.array([float(rec[f"x_fit_c{k}"]) for k in range(p)])
        cov = np.empty((p, p))
        for i in range(p):
            for j in range(i, p):
                cov[i, j] = cov[j, i] = float(rec[f"x_fit_cov{i}{j}"])
        fit = TrajectoryFit(coef=coef, cov=cov, t_mid=float(rec["x_fit_t_mid"]), s=float(rec["x_fit_s"]),
                            x_lo=float(rec["x_fit_x_lo"]), x_hi=float(rec["x_fit_x_hi"]), n=0,
                            n_blocks=int(rec["x_fit_n_blocks"]))
    except (KeyError, TypeError, ValueError):
        return None
    if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(cov)) and math.isfinite(fit.s)):
        return None
    return fit
