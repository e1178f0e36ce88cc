"""The designer's outputs: ``separation.h5`` (all tables), ``separation.csv``, ``samples.csv``,
``summary.json``, the figure ``separation.png``/``.pdf`` and the printed summary."""
from __future__ import annotations

import json
import math
import sys

import h5py
from matplotlib.figure import Figure  # no pyplot: no backend is chosen for the caller
import numpy as np

from ...analysis.reports import save_figure
from ...running.io.atomic import atomic_path, write_text_atomic
from .result import SeparationResult


def write_outputs(res: SeparationResult) -> dict:
    """``separation.h5`` (groups map, samples, approach, verify, attributes of the chosen point),
    ``separation.csv`` (the map), ``samples.csv``, ``summary.json``, ``separation.png``/``.pdf``
    in ``res.output_dir``. Returns {name: path}."""


    out = res.output_dir
    names = [p.name for p in res.populations]
    paths = {}
    summ = summary_dict(res)
    with atomic_path(out / "separation.h5") as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["summary"] = json.dumps(summ, default=str)
            f.attrs["populations"] = json.dumps(names)
            for key, val in summ.items():
                if isinstance(val, (int, float, str, bool)):
                    f.attrs[key] = val
            g = f.create_group("map")
            g.create_dataset("u0", data=np.array([r["u0"] for r in res.map]))
            g.create_dataset("separation", data=np.array([r["separation"] for r in res.map]))
            g.create_dataset("stage", data=np.array([r["stage"] for r in res.map], dtype=object),
                             dtype=h5py.string_dtype())
            for k, nm in enumerate(names):
                g.create_dataset(f"x_eq_over_d_{k}", data=np.array([r["x_eq_over_d"][k] for r in res.map]))
                g.create_dataset(f"x_eq_se_over_d_{k}", data=np.array([r["x_eq_se_over_d"][k] for r in res.map]))
                g.create_dataset(f"how_{k}", data=np.array([r["how"][k] for r in res.map], dtype=object),
                                 dtype=h5py.string_dtype())
                g.create_dataset(f"n_stable_{k}", data=np.array([r["n_stable"][k] for r in res.map]))
                g.attrs[f"population_{k}"] = nm
            s = f.create_group("samples")
            for col in ("population", "u0", "x_over_d", "x_mean_over_d", "vm", "vm_se", "vy_rel", "D_mean"):
                s.create_dataset(col, data=np.array([r[col] for r in res.samples]))
            s.create_dataset("status", data=np.array([r["status"] for r in res.samples], dtype=object),
                             dtype=h5py.string_dtype())
            if res.approach is not None:
                a = f.create_group("approach")
                ap = res.approach
                for col in ("t", "mean_abs_x", "s_t", "L", "mean_abs_x_L", "s_L", "t_pop_90"):
                    a.create_dataset(col, data=np.asarray(getattr(ap, col)))
                for col in ("s_final", "t_90", "L_90", "fraction", "upstream", "note"):
                    a.attrs[col] = getattr(ap, col)
            v = f.create_group("verify")
            for i, rec in enumerate(res.verify):
                gi = v.create_group(str(i))
                for key, val in rec.items():
                    if key == "_trajectory":
                        if val is not None:
                            gi.create_dataset("t", data=val[0])
                            gi.create_dataset("x", data=val[1])
                            gi.create_dataset("x_predicted", data=val[2])
                    elif isinstance(val, (int, float, str, bool, np.floating, np.integer)):
                        gi.attrs[key] = val
            lb = f.create_group("lbm")
            for rec in res.lbm:
                gi = lb.create_group(str(rec["population"]))
                for key, val in rec.items():
                    if key in ("x_over_d", "vm", "vm_se", "lattice"):
                        gi.create_dataset(key, data=np.asarray(val))
                    elif isinstance(val, (int, float, str, bool, np.floating, np.integer)):
                        gi.attrs[key] = val
    paths["h5"] = out / "separation.h5"
    cols = ["u0", "stage", "separation"] + [f"{c}_{n}" for n in names for c in ("x_eq_over_d", "x_eq_se_over_d", "how",
                                                                                   "direction")]
    lines = [",".join(cols)]
    for r in res.map:
        vals = [repr(r["u0"]), r["stage"], repr(r["separation"])]
        for k in range(2):
            vals += [repr(r["x_eq_over_d"][k]), repr(r["x_eq_se_over_d"][k]), r["how"][k].replace(",", ";"),
                     r["direction"][k]]
        lines.append(",".join(vals))
    write_text_atomic(out / "separation.csv", "\n".join(lines) + "\n")
    paths["csv"] = out / "separation.csv"
    scol = ["population", "u0", "x_over_d", "x_mean_over_d", "vm", "vm_se", "vy_rel", "D_mean", "status"]
    write_text_atomic(out / "samples.csv", ",".join(scol) + "\n" + "\n".join(
        ",".join(names[r[c]] if c == "population" else (r[c] if isinstance(r[c], str) else repr(r[c])) for c in scol)
        for r in res.samples) + "\n")
    paths["samples_csv"] = out / "samples.csv"
    write_text_atomic(out / "summary.json", json.dumps(summ, indent=2, default=str) + "\n")
    paths["summary"] = out / "summary.json"
    paths.update(separation_figure(res))
    return paths


