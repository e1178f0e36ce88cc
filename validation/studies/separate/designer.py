"""The designer: map x_eq(u0) of both populations through :mod:`validation.campaigns` (resumable),
refine u0 and x_c around the best separation, measure its robustness, the approach from a uniform
inlet and verify it with direct trajectories (:func:`design`)."""
from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from ...campaigns import Campaign, Variant, campaign_device, run_campaign
from ...running.scene import SceneError, scene_from_dict
from ...running.solvers import preflight
from .confirm import LBM_MEASURE, check_lbm, confirm_lbm
from .maths import _approach_time, _nodes, approach, equilibrium_from_samples, exact_paths, refine_positions
from .measures import MAP_MEASURE, TRAJECTORY_MEASURE
from .outputs import print_summary, write_outputs
from .result import SeparationResult
from .schema import Channel, Population, SeparateError, check_pair, load_population


def _label(p: Population, u0c: float, x: float, extra: str = "") -> str:
    return f"c{p.key}_u{u0c!r}_x{x!r}{extra}"


def _run_batch(name: str, output: Path, jobs: dict[str, tuple[dict, dict]], measure: str, device: str,
               executor: str | None, workers: int | None, progress: bool) -> dict[str, dict]:
    """Run ``jobs`` (label -> (base scene, overrides)) as one campaign in ``output`` (run
    directories reused across calls); returns (label -> the run's table row, runs executed, runs
    found finished)."""
    if not jobs:
        return {}, 0, 0
    empty = {"cpu": {}, "cuda": {}}
    variants = [Variant(label, output / "populations", base, dict(over), copy.deepcopy(empty))
                for label, (base, over) in jobs.items()]
    camp = Campaign(path=output, name=name, description=f"separation designer: {name}", measure=measure,
                    output=str(output), base=None, base_scene=None, profile=copy.deepcopy(empty),
                    variants=variants, has_variants=True, sweep_mode="product", sweep={}, report=None)
    res = run_campaign(camp, device=device, executor=executor, workers=workers, output=output,
                       progress=progress, report=False)
    return {r["variant"]: r for r in res.rows}, res.n_done, res.n_skipped


class _Designer:
    """The staged runs of one design (kept in one object: the samples gathered so far)."""
    def __init__(self, pops, channel, d, out, device, executor, workers, progress, stream):
        self.pops, self.ch, self.d, self.out = pops, channel, d, out
        self.device, self.executor, self.workers, self.progress = device, executor, workers, progress
        self.stream = stream
        self.samples: dict[tuple[str, float], dict[float, dict]] = {}  # (key, canonical u0) -> x -> row
        self.n_runs = 0  # executed by this design
        self.n_reused = 0  # found finished in the output directory (an earlier design or a killed one)

    def log(self, msg: str) -> None:
        print(msg, file=self.stream, flush=True)

    def measure(self, points: list[tuple[float, float]], stage: str) -> None:
        """Make sure every (physical u0, x_over_d) of both populations is sampled."""
        jobs = {}
        for p in self.pops:
            for u0, x in points:
                u0c = p.canonical_u0(u0)
                if x in self.samples.get((p.key, u0c), {}):
                    continue
                jobs[_label(p, u0c, x)] = (p.canonical, {"flow.u0": u0c, "x_over_d": x}, p.key, u0c, x)
        if not jobs:
            return
        self.log(f"separate: {stage}: {len(jobs)} run(s)")
        rows, done, skipped = _run_batch("map", self.out / "map", {k: v[:2] for k, v in jobs.items()}, MAP_MEASURE,
                                         self.device, self.executor, self.workers, self.progress)
        self.n_runs += done
        self.n_reused += skipped
        for label, (_, _, key, u0c, x) in jobs.items():
            self.samples.setdefault((key, u0c), {})[x] = rows[label]

    def run_lbm(self, jobs: dict[str, tuple[dict, dict]]) -> dict[str, dict]:
        """Run the LBM confirmation's ``jobs`` (campaign ``<out>/lbm/``); label -> result row."""
        rows, done, skipped = _run_batch("lbm", self.out / "lbm", jobs, LBM_MEASURE, self.device, self.executor,
                                         self.workers, self.progress)
        self.n_runs += done
        self.n_reused += skipped
        return rows

    def curve(self, k: int, u0: float) -> dict:
        """Population k's samples at physical u0: x [L], v, se, vy_rel (sorted by x), x_eq."""
        p = self.pops[k]
        rows = [r for r in self.samples.get((p.key, p.canonical_u0(u0)), {}).values() if r.get("status") == "ok"]
        rows.sort(key=lambda r: r["x_mean"])
        x = np.array([r["x_mean"] for r in rows])
        v = np.array([r["vm"] for r in rows])
        se = np.array([r["vm_se"] for r in rows])
        # the axial velocity relative to the flow: mirror-canonical runs have it reversed
        flip = -1.0 if p.canonical_u0(u0) != u0 else 1.0
        vy = flip * np.array([r["vy_rel"] for r in rows])
        eq = equilibrium_from_samples(x, v, se)
        return {"x": x, "v": v, "se": se, "vy_rel": vy, "x_max": p.x_max(self.d), **eq,
                "n_failed": len(self.samples.get((p.key, p.canonical_u0(u0)), {})) - len(rows)}

    def separation(self, u0: float) -> tuple[float, list[dict]]:
        cs = [self.curve(0, u0), self.curve(1, u0)]
        xa, xb = cs[0]["x_eq"], cs[1]["x_eq"]
        s = abs(xa - xb) / self.d if math.isfinite(xa) and math.isfinite(xb) else math.nan
        return s, cs


