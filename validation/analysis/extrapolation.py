"""Extrapolation of a resolution series to zero lattice spacing, and relative errors against the
extrapolated value, each with its standard error.

A resolution series is an observable f measured at resolution factors s (lattice spacing
h = 1/s in units of the base setting's). In the asymptotic range its leading error is a power of h,

    f(s) = f_inf + C s^(-p),

(generalised Richardson extrapolation with the order p fitted, not assumed; Roache 1998,
*Verification and Validation in Computational Science and Engineering*, ch. 5). Three scales fix
(f_inf, C, p) exactly; more are fitted by least squares. :func:`fit_resolution` returns f_inf with
its standard error; :func:`relative_error` gives a setting's error f / f_ref - 1 against such a
reference with the standard error propagated from both.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit
from scipy.special import gammaincc

__all__ = ["ResolutionFit", "fit_resolution", "relative_error"]

#: the fitted order must lie in this open range for the series to count as asymptotic
ORDER_RANGE = (0.3, 10.0)
#: a weighted fit whose chi^2 is less probable than this, for its degrees of freedom, misfits beyond
#: what the points' errors allow: the power law does not hold over those scales (the coarsest lies
#: before the asymptotic range), so that scale is dropped as for a fit with no valid order
CHI2_PROBABILITY_MIN = 1e-3


@dataclass(frozen=True)
class ResolutionFit:
    """The fit f(s) = f_inf + c s^(-p) of a resolution series (the units of f throughout).

    ``f_inf``, ``f_inf_se``: the extrapolated value and its standard error (from the points'
    standard errors where every point has one, scaled up by sqrt(chi2 / dof) when the points scatter
    more than their errors say; else from the residuals; NaN with three points and no errors:
    an exact fit says nothing about its own uncertainty). ``c``, ``p``: coefficient and order.
    ``scales``: the resolution factors fitted (ascending; the coarsest are dropped until the rest
    is asymptotic). ``chi2``: the sum of squared residuals (in units of the errors where weighted);
    ``dof`` = len(scales) - 3; ``weighted``: whether the points' errors were used."""

    f_inf: float
    f_inf_se: float
    c: float
    p: float
    scales: tuple[float, ...]
    chi2: float
    dof: int
    weighted: bool

    def __call__(self, s):
        """The fitted f at resolution factor(s) ``s`` (float or array)."""
        return self.f_inf + self.c * np.asarray(s, dtype=np.float64) ** (-self.p)


def _model(s, f_inf, c, p):
    return f_inf + c * s ** (-p)


def _fit_once(s: np.ndarray, f: np.ndarray, se: np.ndarray | None) -> ResolutionFit | None:
    """The best valid fit over a few starting orders, or None."""
    best = None
    span = float(np.ptp(f)) or abs(float(f[-1])) or 1.0
    for p0 in (1.0, 2.0, 3.0):
        try:
            with warnings.catch_warnings():  # 3 unweighted points fit exactly: no covariance, which is fine
                warnings.simplefilter("ignore", OptimizeWarning)
                warnings.simplefilter("ignore", RuntimeWarning)
                par, cov = curve_fit(_model, s, f, p0=(f[-1], f[0] - f[-1], p0), sigma=se,
                                     absolute_sigma=se is not None, maxfev=20000)
        except (RuntimeError, ValueError):
            continue
        r = _model(s, *par) - f
        chi2 = float(np.sum((r / se) ** 2)) if se is not None else float(np.sum(r ** 2))
        # an asymptotic fit only: a real order, and a limit near the finest values (increments that
        # grow with resolution fit p -> 0 and a limit far off: not converging yet)
        if not (ORDER_RANGE[0] < par[2] < ORDER_RANGE[1] and abs(par[0] - f[-1]) <= 2.0 * span):
            continue
        if best is not None and chi2 >= best[0]:
            continue
        dof = len(s) - 3
        var = float(cov[0, 0]) if np.all(np.isfinite(cov)) else math.nan
        if se is not None and dof > 0 and chi2 / dof > 1.0:
            var *= chi2 / dof  # the points scatter more than their errors: the Birge ratio
        best = (chi2, ResolutionFit(float(par[0]), math.sqrt(var) if var >= 0 else math.nan, float(par[1]),
                                    float(par[2]), tuple(float(x) for x in s), chi2, dof, se is not None))
    return None if best is None else best[1]


