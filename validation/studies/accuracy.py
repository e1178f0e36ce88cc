"""Accuracy versus cost (``lbib study accuracy``): what each setting buys in error and costs in
time and memory.

A *study* is a directory of campaign files (:data:`STUDIES`), each a one-knob-at-a-time sweep
around one benchmark scene. A run's *setting* is its variant plus its non-force sweep values; its
*knob* and *value* come from the variant name ``"<knob>.<value>"`` (e.g. ``delta.2pt``,
``precision.float64``), or from the sweep key named by the file's ``[report] knob`` (e.g. the
resolution factor ``scale``). The variant named ``base`` is the benchmark's base setting and counts
as one point of every knob, at the value ``[report.base]`` gives for that knob. Each setting gets:

* its observables: ``v_odd`` (force-induced migration velocity, the F_g-odd part of the +-F_g
  pair), ``D_ratio`` = D / ((25/12) |Ca|) (shape Taylor
  deformation over the small-deformation theory, Ca on the surface shear modulus G_s),
  ``Rh_ratio`` = R_h / R (hydrodynamic radius of a sedimenting capsule from Hasimoto's periodic
  drag, over the mesh radius: the IBM's widening); each with its standard error where the
  measurement gives one (``v_odd_se`` from the drift fits, ``D_ratio_se`` from the batch means of
  D, ``Rh_ratio_se`` from the settling speed's fit);
* its errors: relative to the knob's reference setting (``[report.reference]``: the most accurate
  value of the knob; default its base value, else the last value listed; the resolution files list
  scales coarse to fine) and to theory where the theory is valid
  (v_odd against the leading-order Perrin law 5/96; D_ratio against 1; R_h/R against 1);
* its error against the benchmark's *target* (:func:`add_targets`), what the Pareto figure plots:
  the extrapolated value f_inf of the benchmark's resolution series
  (:func:`validation.analysis.extrapolation.fit_resolution`) where the series reaches its asymptotic range,
  else the theory; with the standard error of both;
* its cost: wall time of each run (median, min, max over the runs of the setting: the +-F_g pair,
  and the ``repeat`` sweep key where given; compilation and set-up included), seconds per step
  (median, min, max over ten timing blocks of each run, the first block, which holds the kernel
  loading, left out), the stepping time ``compute_seconds`` = median s/step x steps (what the
  Pareto figure and the recommendation use), Warp array bytes alive on the device after assembly,
  lattice nodes, steps, device.

:func:`run_study` runs every campaign (resumable like any campaign), gathers the settings into
``accuracy.csv``/``.h5``, draws the Pareto figure (error against the target versus stepping time,
one marker per setting, :func:`pareto_figure`) and the recommendation table (the cheapest setting
within 5 % and 10 % of its knob's reference), and with ``docs=`` writes them into the device kind's
section of ``docs/accuracy.md``. :func:`replot` redraws the figure from a stored ``accuracy.csv``.
"""
from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import warp as wp
from matplotlib.figure import Figure  # no pyplot: no backend is chosen for the caller

from ..analysis import analytic
from ..analysis.extrapolation import fit_resolution, relative_error
from ..analysis.measure import block_mean, fit_drift, odd_even
from ..analysis.reports import FORCE_KEYS, save_figure
from ..analysis.vm import N_BLOCKS, campaign_run_scene
from ..analysis.vm import estimate as vm_estimate
from ..analysis.vm import scene_viscosity, summarize
from ..campaigns import CampaignError, campaign_device, device_kind, device_name, load_campaign
from ..campaigns import main as campaign_main
from ..campaigns import run_campaign, write_records
from ..running.devices import resolve_device
from ..running.io.atomic import write_text_atomic
from ..running.runner import FileOutput, run
from ..running.scene import SceneError
from ..running.solvers import solver_kind
from ..running.units import SUMMARY_UNITS
from .probes import MemoryProbe, StepTimer

__all__ = ["STUDIES", "measure_accuracy", "measure_sedimentation", "accuracy_report", "settings_table",
           "add_targets", "pareto_points", "pareto_figure", "replot", "run_study", "recommend", "main"]

_ROOT = Path(__file__).resolve().parents[2]  # the project: validation/studies/accuracy.py -> ..

#: the one registry of studies: name -> directory of its campaign files
STUDIES = {"accuracy": _ROOT / "campaigns" / "accuracy"}

#: observables of a setting, in the order tables show them; their theory value where one exists
OBSERVABLES = ("v_odd", "D_ratio", "Rh_ratio")
THEORY_TARGET = {"D_ratio": 1.0, "Rh_ratio": 1.0}

#: the tolerances of the recommendation table
TOLERANCES = (0.05, 0.10)

#: the units of the measures' result fields (validation.running.units; the campaign table states them)
UNITS: dict[str, str] = {
    **SUMMARY_UNITS, "D_ratio": "1", "D_mean_se": "1", "D_ratio_se": "1",
    "sec_per_step": "s", "sec_per_step_min": "s", "sec_per_step_max": "s", "array_bytes": "B", "nodes": "1",
    "n_vertices": "1",
    "U": "L/T", "U_se": "L/T", "R_h": "L", "Rh_ratio": "1", "U_stokes": "L/T", "L": "L",
    "R": "L", "R_h_se": "L", "Rh_ratio_se": "1",
}


def estimate(scene: dict, device: str) -> float:
    """A rough wall time [s] of one study run (what a campaign prints before it starts):
    :func:`validation.analysis.vm.estimate`."""
    return vm_estimate(scene, device)


def _timed_run(scene: dict, run_dir: Path, device: str, overrides: dict | None = None):
    wp.config.log_level = wp.LOG_WARNING
    sc, extra = campaign_run_scene(scene, Path(run_dir), overrides)  # run.h5 stores the scene that ran
    device = resolve_device(device)
    timer, mem = StepTimer(sc.run.steps, device), MemoryProbe(device)
    ops = [FileOutput(Path(run_dir), ["hdf5"], sc.output.every, None, parameters=extra), timer, mem]
    traj = run(sc, device=device, operations=ops, out_dir=run_dir)
    med, lo, hi = timer.seconds_per_step()
    cost = {"sec_per_step": med, "sec_per_step_min": lo, "sec_per_step_max": hi,
            "array_bytes": mem.array_bytes, "steps": int(traj.step[-1]) if len(traj.step) else 0,
            "sim_seconds": float(traj.wall_seconds)}
    cost["nodes"] = int(solver_kind(sc).lattice_nodes(sc))
    p = sc.particle
    cost["n_vertices"] = 0 if p is None else int(p.vertex_count() if p.kind == "capsule" else p.n_beads)
    return traj, sc, cost