def design(a_path, b_path, channel: Channel | None = None, device: str = "cpu", output=None,
           executor: str | None = None, workers: int | None = None, progress: bool = False,
           stream=None) -> SeparationResult:
    """Design the separation of two populations (module docstring): map, refine, robustness,
    approach, verification; writes the outputs and returns a :class:`SeparationResult`.

    Args:
        a_path, b_path: the population scene files (TOML).
        channel: the :class:`Channel` (default ``Channel()``).
        device: Warp device of the runs ("cpu", "cuda:0", "auto").
        output: output directory (default ``out/separate/<name>``, name from the channel or
            ``<A>_vs_<B>``).
        executor, workers, progress: as :func:`validation.campaigns.run_campaign`.
        stream: where the log and the table are printed (default stdout).
    Raises :class:`SeparateError` / :class:`validation.running.scene.SceneError` before any run.
    """
    t0 = time.perf_counter()
    stream = stream or sys.stdout
    ch = channel or Channel()
    pops, d = prepare(a_path, b_path, ch)
    device = campaign_device(device)
    name = ch.name or f"{pops[0].name}_vs_{pops[1].name}"
    out = Path(output) if output is not None else Path("out/separate") / name
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    D = _Designer(pops, ch, d, out, device, executor, workers, progress, stream)

    grid = ch.u0_grid()
    D.measure([(u, x) for u in grid for x in ch.x_over_d], "coarse map")
    stage = {u: "coarse" for u in grid}

    def best_of(us):
        cand = [(D.separation(u)[0], u) for u in us]
        cand = [(s, u) for s, u in cand if math.isfinite(s)]
        return max(cand) if cand else (math.nan, us[0])

    s_best, u_best = best_of(grid)
    if not s_best > 0:  # nothing to optimise (e.g. identical populations): the coarse map only
        D.log("separate: no separation anywhere on the map: no refinement, robustness, approach or verification")
        return _finish(D, stage, u_best, s_best, None, [], t0)
    if ch.refine:
        side = sorted(u for u in grid if u * u_best > 0)
        i = side.index(u_best)
        new = []
        for nb in ([side[i - 1]] if i > 0 else []) + ([side[i + 1]] if i + 1 < len(side) else []):
            lo, hi = sorted((abs(u_best), abs(nb)))
            new += [math.copysign(float(v), u_best) for v in np.geomspace(lo, hi, ch.refine + 2)[1:-1]]
        D.measure([(u, x) for u in new for x in ch.x_over_d], "u0 refinement")
        stage.update({u: "refine u0" for u in new})
        s_best, u_best = best_of(sorted(stage))
    # x refinement at the chosen u0: both populations' brackets, round after round
    xs_best = set(ch.x_over_d)
    for rnd in range(ch.refine_x):
        extra = set()
        for k, p in enumerate(pops):
            c = D.curve(k, u_best)
            if len(c["x"]):
                for xr in refine_positions(c["x"], c["v"], 0.0, c["x_max"], min_width=ch.refine_x_width * d):
                    extra.add(round(xr / d, 6))
        extra = sorted(x for x in extra if x not in xs_best and x * d + max(p.radius for p in pops) < d)
        if not extra:
            break
        D.measure([(u_best, x) for x in extra], f"x refinement at the chosen u0, round {rnd + 1}")
        xs_best |= set(extra)
    xs_best = sorted(xs_best)
    s_best, cs_best = D.separation(u_best)
    # robustness: u0 (1 +- delta), at the coarse positions and each population's tight bracket
    xs_rob = set(ch.x_over_d)
    for c in cs_best:
        if c["how"].startswith("zero crossing"):
            nominal = np.array(xs_best)
            i = int(np.searchsorted(nominal * d, c["x_eq"]))
            xs_rob |= {float(nominal[j]) for j in (i - 1, i) if 0 <= j < len(nominal)}
    delta = ch.robustness
    u_m, u_p = u_best * (1 - delta), u_best * (1 + delta)
    D.measure([(u, x) for u in (u_m, u_p) for x in sorted(xs_rob)], "robustness")
    stage.update({u_m: "robustness", u_p: "robustness"})
    s_m, s_p = D.separation(u_m)[0], D.separation(u_p)[0]
    robust = {"delta": delta, "u0_minus": u_m, "u0_plus": u_p, "S_minus": s_m, "S_plus": s_p,
              "dS_dlnu0": (s_p - s_m) / (math.log1p(delta) - math.log1p(-delta)),
              "loss": 1.0 - min(s_m, s_p) / s_best if s_best > 0 else math.nan}
    app = approach(cs_best, d, u_best, ch.n_inlet, ch.fraction)
    verify = _verify(D, u_best, cs_best) if ch.verify else []
    lbm = confirm_lbm(pops, ch, d, u_best, cs_best, D.run_lbm, D.log) if ch.confirm_lbm else []
    return _finish(D, stage, u_best, s_best, app, verify, t0, robust, lbm)


