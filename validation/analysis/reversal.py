"""The migration reversal: the force-induced drift of a heavy particle against the flow direction.

A campaign that sweeps ``flow.u0`` over both signs at F_g = +-|F| gives, per method (variant),
position and flow direction, the force-induced drift of the heavy particle (F_g = -|F|)
v_odd = (v(-|F|) - v(+|F|))/2 (:func:`validation.analysis.reports.pair_runs`, which keeps the two
flow directions apart: it groups by every sweep key except the force's). Flow along y, F_g < 0:
u0 > 0 is antiparallel, u0 < 0 parallel to the force. This module sets the two directions side
by side (:func:`reversal_pairs`):

    v_rev  = (v_odd(+|u0|) - v_odd(-|u0|)) / 2   the part of v_odd odd in u0 (the reversal),
    v_same = (v_odd(+|u0|) + v_odd(-|u0|)) / 2   the part even in u0,

errors propagated as for independent runs. v_odd > 0 at x_c > 0 is a drift towards the wall
(x = +d). The reversal holds at a point where both v_odd differ from zero by more than
:data:`SIGNIFICANCE` standard errors and have opposite signs.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure  # no pyplot: no backend is chosen for the caller

from ..campaigns.tables import UNITS_PREFIX
from ..running.io.atomic import write_text_atomic
from ..running.scene import scene_from_dict
from ..running.solvers import solver_kind
from . import analytic
from .measure import odd_even
from .reports import VARIANT_STYLE, pair_runs, save_figure
from .vm import scene_viscosity

#: the sweep key of the flow speed
U0_KEY = "flow.u0"
#: |v| / se above which a drift counts as non-zero (its sign is then read)
SIGNIFICANCE = 2.0
#: the reversal records' fields and units (validation.running.units)
REVERSAL_UNITS = {"variant": "1", "x_over_d": "1", "F": "F", "u0": "L/T",
                  "x_anti_over_d": "1", "x_par_over_d": "1",
                  "v_odd_anti": "L/T", "v_odd_anti_se": "L/T", "v_odd_par": "L/T", "v_odd_par_se": "L/T",
                  "v_odd_x_anti": "L/T", "v_odd_x_anti_se": "L/T", "v_odd_x_par": "L/T", "v_odd_x_par_se": "L/T",
                  "v_rev": "L/T", "v_rev_se": "L/T", "v_same": "L/T", "v_same_se": "L/T",
                  "sign_anti": "1", "sign_par": "1", "reversed": "1"}


def drift_sign(v: float, se: float) -> int:
    """+1 / -1 where ``|v| > SIGNIFICANCE * se`` (v, se in the same velocity unit), else 0 (also
    for NaN)."""
    if not (math.isfinite(v) and math.isfinite(se)) or abs(v) <= SIGNIFICANCE * se:
        return 0
    return 1 if v > 0 else -1


def reversal_pairs(pairs: list[dict], u0_key: str = U0_KEY) -> list[dict]:
    """Join the +-F_g pairs of :func:`validation.analysis.reports.pair_runs` at u0 = +|u0| with
    those at -|u0|, per variant, set position (``x_over_d``, where swept), |F| and |u0|.

    Returns one dict per complete couple (fields and units: :data:`REVERSAL_UNITS`): the measured
    positions x_anti_over_d / x_par_over_d, v_odd_anti (u0 > 0) and v_odd_par (u0 < 0) with errors,
    the same read at one position (``v_odd_x_*``, NaN where the pairs lack it), v_rev and v_same
    (module docstring), the two signs (:func:`drift_sign`) and ``reversed`` (1 where they are
    opposite and non-zero, else 0). Sorted by variant (first appearance), then x_over_d.
    Raises ValueError when the pairs carry no ``u0_key``.
    """
    if pairs and u0_key not in pairs[0]:
        raise ValueError(f"reversal: the pairs carry no {u0_key!r} (sweep it over both signs)")
    groups: dict[tuple, dict] = {}
    for p in pairs:
        u0 = float(p[u0_key])
        if u0 == 0.0:
            continue
        key = (p["variant"], float(p.get("x_over_d", p["x_mean_over_d"])), float(p["F"]), abs(u0))
        groups.setdefault(key, {})["anti" if u0 > 0 else "par"] = p
    out = []
    for (variant, x, F, u0), g in groups.items():
        if "anti" not in g or "par" not in g:
            continue
        a, q = g["anti"], g["par"]
        rev, rev_se, same, same_se = odd_even(a["v_odd"], a["v_odd_se"], q["v_odd"], q["v_odd_se"])
        sa, sp = drift_sign(a["v_odd"], a["v_odd_se"]), drift_sign(q["v_odd"], q["v_odd_se"])
        out.append({"variant": variant, "x_over_d": x, "F": F, "u0": u0,
                    "x_anti_over_d": a["x_mean_over_d"], "x_par_over_d": q["x_mean_over_d"],
                    "v_odd_anti": a["v_odd"], "v_odd_anti_se": a["v_odd_se"],
                    "v_odd_par": q["v_odd"], "v_odd_par_se": q["v_odd_se"],
                    "v_odd_x_anti": a.get("v_odd_x", math.nan), "v_odd_x_anti_se": a.get("v_odd_x_se", math.nan),
                    "v_odd_x_par": q.get("v_odd_x", math.nan), "v_odd_x_par_se": q.get("v_odd_x_se", math.nan),
                    "v_rev": float(rev), "v_rev_se": float(rev_se), "v_same": float(same), "v_same_se": float(same_se),
                    "sign_anti": sa, "sign_par": sp, "reversed": int(sa != 0 and sp == -sa)})
    order = {v: i for i, v in enumerate(dict.fromkeys(p["variant"] for p in pairs))}
    out.sort(key=lambda r: (order[r["variant"]], r["x_over_d"]))
    return out


def reversal_table(recs: list[dict]) -> str:
    """The printed table of :func:`reversal_pairs` records, with a units row and a legend."""
    head = (f"{'variant':<14} {'x/d':>5} {'v_odd anti':>11} {'+-':>8} {'v_odd par':>11} {'+-':>8} "
            f"{'v_rev':>11} {'v_same':>11} {'@x anti':>11} {'@x par':>11} reversed")
    lines = [head, f"{'':<14} {'[1]':>5} " + " ".join(f"{u:>{w}}" for u, w in (
        ("[L/T]", 11), ("[L/T]", 8), ("[L/T]", 11), ("[L/T]", 8), ("[L/T]", 11), ("[L/T]", 11),
        ("[L/T]", 11), ("[L/T]", 11))), "-" * len(head)]
    for r in recs:
        lines.append(f"{r['variant']:<14} {r['x_over_d']:5.2f} {r['v_odd_anti']:11.3e} {r['v_odd_anti_se']:8.1e} "
                     f"{r['v_odd_par']:11.3e} {r['v_odd_par_se']:8.1e} {r['v_rev']:11.3e} {r['v_same']:11.3e} "
                     f"{r['v_odd_x_anti']:11.3e} {r['v_odd_x_par']:11.3e} {'yes' if r['reversed'] else 'no'}")
    lines += ["-" * len(head),
              "x/d: set position; v_odd = (v(-|F_g|) - v(+|F_g|))/2 of the heavy particle (> 0: towards the wall) "
              "with u0 > 0 (anti: flow antiparallel to F_g) and u0 < 0 (par: parallel), +- 1 standard error; "
              "v_rev = (anti - par)/2, v_same = (anti + par)/2; @x: v_odd read at one position off curved fits "
              "(validation.analysis.position_fit), nan where unavailable; reversed: both v_odd beyond "
              f"{SIGNIFICANCE:g} standard errors and of opposite sign; L/T: the scene's velocity unit"]
    return "\n".join(lines)


def reversal_figure(out: Path, recs: list[dict], scene: dict, title: str = "") -> dict:
    """Left: v_odd against the set x_c/d per variant, u0 > 0 solid, u0 < 0 dashed, with the
    Perrin leading-order curve of the sphere of the particle's volume for both directions (a
    capsule's reference). Right: v_rev and v_same per variant. Writes ``reversal.png``/``.pdf``
    into ``out``; returns their paths."""
    sc = scene_from_dict(scene)
    p = sc.particle
    R = float(p.equivalent_radius) if getattr(p, "equivalent_radius", None) else p.radius()
    eta, G, d = scene_viscosity(sc), float(p.shear_modulus), float(sc.domain.d)
    F, u0 = -recs[0]["F"], recs[0]["u0"]
    fig = Figure(figsize=(11.5, 4.4), constrained_layout=True)
    ax, ax2 = fig.subplots(1, 2)
    xplot = np.linspace(0.0, 1.0 - R / d, 200)
    ok = np.abs(analytic.local_capillary(xplot * d, u0, d, G, R, eta)) < 0.95 * analytic.CA_MAX
    for sign, ls in ((1.0, "-"), (-1.0, "--")):
        ax.plot(xplot[ok], analytic.vm_poiseuille(xplot[ok] * d, F, sign * u0, d, G, R, eta, model="leading"),
                color="C0", ls=ls, lw=1.2, label=f"Perrin leading order, sphere R = {R:.3g}, u0 {'>' if sign > 0 else '<'} 0")
    for var in dict.fromkeys(r["variant"] for r in recs):
        sel = [r for r in recs if r["variant"] == var]
        label, colour, marker = VARIANT_STYLE.get(var, (var, None, "o"))
        xs = [r["x_over_d"] for r in sel]
        for key, ls, tag in (("anti", "-", "u0 > 0 (antiparallel)"), ("par", "--", "u0 < 0 (parallel)")):
            ax.errorbar(xs, [r[f"v_odd_{key}"] for r in sel], yerr=[r[f"v_odd_{key}_se"] for r in sel],
                        color=colour, marker=marker, ls=ls, lw=1, capsize=3, label=f"{label}, {tag}")
        for key, ls in (("v_rev", "-"), ("v_same", ":")):
            ax2.errorbar(xs, [r[key] for r in sel], yerr=[r[f"{key}_se"] for r in sel], color=colour,
                         marker=marker, ls=ls, lw=1, capsize=3,
                         label=f"{label}: {'v_rev (odd in u0)' if key == 'v_rev' else 'v_same (even in u0)'}")
    unit = solver_kind(sc).units["velocity"]
    for a in (ax, ax2):
        a.axhline(0.0, color="k", lw=0.5)
        a.set_xlim(0.0, 1.0)
        a.set_xlabel("x_c / d  (set lateral position; walls at x_c / d = 1)")
        a.legend(fontsize=6)
    ax.set_ylabel(f"force-induced drift v_odd  [{unit}]  (> 0: towards the wall)")
    ax.set_title(title or "v_odd of the heavy particle in both flow directions", fontsize=8)
    ax.text(0.98, 0.02, f"|u0| = {u0:g}, d = {d:g}, G = {G:g}, F_g = {F:g}, eta = {eta:.3g}\n"
            "v_odd = (v(-|F_g|) - v(+|F_g|))/2; error bars: 1 standard error",
            transform=ax.transAxes, fontsize=7, va="bottom", ha="right",
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    ax2.set_ylabel(f"v_rev = (v_odd(u0 > 0) - v_odd(u0 < 0))/2, v_same  [{unit}]")
    ax2.set_title("the part of v_odd that reverses with the flow, and the part that does not", fontsize=8)
    return save_figure(fig, out, "reversal")


def write_reversal(output_dir: str | Path, rows: list[dict], sweep_keys: list[str], scene: dict,
                   title: str = "", stream=None) -> dict:
    """Pair the finished table ``rows`` (:func:`pair_runs` over ``sweep_keys``, which must hold
    :data:`U0_KEY`), join the flow directions (:func:`reversal_pairs`), print the table, write
    ``reversal.csv`` (a units line first) and ``reversal.png``/``.pdf`` into ``output_dir``.
    ``scene``: one scene of the campaign (dict) for the analytic curve. Returns the paths and the
    records. Raises ValueError when no couple is complete."""
    stream = stream or sys.stdout
    if U0_KEY not in sweep_keys:
        raise ValueError(f"reversal report: the campaign does not sweep {U0_KEY!r}")
    recs = reversal_pairs(pair_runs(rows, sweep_keys))
    if not recs:
        raise ValueError("reversal report: no variant and position has both flow directions at +-F_g")
    print((title + "\n" if title else "") + reversal_table(recs), file=stream)
    cols = list(REVERSAL_UNITS)
    csv = (UNITS_PREFIX + ",".join(REVERSAL_UNITS[c] for c in cols) + "\n" + ",".join(cols) + "\n"
           + "\n".join(",".join(r[c] if isinstance(r[c], str) else repr(r[c]) for c in cols) for r in recs) + "\n")
    out = Path(output_dir)
    paths = {"csv": write_text_atomic(out / "reversal.csv", csv)}
    paths.update(reversal_figure(out, recs, scene, title))
    return {"paths": paths, "reversal": recs}


def reversal_report(campaign, result, device: str, stream=None) -> dict:
    """The ``report`` hook of a reversal campaign (``[campaign] report = "reversal_report"``):
    :func:`write_reversal` over the finished table, the analytic curve from the campaign's first
    capsule scene on the device it ran."""
    specs = campaign.expand(device, result.output_dir)
    spec = next(s for s in specs if s.scene.get("particle", {}).get("kind") == "capsule")
    return write_reversal(result.output_dir, result.rows, list(campaign.sweep), spec.scene,
                          title=f"{campaign.name}: {campaign.description}", stream=stream)