def measure_accuracy(scene: dict, run_dir: Path, device: str, overrides: dict | None = None) -> dict:
    """Campaign measurement of the accuracy study: :func:`validation.analysis.vm.summarize`'s scalars (v_m,
    D, Ca_local, analytic values, ...) of one run, with ``D_ratio`` = D_mean / ((25/12)|Ca_local|)
    (NaN without flow), the standard errors ``D_mean_se`` and ``D_ratio_se`` (batch means of D over
    summarize's window, :func:`validation.analysis.measure.block_mean`; NaN for a window of fewer than
    16 records) and the cost (:func:`_timed_run`: ``sec_per_step`` median/min/max [s],
    ``array_bytes``, ``nodes``, ``n_vertices``, ``steps``). Writes ``run_dir/run.h5`` (with the
    campaign's ``overrides``)."""
    traj, sc, cost = _timed_run(scene, run_dir, device, overrides)
    out = summarize(traj, sc)
    ca = abs(out["Ca_local"])
    out["D_ratio"] = out["D_mean"] / (25.0 / 12.0 * ca) if ca > 0 else math.nan
    k0 = int(np.searchsorted(traj.time, out["t_start"]))  # summarize's window: where its D_mean starts
    try:
        out["D_mean_se"] = block_mean(traj.taylor_deformation[k0:], N_BLOCKS)[1]
    except ValueError:  # too short a window for batch means
        out["D_mean_se"] = math.nan
    out["D_ratio_se"] = out["D_mean_se"] / (25.0 / 12.0 * ca) if ca > 0 else math.nan
    return out | cost


def measure_sedimentation(scene: dict, run_dir: Path, device: str, overrides: dict | None = None) -> dict:
    """Campaign measurement of a capsule sedimenting in a fully periodic cubic LBM box (walls =
    "none", no flow): the settling speed U [lattice units] fitted over the last 40 % of the run
    (:func:`validation.analysis.measure.fit_drift`), the hydrodynamic radius ``R_h`` from Hasimoto's drag of
    a periodic array (:func:`validation.analysis.analytic.hasimoto_radius`), ``Rh_ratio`` = R_h / R, and the
    cost (:func:`_timed_run`). The run must be long enough for the box's slowest viscous mode,
    exp(-nu (2 pi / L)^2 t), to have decayed (about 12 e-folds). ``R_h_se``, ``Rh_ratio_se``: the
    standard error of U carried through Hasimoto's drag to first order."""
    traj, sc, cost = _timed_run(scene, run_dir, device, overrides)
    dom = sc.domain
    if dom.walls != "none" or not (dom.length_x == dom.length_y == dom.length_z):
        raise ValueError("measure_sedimentation needs a cubic periodic box (walls = 'none', length_x = length_y = length_z)")
    if sc.external_force is None or sc.flow.kind != "none":
        raise ValueError("measure_sedimentation needs an external force and no imposed flow")
    t, y = traj.time, traj.center_of_mass[:, 1]
    k0 = int(0.6 * len(t))
    fit = fit_drift(t, y, start=k0, n_blocks=4, warn=False)
    F, L, eta, R = float(sc.external_force.F_g), float(dom.length_x), scene_viscosity(sc), sc.particle.radius()
    U = float(fit.v)
    Rh = analytic.hasimoto_radius(U, F, L, eta)
    dU = 1e-4 * abs(U)  # a central difference of R_h(U): smooth, monotonic on the root's range
    dRh_dU = (analytic.hasimoto_radius(U + dU, F, L, eta) - analytic.hasimoto_radius(U - dU, F, L, eta)) / (2 * dU)
    Rh_se = abs(dRh_dU) * float(fit.stderr)
    return {"U": U, "U_se": float(fit.stderr), "R": float(R), "R_h": float(Rh), "Rh_ratio": float(Rh / R),
            "R_h_se": float(Rh_se), "Rh_ratio_se": float(Rh_se / R),
            "U_stokes": float(F / (6 * math.pi * eta * R)), "L": L, "D_mean": float(np.mean(traj.taylor_deformation[k0:])),
            "volume_drift": float(np.nanmax(np.abs(traj.volume_ratio - 1.0)))} | cost


# --------------------------------------------------------------------------------------------------
# settings: from a campaign's rows to one record per setting
def _knob_of(variant: str, opts: dict, row: dict) -> tuple[str, Any]:
    """(knob, value) of a run: the variant name "<knob>.<value>"; else the swept key that
    ``[report] knob`` names; else the base setting ("base") or a knob named after the variant."""
    knob_key = opts.get("knob")
    if "." in variant:
        k, v = variant.split(".", 1)
        return k, v
    if knob_key and knob_key in row:
        return str(knob_key), row[knob_key]
    return variant or "base", "base"


def _num(value) -> Any:
    try:
        return float(value)
    except (TypeError, ValueError):
        return value