def _finish(D: "_Designer", stage: dict, u_best: float, s_best: float, app, verify: list, t0: float,
            robust: dict | None = None, lbm: list | None = None) -> "SeparationResult":
    """Tables, outputs and the printed summary of a design."""
    pops, d, ch = D.pops, D.d, D.ch
    map_rows = []
    for u in sorted(stage):
        s, cs = D.separation(u)
        map_rows.append({"u0": u, "stage": stage[u], "separation": s,
                         "x_eq_over_d": tuple(c["x_eq"] / d for c in cs), "x_eq_se_over_d": tuple(c["x_eq_se"] / d for c in cs),
                         "how": tuple(c["how"] for c in cs), "n_stable": tuple(c["n_stable"] for c in cs),
                         "direction": tuple(p.direction(u) for p in pops)})
    nan = math.nan
    robust = dict(robust or {"delta": ch.robustness, "u0_minus": nan, "u0_plus": nan, "S_minus": nan,
                             "S_plus": nan, "dS_dlnu0": nan, "loss": nan})
    robust["window"] = _window(map_rows, u_best, s_best)
    cs_best = D.separation(u_best)[1]
    samples = []
    for k, p in enumerate(pops):
        for u in sorted(stage):
            for x, r in sorted(D.samples.get((p.key, p.canonical_u0(u)), {}).items()):
                flip = -1.0 if p.canonical_u0(u) != u else 1.0
                samples.append({"population": k, "u0": u, "x_over_d": x,
                                "x_mean_over_d": r.get("x_mean_over_d", math.nan), "vm": r.get("vm", math.nan),
                                "vm_se": r.get("vm_se", math.nan), "vy_rel": flip * r.get("vy_rel", math.nan),
                                "D_mean": r.get("D_mean", math.nan), "status": r.get("status", "")})
    res = SeparationResult(populations=tuple(pops), channel=ch, d=d, map=map_rows, samples=samples, best_u0=u_best,
                           separation=s_best, x_eq_over_d=tuple(c["x_eq"] / d for c in cs_best),
                           x_eq_se_over_d=tuple(c["x_eq_se"] / d for c in cs_best),
                           how=tuple(c["how"] for c in cs_best), robust=robust, approach=app, verify=verify,
                           n_runs=D.n_runs, wall_seconds=0.0, output_dir=D.out, device=D.device, n_reused=D.n_reused,
                           lbm=list(lbm or []))
    res.wall_seconds = time.perf_counter() - t0
    res.paths = write_outputs(res)
    print_summary(res, D.stream)
    return res