def summary_dict(res: SeparationResult) -> dict:
    """The chosen operating point and its numbers as flat JSON-able values (units in the keys'
    docs: u0 [L/T], times [T], lengths [L]; ``*_over_d`` in d, ``t_90_flow`` in d / |u0|)."""
    ap = res.approach
    d, u = res.d, res.best_u0
    out = {"population_A": str(res.populations[0].path), "population_B": str(res.populations[1].path),
           "d": d, "best_u0": u, "separation": res.separation,
           "x_eq_over_d_A": res.x_eq_over_d[0], "x_eq_over_d_B": res.x_eq_over_d[1],
           "x_eq_se_over_d_A": res.x_eq_se_over_d[0], "x_eq_se_over_d_B": res.x_eq_se_over_d[1],
           "how_A": res.how[0], "how_B": res.how[1],
           "direction_A": res.populations[0].direction(u), "direction_B": res.populations[1].direction(u),
           "F_g_A": res.populations[0].F_g, "F_g_B": res.populations[1].F_g,
           **{f"robust_{k}": v for k, v in res.robust.items() if k != "window"},
           **{f"robust_window_{k}": v for k, v in res.robust.get("window", {}).items()},
           "n_runs": res.n_runs, "n_reused": res.n_reused, "wall_seconds": res.wall_seconds, "device": res.device}
    if ap is not None:
        out.update(s_final=ap.s_final, t_90=ap.t_90, L_90=ap.L_90, t_90_flow=ap.t_90 * abs(u) / d,
                   L_90_over_d=ap.L_90 / d, t_90_A=float(ap.t_pop_90[0]), t_90_B=float(ap.t_pop_90[1]),
                   fraction=ap.fraction, approach_note=ap.note)
    verdicts = [r.get("verdict", r.get("status", "")) for r in res.verify]
    out["verify_agree"] = verdicts.count("agrees")
    out["verify_inconclusive"] = verdicts.count("inconclusive")
    out["verify_disagree"] = len(verdicts) - out["verify_agree"] - out["verify_inconclusive"]
    out["verify_max_difference_over_d"] = max((r.get("difference_over_d", math.nan) for r in res.verify),
                                              default=math.nan)
    for rec in res.lbm:
        ab = "AB"[rec["population"]]
        out[f"lbm_status_{ab}"] = rec.get("status", "")
        for key in ("confirms", "within_error", "x_eq_lbm_over_d", "x_eq_lbm_se_over_d", "difference_over_d"):
            if key in rec:
                out[f"lbm_{key}_{ab}"] = rec[key]
    return out