def settings_table(rows: list[dict], sweep_keys: list[str], opts: dict, benchmark: str) -> list[dict]:
    """One record per setting of a study campaign (module docstring): knob, value, observables with
    their errors against the knob's reference and against theory, and the cost.

    ``rows``: the campaign table's rows; ``sweep_keys``: its sweep keys; ``opts``: its ``[report]``
    table (``knob``, ``base`` {knob: value of the base variant}, ``reference`` {knob: value},
    ``primary``: the observable the Pareto figure and the recommendation use; default the first of
    :data:`OBSERVABLES` that every setting has);
    ``benchmark``: a name for the table. Returns a list of flat dicts (numbers as float).
    """
    others = [k for k in sweep_keys if k not in FORCE_KEYS and k != "repeat"]
    primary = opts.get("primary")
    if primary is not None and primary not in OBSERVABLES:
        raise ValueError(f"[report] primary = {primary!r}: one of {', '.join(OBSERVABLES)}")
    ok = [r for r in rows if r.get("status") == "ok"]
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault((r["variant"],) + tuple(r[k] for k in others), []).append(r)
    base_values = dict(opts.get("base", {}))
    settings = []
    for key, runs in groups.items():
        variant = key[0]
        knob, value = _knob_of(variant, opts, dict(zip(others, key[1:])) | runs[0])
        walls = np.array([float(r["wall_seconds"]) for r in runs])
        first = runs[0]
        rec = {"benchmark": benchmark, "variant": variant, "setting": variant + "".join(
               f" {k}={v}" for k, v in zip(others, key[1:])), "knob": knob, "value": value,
               "n_runs": len(runs), "wall_median": float(np.median(walls)), "wall_min": float(walls.min()),
               "wall_max": float(walls.max()),
               "sec_per_step": float(np.nanmedian([float(r.get("sec_per_step", math.nan)) for r in runs])),
               "sec_per_step_min": float(np.nanmin([float(r.get("sec_per_step_min", math.nan)) for r in runs])),
               "sec_per_step_max": float(np.nanmax([float(r.get("sec_per_step_max", math.nan)) for r in runs])),
               "steps": int(first.get("steps", 0)), "nodes": int(first.get("nodes", 0)),
               "n_vertices": int(first.get("n_vertices", 0)), "array_bytes": int(first.get("array_bytes", 0)),
               "device": first.get("device", "")}
        # the stepping cost without compilation and set-up: what a long production run pays
        rec["compute_seconds"] = rec["sec_per_step"] * rec["steps"]
        # the +-F_g pair (first repeat): v_odd = (v(-|F|) - v(+|F|)) / 2, the force-induced drift
        heavy = [r for r in runs if float(r.get("F_g", 0.0)) < 0 and r.get("repeat", 0) in (0, None)]
        light = [r for r in runs if float(r.get("F_g", 0.0)) > 0 and r.get("repeat", 0) in (0, None)]
        if heavy and light and "vm" in heavy[0]:
            m, p = heavy[0], light[0]
            vo, so, _, _ = odd_even(m["vm"], m["vm_se"], p["vm"], p["vm_se"])
            rec["v_odd"], rec["v_odd_se"] = float(vo), float(so)
            rec["v_leading"] = float(m.get("vm_leading", math.nan))
            rec["Ca_local"] = float(m["Ca_local"])
        rec["primary"] = primary
        for name in ("D_ratio", "Rh_ratio"):
            have = [r for r in runs if r.get(name) is not None and math.isfinite(float(r[name]))]
            if have:
                rec[name] = float(np.mean([float(r[name]) for r in have]))
                # the runs' mean error, not shrunk by sqrt(n): repeats are the same run, and the two
                # signs of F_g measure the same D
                ses = [float(r.get(f"{name}_se", math.nan)) for r in have]
                if all(math.isfinite(e) for e in ses):
                    rec[f"{name}_se"] = float(np.mean(ses))
        settings.append(rec)
    if primary is None:  # the first observable every setting has
        primary = next((o for o in OBSERVABLES if settings and all(o in st for st in settings)), "")
        for st in settings:
            st["primary"] = primary
    # the base setting is a point of every knob
    expanded = []
    knobs = list(dict.fromkeys(s["knob"] for s in settings if s["knob"] != "base"))
    for s in settings:
        if s["knob"] == "base":
            for k in knobs:
                if k in base_values:
                    expanded.append(s | {"knob": k, "value": base_values[k], "is_base": True})
            if not knobs or not any(k in base_values for k in knobs):
                expanded.append(s | {"is_base": True})
        else:
            expanded.append(s | {"is_base": False})
    refs = dict(opts.get("reference", {}))
    for k in dict.fromkeys(s["knob"] for s in expanded):
        series = [s for s in expanded if s["knob"] == k]
        ref_value = refs.get(k, base_values.get(k, series[-1]["value"]))
        ref = next((s for s in series if str(s["value"]) == str(ref_value)), series[-1])
        for s in series:
            s["reference"] = str(ref["value"])
            for obs in OBSERVABLES:
                if obs in s and obs in ref and ref[obs] not in (0, None) and math.isfinite(ref[obs]):
                    s[f"err_{obs}"] = float(s[obs] / ref[obs] - 1.0)
            if "v_odd" in s and math.isfinite(s.get("v_leading", math.nan)) and s["v_leading"]:
                s["err_v_odd_theory"] = float(s["v_odd"] / s["v_leading"] - 1.0)
            for obs, target in THEORY_TARGET.items():
                if obs in s:
                    s[f"err_{obs}_theory"] = float(s[obs] / target - 1.0)
    for s in expanded:
        s["value"] = _num(s["value"]) if s["knob"] in ("scale",) else s["value"]
    return expanded


def _resolution_fit(series: list[dict], obs: str):
    """:func:`validation.analysis.extrapolation.fit_resolution` of the settings of a resolution series
    (knob ``scale``) in ``obs``, weighted by ``<obs>_se`` where every point has one; None when the
    series has no asymptotic fit."""
    pts = {float(s["value"]): (float(s[obs]), float(s.get(f"{obs}_se", math.nan))) for s in series
           if isinstance(s.get(obs), float) and math.isfinite(s[obs])}
    if len(pts) < 3:
        return None
    sc = sorted(pts)
    return fit_resolution(sc, [pts[k][0] for k in sc], [pts[k][1] for k in sc])


def observed_order(series: list[dict], obs: str) -> tuple[float, float]:
    """Observed order p and the extrapolated value f_inf of a resolution series (knob ``scale``):
    the least-squares fit of f(s) = f_inf + C s^(-p) (h = 1/s the lattice spacing in units of the
    base's) to the settings' values of ``obs`` (:func:`validation.analysis.extrapolation.fit_resolution`:
    the finest three or more scales that form an asymptotic series). Returns (p, f_inf); NaNs when
    there is no such fit (fewer than three scales, a fit outside 0.3 < p < 10, or a limit more than
    twice the values' spread beyond the finest value: not in the asymptotic range)."""
    fit = _resolution_fit(series, obs)
    return (math.nan, math.nan) if fit is None else (fit.p, fit.f_inf)