def prepare(a_path, b_path, ch: Channel) -> tuple[tuple[Population, Population], float]:
    """Load and check both populations against the channel (everything that can be refused before
    a run, including the bead time-step and mobility checks of the closest-to-wall position).
    Returns ((A, B), d)."""


    wp.config.log_level = wp.LOG_WARNING
    problems, pops = [], []
    for path in (a_path, b_path):
        try:
            pops.append(load_population(path, ch.d, ch.steps))
        except SeparateError as exc:
            problems += exc.problems
        except SceneError as exc:
            problems += [(f"{Path(path).name}: {k}", v, r) for k, v, r in exc.problems]
    if problems:
        raise SeparateError(problems, f"{a_path} + {b_path}")
    a, b = pops
    check_pair(a, b, ch)
    d = float(ch.d or a.scene.get("domain", {}).get("d", 60.0))
    for p in pops:
        sc = copy.deepcopy(p.canonical)
        sc["flow"]["u0"] = ch.u0_max
        sc["particle"]["center"] = [max(ch.x_over_d) * d, 0.0, 0.0]
        try:
            preflight(scene_from_dict(sc, source=str(p.path)))
        except SceneError as exc:
            where = f"at the largest sampled position x_c/d = {max(ch.x_over_d)} (u0 = {ch.u0_max}): "
            problems += [(f"{p.path.name}: {k}", v, where + r) for k, v, r in exc.problems]
        if ch.confirm_lbm:  # the LBM twin of the particle, at the centre and u0_max, before any run
            problems += [(f"{p.path.name}: {k}", v, "with separate.confirm_lbm: " + r)
                         for k, v, r in check_lbm(p, ch, ch.u0_max, 0.0)]
    if problems:
        raise SeparateError(problems, f"{a_path} + {b_path}")
    return (a, b), d


def _window(rows: list[dict], u_best: float, s_best: float, level: float = 0.9) -> dict:
    """The u0 interval around u_best (same sign) where the mapped S (linear in ln|u0|) stays
    >= level * S_best: {"u0_lo", "u0_hi", "width_ln"}; an end is NaN where S is still above the
    level at the end of the map."""
    side = sorted((r for r in rows if r["u0"] * u_best > 0 and math.isfinite(r["separation"])),
                  key=lambda r: abs(r["u0"]))
    if not side or not s_best > 0:
        return {"u0_lo": math.nan, "u0_hi": math.nan, "width_ln": math.nan}
    lu = np.log([abs(r["u0"]) for r in side])
    s = np.array([r["separation"] for r in side])
    i = int(np.argmin(np.abs(lu - math.log(abs(u_best)))))
    thr = level * s_best

    def walk(step):
        j = i
        while 0 <= j + step < len(s):
            if s[j + step] < thr:
                a, b = s[j], s[j + step]
                return math.exp(lu[j] + (thr - a) * (lu[j + step] - lu[j]) / (b - a))
            j += step
        return math.nan

    lo, hi = walk(-1), walk(+1)
    return {"u0_lo": math.copysign(lo, u_best) if math.isfinite(lo) else math.nan,
            "u0_hi": math.copysign(hi, u_best) if math.isfinite(hi) else math.nan,
            "width_ln": math.log(hi / lo) if math.isfinite(lo) and math.isfinite(hi) else math.nan}