def fit_resolution(scales, values, se=None) -> ResolutionFit | None:
    """Fit f(s) = f_inf + c s^(-p) to a resolution series (module docstring).

    Args:
        scales: (n,) resolution factors s > 0 (lattice spacing h = 1/s), distinct.
        values: (n,) the observable at each scale (any unit); non-finite points are left out.
        se: (n,) standard errors of ``values`` (same unit), or None. The fit is weighted by them
            only where every point used has a finite positive error.

    Returns:
        The :class:`ResolutionFit` of the finest points that form an asymptotic series (order
        0.3 < p < 10, f_inf within twice the values' spread of the finest value, and, weighted, a
        chi^2 at least :data:`CHI2_PROBABILITY_MIN` probable), dropping the coarsest scale while
        three or more remain; None when no such fit exists (fewer than three
        points, or a series not yet in its asymptotic range).

    Raises:
        ValueError: when the arrays differ in length, a scale is not positive, or two are equal.
    """
    s = np.asarray(scales, dtype=np.float64).ravel()
    f = np.asarray(values, dtype=np.float64).ravel()
    e = None if se is None else np.asarray(se, dtype=np.float64).ravel()
    if len(f) != len(s) or (e is not None and len(e) != len(s)):
        raise ValueError(f"fit_resolution: {len(s)} scales, {len(f)} values"
                         + ("" if e is None else f", {len(e)} errors") + ": lengths differ")
    if np.any(~(s > 0)):
        raise ValueError(f"fit_resolution: scales must be > 0, got {s.tolist()}")
    if len(np.unique(s)) != len(s):
        raise ValueError(f"fit_resolution: scales must be distinct, got {s.tolist()}")
    keep = np.isfinite(f)
    order = np.argsort(s[keep])
    s, f = s[keep][order], f[keep][order]
    if e is not None:
        e = e[keep][order]
    for first in range(0, len(s) - 2):
        ee = e[first:] if e is not None else None
        if ee is not None and not np.all(np.isfinite(ee) & (ee > 0)):
            ee = None
        fit = _fit_once(s[first:], f[first:], ee)
        if fit is not None and not _misfit(fit):
            return fit
    return None


def _misfit(fit: ResolutionFit) -> bool:
    """Whether a weighted fit's chi^2 (``dof`` > 0) is less probable than
    :data:`CHI2_PROBABILITY_MIN`: P(chi^2_dof >= chi2) = Q(dof / 2, chi2 / 2), the regularised upper
    incomplete gamma function."""
    return fit.weighted and fit.dof > 0 and float(gammaincc(fit.dof / 2.0, fit.chi2 / 2.0)) < CHI2_PROBABILITY_MIN


def relative_error(value: float, value_se: float, ref: float, ref_se: float) -> tuple[float, float]:
    """The relative error e = value / ref - 1 [1] and its standard error, propagated to first order
    from the value's and the reference's standard errors (same unit as ``value``), taken as
    independent:

        se(e) = sqrt(value_se^2 + (value / ref)^2 ref_se^2) / |ref|.

    A setting that is itself a point of the fit behind ``ref`` is positively correlated with it, so
    this overstates se(e) there (a conservative bar). A NaN error in, NaN out. Raises ValueError
    when ``ref`` is zero or not finite."""
    value, ref = float(value), float(ref)
    if ref == 0.0 or not math.isfinite(ref):
        raise ValueError(f"relative_error: reference must be finite and non-zero, got {ref!r}")
    e = value / ref - 1.0
    se = math.sqrt(float(value_se) ** 2 + (value / ref) ** 2 * float(ref_se) ** 2) / abs(ref)
    return e, se