def _theory_value(s: dict, obs: str) -> float:
    if obs in THEORY_TARGET:
        return THEORY_TARGET[obs]
    if obs == "v_odd":
        v = float(s.get("v_leading", math.nan))
        return v if math.isfinite(v) and v != 0 else math.nan
    return math.nan


def add_targets(settings: list[dict]) -> list[dict]:
    """The error of every setting against its benchmark's *target*, added to the settings in place.

    For each benchmark and observable the target is, in this order: the extrapolated value f_inf
    (with its standard error) of the benchmark's resolution series (the settings of knob
    ``scale``; :func:`validation.analysis.extrapolation.fit_resolution`) where that series has an asymptotic
    fit; else the theory (D_ratio and Rh_ratio: 1; v_odd: each setting's leading Perrin law
    ``v_leading``), exact (standard error 0). Each setting with the observable gets
    ``target_<obs>``, ``target_<obs>_se``, ``target_<obs>_source`` ("extrapolated" or "theory"),
    ``err_<obs>_target`` = <obs> / target - 1 [1] and ``err_<obs>_target_se``
    (:func:`validation.analysis.extrapolation.relative_error`; a setting without ``<obs>_se`` counts only the
    target's error, and keeps ``<obs>_se`` absent).

    Returns one row per benchmark and observable: benchmark, observable, source, value, se (NaN
    for a per-setting theory), p, scales (the resolution factors fitted, comma-separated; "" for
    theory)."""
    rows = []
    for bench in dict.fromkeys(s["benchmark"] for s in settings):
        mine = [s for s in settings if s["benchmark"] == bench]
        for obs in OBSERVABLES:
            have = [s for s in mine if isinstance(s.get(obs), float) and math.isfinite(s[obs])]
            if not have:
                continue
            fit = _resolution_fit([s for s in have if s["knob"] == "scale"], obs)
            if fit is not None:
                rows.append({"benchmark": bench, "observable": obs, "source": "extrapolated", "value": fit.f_inf,
                             "se": fit.f_inf_se, "p": fit.p, "scales": ", ".join(f"{x:g}" for x in fit.scales)})
            else:
                rows.append({"benchmark": bench, "observable": obs, "source": "theory",
                             "value": THEORY_TARGET.get(obs, math.nan), "se": 0.0 if obs in THEORY_TARGET else math.nan,
                             "p": math.nan, "scales": ""})
            for s in have:
                ref, ref_se = (fit.f_inf, fit.f_inf_se) if fit is not None else (_theory_value(s, obs), 0.0)
                if not math.isfinite(ref) or ref == 0:
                    continue
                se = float(s.get(f"{obs}_se", math.nan))
                e, e_se = relative_error(s[obs], se if math.isfinite(se) else 0.0, ref, ref_se)
                s.update({f"target_{obs}": ref, f"target_{obs}_se": ref_se,
                          f"target_{obs}_source": "extrapolated" if fit is not None else "theory",
                          f"err_{obs}_target": e, f"err_{obs}_target_se": e_se})
    return rows


def accuracy_report(campaign, result, device: str, stream=None) -> dict:
    """Report hook of a study campaign: the settings table (:func:`settings_table`) printed and
    written as ``settings.csv``/``settings.h5`` in the campaign's output directory, and one
    figure per observable (``knobs_<obs>.png``/``.pdf``: the observable against each knob's
    value). Returns {"settings": [...], "figures": {...}}."""
    stream = stream or sys.stdout
    opts = campaign.report_options
    bench = str(opts.get("benchmark", campaign.name))
    settings = settings_table(result.rows, list(campaign.sweep), opts, bench)
    out = Path(result.output_dir)
    write_records(out / "settings", settings)
    print(format_settings(settings), file=stream)
    figs = _knob_figures(out, settings, bench)
    return {"settings": settings, "figures": {k: str(v["png"]) for k, v in figs.items()}}