def _verify(D: _Designer, u0: float, curves: list[dict]) -> list[dict]:
    """Direct trajectories at u0 started at x_eq -+ offset d for each population (only the outer one
    at the centre); returns one record per trajectory with the map's prediction beside it."""
    ch, d = D.ch, D.d
    jobs, meta = {}, {}
    for k, (p, c) in enumerate(zip(D.pops, curves)):
        xe = c["x_eq"]
        if not math.isfinite(xe):
            continue
        starts = [xe + ch.verify_offset * d]
        if ch.verify_sides == "both" and xe - ch.verify_offset * d > 0.02 * d:
            starts.insert(0, xe - ch.verify_offset * d)
        X, V = _nodes(c["x"], c["v"], c["x_max"])
        x_hi = max(ch.x_over_d) * d  # stay inside the sampled range (closer to a wall is unmapped)
        for x0 in starts:
            x0 = min(x0, x_hi)
            x0_over_d = round(x0 / d, 6)
            tol = max(0.05 * abs(x0 - xe), 0.02 * p.radius)  # ~3 e-folds: enough to see the plateau
            t_need = _approach_time(X, V, x0, xe, tol)
            steps = ch.verify_steps or int(min(ch.verify_max_steps, math.ceil(t_need / p.dt) if math.isfinite(t_need)
                                                else ch.verify_max_steps))
            u0c = p.canonical_u0(u0)
            every = max(1, steps // 300)
            label = _label(p, u0c, x0_over_d, f"_n{steps}")
            meta[label] = (k, x0_over_d, steps, t_need, X, V)
            jobs[label] = (p.canonical, {"flow.u0": u0c, "x_over_d": x0_over_d, "run.steps": steps,
                                         "output.every": every})
    if not jobs:
        return []
    D.log(f"separate: verification: {len(jobs)} direct trajectory(ies)")
    rows, done, skipped = _run_batch("verify", D.out / "verify", jobs, TRAJECTORY_MEASURE, D.device, D.executor,
                                     D.workers, D.progress)
    D.n_runs += done
    D.n_reused += skipped
    out = []
    for label, (k, x0, steps, t_need, X, V) in meta.items():
        r = rows[label]
        rec = {"population": k, "x_start_over_d": x0, "steps": steps, "t_predicted_90": t_need,
               "x_eq_map_over_d": curves[k]["x_eq"] / d, "status": r.get("status", "")}
        if r.get("status") == "ok":
            xe = curves[k]["x_eq"]
            if r["settled"]:
                x_dir, how = r["x_plateau"], "plateau"
            elif math.isfinite(r["x_fit"]) and r["k_fit_span"] >= 1.0:
                x_dir, how = r["x_fit"], "exponential fit"
            else:
                x_dir, how = math.nan, "not converged"
            run_dir = next((D.out / "verify" / "runs").glob(f"{label[:120]}-*"), None)
            rms = math.nan
            t_x = None
            if run_dir is not None and (run_dir / "trajectory.npz").exists():
                z = np.load(run_dir / "trajectory.npz")
                pred = exact_paths(X, V, [abs(z["x"][0])], z["t"] - z["t"][0])[0]
                rms = float(np.sqrt(np.mean((np.abs(z["x"]) - pred) ** 2)) / d)
                t_x = (z["t"], z["x"], pred)
            towards = abs(r["x_final"] - xe) < abs(r["x_start"] - xe)
            # a 1-D flow never passes its attractor: a trajectory that has not converged is
            # consistent with the map when it moved towards x_eq and has not passed it
            not_passed = (r["x_final"] - xe) * (r["x_start"] - xe) >= 0 or abs(r["x_final"] - xe) <= D.ch.verify_tol * d
            if math.isfinite(x_dir):
                err = abs(x_dir - xe) / d
                verdict = "agrees" if err <= D.ch.verify_tol else "disagrees"
            else:
                err = math.nan
                verdict = "inconclusive" if towards and not_passed else "disagrees"
            rec.update(x_direct_over_d=x_dir / d, how=how, x_final_over_d=r["x_final"] / d,
                       x_fit_over_d=r["x_fit"] / d, x_fit_se_over_d=r["x_fit_se"] / d,
                       fit_efolds=r["k_fit_span"], settled=bool(r["settled"]), difference_over_d=err,
                       verdict=verdict, agrees=verdict == "agrees", rms_vs_prediction_over_d=rms,
                       moved_towards=bool(towards), sim_seconds=r.get("sim_seconds", math.nan))
            rec["_trajectory"] = t_x
        out.append(rec)
    return out