def separation_figure(res: SeparationResult) -> dict:
    """The figure: (a) x_eq/d against u0 for both populations with S(u0) and the chosen point,
    (b) the separation against t |u0|/d and L/d, (c) the verification trajectories beside the
    map's prediction. Returns {"png", "pdf"} paths."""


    names = [p.name for p in res.populations]
    fig = Figure(figsize=(15, 4.4), constrained_layout=True)
    axes = fig.subplots(1, 3)
    ax = axes[0]
    us = np.array([r["u0"] for r in res.map])
    for k, (nm, col, mk) in enumerate(zip(names, ("C0", "C3"), ("o", "s"))):
        xe = np.array([r["x_eq_over_d"][k] for r in res.map])
        se = np.array([r["x_eq_se_over_d"][k] for r in res.map])
        wall = np.array([r["how"][k] == "wall" for r in res.map])
        ax.errorbar(us, xe, yerr=np.nan_to_num(se), color=col, marker=mk, ms=4, capsize=2, lw=1,
                    label=f"{nm} (F_g = {res.populations[k].F_g:g})")
        if wall.any():
            ax.plot(us[wall], np.full(wall.sum(), 1 - res.populations[k].radius / res.d), "^", color=col,
                    mfc="none", label=f"{nm}: to the wall")
    ax.plot(us, [r["separation"] for r in res.map], "k--", lw=1, label="separation |dx_eq| / d")
    ax.axvline(res.best_u0, color="0.5", lw=0.8)
    ax.plot([res.best_u0] * 2, res.x_eq_over_d, "*", color="k", ms=12, label=f"chosen u0 = {res.best_u0:.4g}")
    lin = min(abs(u) for u in us)
    ax.set_xscale("symlog", linthresh=lin)
    ax.set_xlabel("u0 (signed centre-line speed)")
    ax.set_ylabel("x_eq / d")
    ax.set_ylim(-0.05, 1.0)
    ax.legend(fontsize=7)
    ax.set_title("(a) stable lateral positions (bead model, Blake)", fontsize=9)
    ax = axes[1]
    ap = res.approach
    if ap is not None:
        u, d = abs(res.best_u0), res.d
        ax.semilogx(ap.t[1:] * u / d, ap.s_t[1:], "k-", label="s(t): against t |u0| / d")
        if not ap.upstream:
            ax.semilogx(ap.L[1:] / d, ap.s_L[1:], "C2-", label="s(L): against L / d")
        ax.axhline(ap.fraction * ap.s_final, color="0.6", lw=0.8, ls=":")
        if math.isfinite(ap.t_90):
            ax.axvline(ap.t_90 * u / d, color="k", lw=0.6, ls=":")
        if math.isfinite(ap.L_90):
            ax.axvline(ap.L_90 / d, color="C2", lw=0.6, ls=":")
        ax.set_xlabel("t |u0| / d  or  L / d")
        ax.set_ylabel("|<|x|>_A - <|x|>_B| / d")
        ax.legend(fontsize=7)
    ax.set_title(f"(b) uniform inlet at u0 = {res.best_u0:.4g}", fontsize=9)
    ax = axes[2]
    for rec in res.verify:
        tr = rec.get("_trajectory")
        if tr is None:
            continue
        col = ("C0", "C3")[rec["population"]]
        ax.plot(tr[0], np.abs(tr[1]) / res.d, "-", color=col, lw=1.2)
        ax.plot(tr[0], tr[2] / res.d, "--", color=col, lw=0.8)
        ax.axhline(rec["x_eq_map_over_d"], color=col, lw=0.5, ls=":")
    if not any(rec.get("_trajectory") is not None for rec in res.verify):
        ax.text(0.5, 0.5, "no direct trajectories (--no-verify, or no separation)", ha="center", va="center",
                transform=ax.transAxes, fontsize=8)
    ax.set_xlabel("t")
    ax.set_ylabel("|x_c| / d")
    ax.set_title("(c) direct trajectories (solid), map prediction (dashed), map x_eq (dotted)", fontsize=9)
    return save_figure(fig, res.output_dir, "separation")