def _fmt(v, spec=".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def format_settings(settings: list[dict]) -> str:
    """A Markdown table of settings (one line each)."""
    head = ("| benchmark | knob | value | v_odd | err vs ref | err vs theory | D/(25/12 Ca) | err vs ref "
            "| R_h/R | err vs ref | primary: err vs target | run wall [s] (min-max) | ms/step (min-max) | steps "
            "| nodes | N | MB |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for s in settings:
        lines.append("| " + " | ".join([
            s["benchmark"], s["knob"], str(s["value"]) + (" (base)" if s.get("is_base") else ""),
            _fmt(s.get("v_odd")), _pct(s.get("err_v_odd")), _pct(s.get("err_v_odd_theory")),
            _fmt(s.get("D_ratio")), _pct(s.get("err_D_ratio")), _fmt(s.get("Rh_ratio")), _pct(s.get("err_Rh_ratio")),
            _pct_se(s.get(f"err_{s.get('primary')}_target"), s.get(f"err_{s.get('primary')}_target_se")),
            f"{s['wall_median']:.1f} ({s['wall_min']:.1f}-{s['wall_max']:.1f})",
            _ms(s["sec_per_step"]) + f" ({_ms(s['sec_per_step_min'])}-{_ms(s['sec_per_step_max'])})",
            str(s["steps"]), str(s["nodes"]), str(s["n_vertices"]), f"{s['array_bytes'] / 1e6:.1f}"]) + " |")
    return "\n".join(lines)


def _ms(v) -> str:
    return _fmt(1e3 * v if v is not None and math.isfinite(v) else math.nan)


def _pct(v) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{100 * v:+.1f} %"


def _pct_se(v, se) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{100 * v:+.1f}" + (f" +- {100 * se:.1f} %" if se is not None and math.isfinite(se) else " %")


def _knob_figures(out: Path, settings: list[dict], bench: str) -> dict:

    figs = {}
    for obs in OBSERVABLES:
        have = [s for s in settings if obs in s and math.isfinite(s[obs])]
        knobs = list(dict.fromkeys(s["knob"] for s in have))
        if not knobs:
            continue
        fig = Figure(figsize=(2.6 * len(knobs) + 0.6, 2.8))
        axes = fig.subplots(1, len(knobs), squeeze=False)
        for ax, k in zip(axes[0], knobs):
            ser = [s for s in have if s["knob"] == k]
            xs = [str(s["value"]) for s in ser]
            ax.errorbar(range(len(ser)), [s[obs] for s in ser],
                        yerr=[s.get(f"{obs}_se", 0.0) for s in ser], marker="o", ls="-")
            ax.set_xticks(range(len(ser)), xs, rotation=30, fontsize=7)
            ax.set_title(k, fontsize=9)
            if obs in THEORY_TARGET:
                ax.axhline(THEORY_TARGET[obs], color="k", lw=0.7, ls=":")
            elif obs == "v_odd" and all(math.isfinite(s.get("v_leading", math.nan)) for s in ser):
                ax.plot(range(len(ser)), [s["v_leading"] for s in ser], "k:", lw=0.8, label="5/96 law")
        axes[0][0].set_ylabel(obs)
        fig.suptitle(f"{bench}: {obs} by setting", fontsize=10)
        fig.tight_layout()
        figs[obs] = save_figure(fig, out, f"knobs_{obs}")
    return figs


# --------------------------------------------------------------------------------------------------
# the whole study
def recommend(settings: list[dict], tolerances=TOLERANCES) -> list[dict]:
    """For each benchmark (its primary observable) and tolerance: the cheapest setting (stepping time
    of a run) whose error against its knob's reference is within the tolerance. Returns a list of dicts (benchmark, observable, tol, setting, knob, value,
    err, wall_median, sec_per_step, device)."""
    out = []
    for bench in dict.fromkeys(s["benchmark"] for s in settings):
        rows = [s for s in settings if s["benchmark"] == bench]
        for obs in dict.fromkeys(s.get("primary", "") for s in rows):
            cand = [s for s in rows if math.isfinite(s.get(f"err_{obs}", math.nan))]
            if not cand:
                continue
            for tol in tolerances:
                good = [s for s in cand if abs(s[f"err_{obs}"]) <= tol]
                if not good:
                    out.append({"benchmark": bench, "observable": obs, "tol": tol, "setting": "none",
                                "knob": "", "value": "", "err": math.nan, "compute_seconds": math.nan,
                                "sec_per_step": math.nan, "device": rows[0]["device"]})
                    continue
                best = min(good, key=lambda s: s["compute_seconds"])
                out.append({"benchmark": bench, "observable": obs, "tol": tol, "setting": best["setting"],
                            "knob": best["knob"], "value": best["value"], "err": best[f"err_{obs}"],
                            "compute_seconds": best["compute_seconds"], "sec_per_step": best["sec_per_step"],
                            "device": best["device"]})
    return out


#: an upper limit's arrow reaches down by this factor (log axis)
_ARROW = 3.0


def pareto_points(settings: list[dict]) -> list[dict]:
    """The points of the Pareto figure: one per benchmark and setting (the base setting, a point of
    every knob, once, as knob "base") that has an error of its primary observable against its
    benchmark's target (:func:`add_targets`). Each point is a dict: benchmark, setting, knob,
    observable, source (the target's: "extrapolated"/"theory"), ``x`` = compute_seconds [s],
    ``value`` (the knob's), ``err`` (signed) and ``err_se`` [1] (NaN when unknown), ``measured_se`` (whether the
    measurement's own error is part of err_se), ``y`` = |err|, and ``kind``: "point" (|err| >
    err_se, or err_se unknown: drawn at |err| with the bar |err| +- err_se), "upper" (|err| <=
    err_se: zero within one standard error, drawn as the upper limit |err| + err_se) or "zero"
    (err = 0 with no positive error: drawn at the axis' bottom, marked so)."""
    out, seen = [], set()
    for s in settings:
        obs = s.get("primary", "")
        e = s.get(f"err_{obs}_target")
        if not obs or e is None or not math.isfinite(e) or (s["benchmark"], s["setting"]) in seen:
            continue
        seen.add((s["benchmark"], s["setting"]))
        se = float(s.get(f"err_{obs}_target_se", math.nan))
        y = abs(float(e))
        kind = "point"
        if math.isfinite(se) and y <= se:
            kind = "upper" if se > 0 else "zero"
        elif y == 0:
            kind = "zero"
        out.append({"benchmark": s["benchmark"], "setting": s["setting"],
                    "knob": "base" if s.get("is_base") else s["knob"], "value": s.get("value"), "observable": obs,
                    "source": s.get(f"target_{obs}_source", ""), "x": float(s["compute_seconds"]),
                    "err": float(e), "err_se": se, "y": y, "kind": kind,
                    "measured_se": math.isfinite(float(s.get(f"{obs}_se", math.nan)))})
    return out


def _targets_of(settings: list[dict]) -> dict:
    """benchmark -> (observable, value, se, source) of its primary observable's target."""
    out = {}
    for s in settings:
        obs = s.get("primary", "")
        if obs and f"target_{obs}" in s and s["benchmark"] not in out:
            out[s["benchmark"]] = (obs, float(s[f"target_{obs}"]), float(s[f"target_{obs}_se"]),
                                   s[f"target_{obs}_source"])
    return out


def pareto_figure(out: Path, settings: list[dict], device_label: str) -> dict:
    """|relative error| of each setting's primary observable against its benchmark's target
    (:func:`add_targets`: the extrapolated f_inf or the theory) versus the stepping time of a run,
    one marker per setting (:func:`pareto_points`), benchmarks by marker, knobs by colour (the base
    setting black), the Pareto front of each benchmark as a grey line. Bars: one standard error
    (the measurement's and the target's); a hollow marker: the measurement's own error is not
    known (the bar is the target's alone). A setting whose error is zero within its bar is an upper
    limit (an arrow down from |err| + se). The target itself is no point: an extrapolated target is
    a band over its benchmark's costs from the bottom up to its relative standard error
    se(f_inf) / |f_inf| (errors inside it are not resolved), a theory target a legend entry. The
    axis spans every point, bar and arrow (no floor). Writes ``pareto.png``/``.pdf``; returns their
    paths with ``points`` (the points drawn), ``ylim`` (the y range) and ``bands`` (benchmark ->
    band top)."""

    pts = pareto_points(settings)
    targets = _targets_of(settings)
    fig = Figure(figsize=(9.0, 4.8))
    ax = fig.subplots()
    markers = "osD^vP*X"
    benches = list(dict.fromkeys(p["benchmark"] for p in pts))
    knobs = list(dict.fromkeys(p["knob"] for p in pts if p["knob"] != "base"))
    palette = [matplotlib.colormaps["tab20"](i % 20) for i in range(20)]  # one colour per knob (up to 20)

    def colour(k):
        return "k" if k == "base" else palette[knobs.index(k) % len(palette)]

    bands = {}
    for b, (obs, val, se, source) in targets.items():
        if source == "extrapolated" and math.isfinite(se) and se > 0 and b in benches:
            bands[b] = se / abs(val)
    lows, highs = list(bands.values()), list(bands.values())
    for p in pts:
        se = p["err_se"] if math.isfinite(p["err_se"]) else 0.0
        if p["kind"] == "point":
            lows.append(p["y"] - se if p["y"] - se > 0 else p["y"])
            highs.append(p["y"] + se)
        elif p["kind"] == "upper":
            lows.append((p["y"] + se) / _ARROW)
            highs.append(p["y"] + se)
    if not lows:  # nothing but exact zeros (or nothing)
        lows, highs = [1e-3], [1e-1]
    ylim = (min(lows) / 2.0, max(highs) * 2.0)
    ax.set_ylim(*ylim)
    hatches = ["////", "\\\\", "xx", "..", "++", "--"]
    for i, (b, top) in enumerate(bands.items()):
        obs, val, se, _ = targets[b]
        xs = [p["x"] for p in pts if p["benchmark"] == b]  # the band spans its own benchmark's costs
        ax.fill_between([min(xs) / 1.25, max(xs) * 1.25], ylim[0], top, facecolor="0.85", edgecolor="0.55",
                        hatch=hatches[i % len(hatches)], lw=0.0, alpha=0.6, zorder=0,
                        label=f"{b} target: {obs} f_inf = {val:.4g} ± {se:.2g}")
    for b in benches:
        if b in targets and b not in bands:
            obs, val, se, source = targets[b]
            what = "theory (exact)" if source == "theory" else f"f_inf = {val:.4g}, error unknown"
            ax.plot([], [], ls="none", label=f"{b} target: {obs} {what}")
    if bands:
        ax.plot([], [], ls="none",
                label="band: the target's 1 se over its benchmark's\ncosts (errors inside it not resolved)")
    for p in pts:
        m, c = markers[benches.index(p["benchmark"]) % len(markers)], colour(p["knob"])
        face = c if p["measured_se"] else "none"
        se = p["err_se"] if math.isfinite(p["err_se"]) else None
        if p["kind"] == "point":
            ax.errorbar(p["x"], p["y"], yerr=se, fmt=m, color=c, mfc=face, ms=5.5, capsize=2, lw=0.9, zorder=3)
        elif p["kind"] == "upper":
            top = p["y"] + p["err_se"]
            ax.plot(p["x"], top, m, color=c, mfc=face, ms=5.5, zorder=3)
            ax.annotate("", xy=(p["x"], top / _ARROW), xytext=(p["x"], top), zorder=3,
                        arrowprops={"arrowstyle": "-|>", "color": c, "lw": 0.9, "shrinkA": 0, "shrinkB": 0})
        else:
            ax.plot(p["x"], ylim[0] * 1.3, "v", color=c, ms=6, zorder=3)
        if p["knob"] == "scale":  # the resolution series: which point is which scale
            at = {"point": p["y"], "upper": p["y"] + (p["err_se"] if p["kind"] == "upper" else 0.0)}
            ax.annotate(f"s={_fmt(p['value'], 'g')}", (p["x"], at.get(p["kind"], ylim[0] * 1.3)),
                        xytext=(4, 3), textcoords="offset points", fontsize=6, color="0.3")
    for bi, b in enumerate(benches):
        mine = sorted((p["x"], p["y"] + (p["err_se"] if p["kind"] == "upper" else 0.0)) for p in pts
                      if p["benchmark"] == b and p["kind"] != "zero")
        front, best = [], math.inf
        for x, y in mine:
            if y < best:
                front.append((x, y))
                best = y
        if front:
            ax.plot(*zip(*front), color="0.5", lw=0.8, zorder=2)
        ax.plot([], [], markers[bi % len(markers)], color="0.4", mfc="none", label=f"{b} (grey line: its front)")
    if any(p["knob"] == "base" for p in pts):
        ax.plot([], [], "o", color="k", label="base setting (a point of every knob)")
    for k in knobs:
        ax.plot([], [], "o", color=colour(k), label=k)
    if any(not p["measured_se"] for p in pts):
        ax.plot([], [], "o", color="0.4", mfc="none",
                label="hollow: no measurement error stored\n(bar: the target's alone)")
    if any(p["kind"] == "upper" for p in pts):
        ax.plot([], [], ls="none", label="arrow: zero within 1 se, drawn at |err| + se")
    if any(p["kind"] == "zero" for p in pts):
        ax.plot([], [], "v", color="0.4", label="error exactly 0 (at the axis bottom)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("stepping time of one run [s] (median s/step x steps)")
    ax.set_ylabel("|relative error| against the target\n(extrapolated f_inf, else theory)")
    ax.set_title(f"accuracy vs cost on {device_label}", fontsize=10)
    ax.legend(fontsize=6.5, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    got = tuple(float(v) for v in ax.get_ylim())
    return save_figure(fig, out, "pareto") | {"points": pts, "ylim": got, "bands": bands}


def _cell(column: str, text: str):
    """A cell of a stored ``accuracy.csv`` as the settings table holds it."""
    if column in ("value", "reference", "setting", "variant", "benchmark", "knob", "device", "primary") \
            or column.endswith("_source"):
        return text
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text) if text not in ("", "nan") else math.nan
    except ValueError:
        return text


def replot(table: str | Path, out: str | Path, device_label: str | None = None) -> dict:
    """Redraw the Pareto figure from a stored study table (``accuracy.csv`` of :func:`run_study`):
    the settings read back, their targets recomputed (:func:`add_targets`; a table written before
    the measurements recorded ``D_ratio_se``/``Rh_ratio_se`` gets the targets' errors alone for
    those, drawn hollow), ``pareto.png``/``.pdf`` written into ``out``. ``device_label``: the
    title's device (default: the table's device column). Returns :func:`pareto_figure`'s dict with
    ``targets`` (:func:`add_targets`' rows), ``device`` (the table's device) and ``settings`` (the
    rows read back, with their errors against the recomputed targets)."""
    with open(table, newline="") as fh:
        rows = [{k: _cell(k, v) for k, v in r.items() if v != ""} for r in csv.DictReader(fh)]
    if not rows:
        raise ValueError(f"{table}: no settings")
    for r in rows:
        if r.get("knob") == "scale":
            r["value"] = float(r["value"])
        for key in ("steps", "nodes", "n_vertices", "array_bytes", "n_runs"):
            if isinstance(r.get(key), float):
                r[key] = int(r[key])
    targets = add_targets(rows)
    device = rows[0].get("device", "")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig = pareto_figure(out, rows, device_label or f"{device} (from {table})")
    return fig | {"targets": targets, "device": device, "settings": rows}


def study_campaigns(name: str, only: list[str] | None = None) -> list[Path]:
    """The campaign files of study ``name`` (sorted), or those whose stem is in ``only``. Raises
    ValueError naming an unknown study or campaign."""
    if name not in STUDIES:
        raise ValueError(f"study {name!r} unknown (known: {', '.join(STUDIES)})")
    files = sorted(STUDIES[name].glob("*.toml"))
    if not files:  # a study of nothing would write an empty table over the docs' section
        raise ValueError(f"study {name!r}: no campaign files (*.toml) in {STUDIES[name]}")
    if only:
        stems = {f.stem for f in files}
        bad = [o for o in only if o not in stems]
        if bad:
            raise ValueError(f"--only {bad}: not campaigns of study {name!r} (known: {', '.join(sorted(stems))})")
        files = [f for f in files if f.stem in only]
    return files


def run_study(name: str = "accuracy", device: str = "auto", out: str | Path = "out/study_accuracy",
              only: list[str] | None = None, executor: str | None = None, workers: int | None = None,
              docs: str | Path | None = None, progress: bool = True, retry_failed: bool = False) -> dict:
    """Run every campaign of the study (each into ``out/<campaign name>``, resumable), gather the
    settings into ``out/accuracy.csv``/``.h5``, the Pareto figure ``out/pareto.png``, the
    recommendation table ``out/recommendation.csv``, and ``out/study.md`` (all tables); with ``docs``
    also write that Markdown into the device kind's section of the docs page. ``retry_failed``:
    rerun the runs recorded as failed (finished runs are never rerun). Returns a dict with
    the settings, the recommendations, the paths and the device name."""
    files = study_campaigns(name, only)
    campaigns = [load_campaign(f) for f in files]  # every file validated before any run
    device = campaign_device(device)
    for c in campaigns:
        c.expand(device, Path(out) / c.name)  # every scene validated before any run
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    settings, errors, run_seconds = [], [], 0.0
    for c in campaigns:
        res = run_campaign(c, device=device, executor=executor, workers=workers, output=out / c.name,
                           progress=progress, report=True, retry_failed=retry_failed)
        run_seconds += sum(float(r.get("wall_seconds") or 0.0) for r in res.rows if r.get("status") == "ok")
        if res.report_error:
            errors.append(f"{c.name}: {res.report_error}")
        if res.report:
            settings += res.report["settings"]
    if errors:
        raise RuntimeError("study reports failed: " + "; ".join(errors))
    wall = time.perf_counter() - t0
    dname = device_name(device)
    targets = add_targets(settings)
    write_records(out / "accuracy", settings)
    rec = recommend(settings)
    if rec:
        write_records(out / "recommendation", rec)
    fig = pareto_figure(out, settings, dname) if settings else {}
    text = study_markdown(name, settings, rec, dname, device, wall, files, run_seconds, targets)

    write_text_atomic(out / "study.md", text)
    if docs:
        write_docs_section(Path(docs), device_kind(device), text, fig.get("png"))
    return {"settings": settings, "recommendation": rec, "figure": fig, "device_name": dname,
            "wall_seconds": wall, "markdown": text, "targets": targets}


def study_markdown(name, settings, rec, dname, device, wall, files, run_seconds=math.nan, targets=None) -> str:
    """The study's tables as Markdown: a line naming the device, the date, the time and the command,
    then :func:`study_tables`."""
    head = (f"Measured on **{dname}** (`{device}`), {time.strftime('%Y-%m-%d')}: {len(settings)} settings; "
            f"the runs' wall times add up to {run_seconds / 60:.1f} min (this invocation {wall / 60:.1f} min; "
            f"finished runs are not redone); command: `python3 -m validation study {name} "
            f"--device {device}`; campaigns: {', '.join(f.stem for f in files)}.")
    return head + "\n\n" + study_tables(settings, rec, targets)


def study_tables(settings, rec, targets=None) -> str:
    """The settings' table, the targets of the errors in the figure with the resolution fits
    (``targets`` from :func:`add_targets`) and the recommendations, as Markdown."""
    lines = [format_settings(settings), ""]
    if targets:
        lines += ["Targets of the errors in the figure: the extrapolated value of the benchmark's resolution "
                  "series (fit f(s) = f_inf + C s^-p over the finest scales that form an asymptotic series; "
                  "p the observed order), else the theory:", "",
                  "| benchmark | observable | target | value | standard error | p | scales fitted |",
                  "|---|---|---|---|---|---|---|"]
        for t in targets:
            value = ("leading Perrin law (each setting's)" if t["observable"] == "v_odd" and t["source"] == "theory"
                     else _fmt(t["value"], ".4g"))
            lines.append(f"| {t['benchmark']} | {t['observable']} | {t['source']} | {value} | "
                         f"{_fmt(t['se'], '.2g')} | {_fmt(t['p'], '.2f')} | {t['scales'] or '-'} |")
        lines.append("")
    if rec:
        lines += ["Cheapest setting within the tolerance of its knob's reference (one knob changed "
                  "from the base at a time):", "",
                  "| benchmark | observable | tolerance | setting | error | stepping time of a run [s] | ms/step |",
                  "|---|---|---|---|---|---|---|"]
        for r in rec:
            lines.append(f"| {r['benchmark']} | {r['observable']} | {100 * r['tol']:.0f} % | {r['setting']} | "
                         f"{_pct(r['err'])} | {_fmt(r['compute_seconds'], '.3g')} | "
                         f"{_fmt(1e3 * r['sec_per_step'] if math.isfinite(r['sec_per_step']) else math.nan)} |")
    return "\n".join(lines) + "\n"


def docs_figure(page: Path, kind: str, figure: Path) -> Path:
    """Copy the Pareto figure ``figure`` (a png) to ``figures/accuracy_pareto_<kind>.png`` beside
    the Markdown page ``page``; returns the copy's path."""
    figdir = Path(page).parent / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    target = figdir / f"accuracy_pareto_{kind}.png"
    shutil.copyfile(figure, target)
    return target


def write_docs_section(path: Path, kind: str, text: str, figure: Path | None) -> None:
    """Replace (or append) the generated section of device kind ``kind`` ("cpu"/"cuda") in the
    Markdown page ``path``, between ``<!-- study:<kind>:begin -->`` and ``<!-- study:<kind>:end -->``;
    the figure is copied to ``docs/figures/accuracy_pareto_<kind>.png`` beside the page."""
    begin, end = f"<!-- study:{kind}:begin -->", f"<!-- study:{kind}:end -->"
    body = text
    if figure is not None:
        target = docs_figure(path, kind, figure)
        body += f"\n![accuracy vs cost, {kind}](figures/{target.name})\n"
    old = path.read_text() if path.exists() else "# Accuracy versus cost\n"
    block = f"{begin}\n{body}{end}"
    if begin in old and end in old:
        new = old[:old.index(begin)] + block + old[old.index(end) + len(end):]
    else:
        new = old.rstrip("\n") + f"\n\n## Measured: {kind}\n\n{block}\n"
    write_text_atomic(path, new)


# --------------------------------------------------------------------------------------------------
def add_cli(subparsers) -> argparse.ArgumentParser:
    """``lbib study NAME``: register the subcommand on an argparse subparsers object."""
    p = subparsers.add_parser("study", help="run a study (accuracy vs cost) and write its tables and figures",
                              description="Run every campaign of a study (resumable), gather the settings, "
                                          "and write the tables, the Pareto figure and the recommendation.")
    _add_arguments(p)
    p.set_defaults(func=_cmd_study)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help=f"study name ({', '.join(STUDIES)})")
    p.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    p.add_argument("--out", default=None, help="output directory (default out/study_<name>_<device kind>)")
    p.add_argument("--only", nargs="+", default=None, help="run only these campaigns (file stems)")
    p.add_argument("--executor", choices=["local", "processes", "dask"], default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--docs", default=None, help="write the tables into this Markdown page (e.g. docs/accuracy.md)")
    p.add_argument("--dry-run", action="store_true", help="list the runs of every campaign; run nothing")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs recorded as failed")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--replot", metavar="TABLE", default=None,
                   help="run nothing: redraw the Pareto figure from a stored accuracy.csv into --out, its targets "
                        "recomputed (with --docs also the tables of that page's device section and "
                        "docs/figures/accuracy_pareto_<device kind>.png)")


def _cmd_study(args) -> int:
    try:
        files = study_campaigns(args.name, args.only)
        if args.replot:
            return _cmd_replot(args)
        device = campaign_device(args.device)
        out = args.out or f"out/study_{args.name}_{device_kind(device)}"
        if args.dry_run:
            for f in files:
                campaign_main([str(f), "--dry-run", "--device", device, "--out", str(Path(out) / load_campaign(f).name)])
            return 0
        res = run_study(args.name, device=device, out=out, only=args.only, executor=args.executor,
                        workers=args.workers, docs=args.docs, progress=not args.no_progress,
                        retry_failed=args.retry_failed)
    except (SceneError, CampaignError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(res["markdown"])
    print(f"study {args.name}: {len(res['settings'])} settings in {res['wall_seconds'] / 60:.1f} min -> {out}")
    return 0


def _cmd_replot(args) -> int:
    res = replot(args.replot, args.out or f"out/study_{args.name}_replot")
    device = str(res["device"])
    if device != "cpu" and not device.startswith("cuda"):
        raise ValueError(f"--replot {args.replot}: the table's device column is {device!r}, not cpu or cuda[:N]")
    print(f"Pareto figure of {args.replot} -> {res['png']}")
    for t in res["targets"]:
        print(f"  {t['benchmark']} {t['observable']}: {t['source']} {_fmt(t['value'], '.4g')} "
              f"+- {_fmt(t['se'], '.2g')} (p = {_fmt(t['p'], '.2f')}, scales {t['scales'] or '-'})")
    if args.docs:
        kind = device_kind(device)
        page = Path(args.docs)
        write_docs_section(page, kind, replot_markdown(page, kind, args.replot, res), res["png"])
        print(f"tables and figure of {page}'s {kind} section redrawn (docs/figures/accuracy_pareto_{kind}.png)")
    return 0


def replot_markdown(page: Path, kind: str, table, res: dict) -> str:
    """The Markdown of a redrawn section: the measurement line of the page's section ``kind`` as it
    stands (where, when, how long the runs took), else one naming ``table``; then the tables of
    :func:`study_tables` with the targets recomputed by :func:`replot` (``res``, its result)."""
    head = f"Redrawn from the stored table `{table}`."
    begin = f"<!-- study:{kind}:begin -->"
    text = page.read_text() if page.exists() else ""
    if begin in text:
        first = text[text.index(begin) + len(begin):].lstrip("\n").split("\n", 1)[0]
        if first.startswith("Measured on"):
            head = first
    settings = res["settings"]
    return head + "\n\n" + study_tables(settings, recommend(settings), res["targets"])


def main(argv: list[str] | None = None) -> int:
    """``python3 -m validation.studies.accuracy NAME ...`` (same as ``lbib study``)."""
    p = argparse.ArgumentParser(prog="lbib study")
    _add_arguments(p)
    return _cmd_study(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