def print_summary(res: SeparationResult, stream=None) -> None:
    """The map table and the chosen operating point, printed."""
    stream = stream or sys.stdout
    names = [p.name for p in res.populations]
    w = max(len(n) for n in names) + 8
    lines = [f"{'u0':>11} {'stage':>11} {'x_eq/d ' + names[0]:>{w}} {'x_eq/d ' + names[1]:>{w}} {'S':>7}"]
    for r in res.map:
        cell = [f"{x:.3f}" if math.isfinite(x) else h for x, h in zip(r["x_eq_over_d"], r["how"])]
        lines.append(f"{r['u0']:>11.4g} {r['stage']:>11} {cell[0]:>{w}} {cell[1]:>{w}} {r['separation']:7.3f}")
    s = summary_dict(res)
    rb = res.robust
    lines.append(f"chosen u0 = {res.best_u0:.5g} ({s['direction_A']} for {names[0]}, {s['direction_B']} for "
                 f"{names[1]}): separation |x_eq,A - x_eq,B| / d = {res.separation:.3f} "
                 f"(x_eq/d = {res.x_eq_over_d[0]:.3f}, {res.x_eq_over_d[1]:.3f})")
    lines.append(f"robustness: S = {rb['S_minus']:.3f} / {rb['S_plus']:.3f} at u0 (1 -+ {rb['delta']:g}); "
                 f"dS/dln u0 = {rb['dS_dlnu0']:.3g}; S >= 0.9 S_max for u0 in "
                 f"[{rb['window']['u0_lo']:.4g}, {rb['window']['u0_hi']:.4g}]")
    if res.approach is not None:
        lines.append(f"uniform inlet: final s = {s['s_final']:.3f}; {100 * s['fraction']:.0f} % after t_90 = {s['t_90']:.4g} "
                     f"(= {s['t_90_flow']:.4g} d/|u0|), channel length L_90 = {s['L_90']:.4g} (= {s['L_90_over_d']:.4g} d)"
                     + (f"; {s['approach_note']}" if s["approach_note"] else ""))
    for rec in res.verify:
        if rec.get("status") != "ok":
            lines.append(f"verify {names[rec['population']]} from x/d = {rec['x_start_over_d']}: {rec['status']}")
            continue
        lines.append(f"verify {names[rec['population']]} from x/d = {rec['x_start_over_d']:.3f} ({rec['steps']} steps, "
                     f"final x/d = {rec['x_final_over_d']:.4f}): {rec['how']} x/d = {rec['x_direct_over_d']:.4f} vs map "
                     f"{rec['x_eq_map_over_d']:.4f} (|diff| = {rec['difference_over_d']:.4f} d): {rec['verdict'].upper()}; "
                     f"rms vs the map's predicted path {rec['rms_vs_prediction_over_d']:.2g} d")
    for rec in res.lbm:
        head = f"LBM {names[rec['population']]} at u0 = {res.best_u0:.5g}"
        if rec.get("status") != "ok":
            lines.append(f"{head}: {rec.get('status')}" + (f" ({rec['refused']})" if "refused" in rec else ""))
            continue
        pts = ", ".join(f"v_x({x:.3f} d) = {v:.3g} +- {e:.2g}" for x, v, e in zip(rec["x_over_d"], rec["vm"], rec["vm_se"]))
        lines.append(f"{head} ({rec['lattice'][0]} x {rec['lattice'][1]} x {rec['lattice'][2]}, {rec['steps']} steps): "
                     f"{pts}: {'CONFIRMS' if rec['confirms'] else 'DOES NOT CONFIRM'} x_eq; LBM x_eq/d = "
                     f"{rec['x_eq_lbm_over_d']:.4f} +- {rec['x_eq_lbm_se_over_d']:.2g} vs map {rec['x_eq_over_d']:.4f} "
                     f"+- {rec['x_eq_se_over_d']:.2g} (diff {rec['difference_over_d']:+.4f} d, "
                     f"{'within' if rec['within_error'] else 'outside'} 2 sigma)")
    lines.append(f"{res.n_runs} run(s) executed, {res.n_reused} reused, {res.wall_seconds:.1f} s; outputs in "
                 f"{res.output_dir}")
    print("\n".join(lines), file=stream)


