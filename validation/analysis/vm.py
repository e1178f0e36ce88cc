"""One campaign run = one scene run + its migration measurement (the campaign's ``measure``).

:func:`measure_run` runs a scene through :func:`validation.running.runner.run` with its trajectory written to
``run.h5`` and the final state to ``vtk/``, then measures from the in-memory :class:`Trajectory`:

- ``vm``, ``vm_se``: the cross-stream drift dx_c/dt after the transient (the end of the transient
  found on D(t), :func:`validation.analysis.measure.migration_velocity`), with its standard error;
  ``vm_window`` "steady", or "last half (D never settles)" when D keeps changing to the end (a
  particle migrating fast through a changing shear rate): then the fit covers the last half;
  ``vm_tau_int`` the residuals' correlation time [records], ``vm_se_ok`` whether the error blocks
  are >= 3 correlation times long (else the error may be too small);
- ``vy``, ``vy_se``: dy_c/dt over the same window, and ``vy_rel`` = vy minus the imposed flow at the
  mean position (the force-induced velocity along the flow);
- ``x_mean`` and ``x_mean_over_d`` over the window, ``D_mean``, ``D_vertices_mean``, ``theta_mean``
  (shape deformation and inclination), ``Ca_local`` = gammadot(x_mean) eta R / G (G the surface
  shear modulus; for a ring the spring constant k; signed like gammadot), ``volume_drift`` max |V/V0 - 1|;
- the analytic force-induced drift at x_mean (``vm_leading``, ``vm_spheroid``, ``vm_triaxial``,
  ``vm_leading_triaxial``;
  :mod:`validation.analysis.analytic`) for capsules;
- ``sim_seconds`` (wall time of the stepping loop), ``steps``;
- ``x_fit_*``: a quadratic fit of x_c(t) over the same window with its covariance
  (:mod:`validation.analysis.position_fit`), from which a report reads the velocity at any
  position the window covered: the +-F_g pairs' odd part at one common position.

Units: the scene's (lattice units for the LBM). The force-induced (F_g-odd) part is obtained by the
campaign report from the runs at +F_g and -F_g (:func:`validation.analysis.measure.odd_even`).
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import warp as wp

from ..running.batch import run_batch
from ..running.runner import FileOutput, FinalSnapshot, Trajectory, run
from ..running.scene import Scene, scene_from_dict
from ..running.solvers import solver_kind
from ..running.units import SUMMARY_UNITS
from . import analytic
from .measure import fit_drift, local_velocity, migration_velocity, plateau_position
from .position_fit import FIELD_UNITS as FIT_UNITS, fit_fields, fit_trajectory

#: the units of this module's measures' result fields (validation.running.units; the campaign table states them)
UNITS: dict[str, str] = {
    **SUMMARY_UNITS, **FIT_UNITS, "vtk": "1", "batch_size": "1",
    "x_start_over_d": "1", "x_final_over_d": "1", "D_final": "1", "settle_check": "1", "settled": "1",
    "x_eq": "L", "x_eq_se": "L", "x_eq_over_d": "1",
}


def scene_viscosity(scene: Scene) -> float:
    """Dynamic viscosity eta of the scene: ``solver.eta`` (bead) or rho0 (tau - 1/2)/3 (LBM)."""
    return scene.solver.viscosity()


def imposed_velocity(scene: Scene, x: float) -> float:
    """The undisturbed flow's y velocity at lateral position x [velocity]."""
    fl = scene.flow
    if fl.kind == "poiseuille":
        return fl.u0 * (1.0 - x * x / scene.domain.d ** 2)
    if fl.kind == "shear":
        return fl.gammadot * x
    return 0.0


def local_shear_rate(scene: Scene, x: float) -> float:
    """du_y/dx of the undisturbed flow at x: -2 u0 x / d^2 (Poiseuille), gammadot (shear), 0."""
    fl = scene.flow
    if fl.kind == "poiseuille":
        return float(analytic.local_shear_rate(x, fl.u0, scene.domain.d))
    if fl.kind == "shear":
        return float(fl.gammadot)
    return 0.0


def steady_state_signal(traj: Trajectory, scene: Scene) -> np.ndarray:
    """The signal whose steadiness ends the transient: D(t) / |gammadot(x_c(t)) / gammadot(x_c(0))|
    in Poiseuille flow (the shape follows the local shear rate, which changes as the particle
    migrates: D itself never settles while x_c moves, D/Ca does), D(t) otherwise."""
    D = traj.taylor_deformation
    if scene.flow.kind != "poiseuille":
        return D
    x = traj.center_of_mass[:, 0]
    if np.any(np.sign(x) != np.sign(x[0])) or np.min(np.abs(x)) < 1e-3 * scene.domain.d:
        return D  # crosses or sits at the centre: no local Ca to normalise by
    return D / np.abs(x / x[0])


def window_start(traj: Trajectory, scene: Scene) -> int | None:
    """An explicit start of the fit window where D cannot say when the transient ends: without an
    imposed flow D is set by the force alone, relaxes on the membrane time eta R / G and then only
    follows the slow migration (near a wall it keeps changing with the distance): start after
    three membrane times, and after at least 10 % of the run. None (use D) with a flow. Raises
    ValueError when that leaves less than half the run (run longer)."""
    p = scene.particle
    if scene.flow.kind != "none":
        return None
    G = getattr(p, "shear_modulus", None) or getattr(p, "spring_k", None)
    t_mem = scene_viscosity(scene) * p.radius() / G if G else 0.0
    t = traj.time
    start = max(int(np.searchsorted(t, t[0] + 3.0 * t_mem)), int(math.ceil(0.1 * len(t))))
    if start > len(t) // 2:
        raise ValueError(f"the run (t = {t[-1] - t[0]:.4g}) is shorter than twice three membrane relaxation "
                         f"times eta R / G = {t_mem:.4g}: no steady window to fit; run longer")
    return start


#: blocks of the drift fit's error estimate (validation.analysis.measure.fit_drift)
N_BLOCKS = 8


def summarize(traj: Trajectory, scene: Scene) -> dict:
    """The measurement of one run (see the module docstring) as flat scalars."""
    t, com = traj.time, traj.center_of_mass
    # 8 blocks: the residuals of a tank-treading capsule are correlated over ~20 records, and the
    # block error is honest only for blocks of >= 3 correlation times (flagged in vm_se_ok)
    window = "steady"
    try:
        fit = migration_velocity(t, com[:, 0], steady_state_signal(traj, scene), start=window_start(traj, scene),
                                 n_blocks=N_BLOCKS, warn=False)
    except ValueError as exc:
        if "never reaches a steady state" not in str(exc):
            raise
        # D keeps changing because the particle migrates through a changing local shear rate (fast
        # near a wall, at large u0): the drift over the last half of the run is what the data
        # supports, and the row says so (vm_window), rather than leave a hole in a map
        fit = migration_velocity(t, com[:, 0], start=len(t) // 2, n_blocks=N_BLOCKS, warn=False)
        window = "last half (D never settles)"
    k0 = int(np.searchsorted(t, fit.t_start))
    fy = fit_drift(t, com[:, 1], start=k0, n_blocks=N_BLOCKS, warn=False)
    p = scene.particle
    R = p.radius()
    eta = scene_viscosity(scene)
    x_mean = float(fit.x_mean)
    gd = local_shear_rate(scene, x_mean)
    # Ca on the membrane's surface shear modulus (capsule), on the spring constant (ring; the paper
    # defines no Ca for the ring: docs/conventions.md §1); both are forces per length
    G = p.shear_modulus if p.kind == "capsule" else p.spring_k
    ca = gd * eta * R / G if G else math.nan
    out = {
        "vm": float(fit.v), "vm_se": float(fit.stderr), "vm_window": window, "t_start": float(fit.t_start),
        "t_end": float(fit.t_end),
        "n_fit": int(fit.n), "vm_tau_int": float(fit.tau_int),
        "vm_se_ok": bool(fit.n / N_BLOCKS >= 3.0 * fit.tau_int), "vy": float(fy.v), "vy_se": float(fy.stderr),
        "vy_rel": float(fy.v) - imposed_velocity(scene, x_mean),
        "x_mean": x_mean, "x_mean_over_d": x_mean / scene.domain.d, "x_start": float(com[0, 0]),
        "D_mean": float(np.mean(traj.taylor_deformation[k0:])),
        "D_vertices_mean": float(np.mean(traj.taylor_deformation_vertices[k0:])),
        "theta_mean": float(np.mean(traj.inclination_angle[k0:])),
        "Ca_local": float(ca), "R": float(R), "eta": float(eta),
        "volume_drift": float(np.nanmax(np.abs(traj.volume_ratio - 1.0))) if p.kind == "capsule" else math.nan,
        "sim_seconds": float(traj.wall_seconds), "steps": int(traj.step[-1]),
    }
    try:
        out.update(fit_fields(fit_trajectory(t, com[:, 0], k0, n_blocks=N_BLOCKS)))
    except ValueError:  # a window too short for the curved fit: the straight line stands alone
        pass
    ef = scene.external_force
    out["F_g"] = float(ef.F_g) if ef is not None else 0.0

    if p.kind == "capsule" and ef is not None and scene.flow.kind != "none" and G and abs(ca) < analytic.CA_MAX:
        for model in ("leading", "spheroid", "triaxial", "leading_triaxial"):
            if scene.flow.kind == "poiseuille":
                v = analytic.vm_poiseuille(x_mean, ef.F_g, scene.flow.u0, scene.domain.d, G, R, eta, model=model)
            else:
                v = analytic.vm_shear(ef.F_g, ca, R, eta, model=model)
            out[f"vm_{model}"] = float(v)
    return out


def _g(v) -> str:
    return "None" if v is None else f"{v:g}"


def describe_scene(sc: Scene) -> str:
    """A one-line description generated from the scene's own (resolved) values: solver, particle,
    walls and d, flow, external force, time step, steps. What a campaign run stores as
    ``meta.description``, so that the text cannot name values the run did not use."""
    dom, fl, p, ef, sol = sc.domain, sc.flow, sc.particle, sc.external_force, sc.solver
    parts = [f"{sol.kind} model"]
    if p is not None:
        x = ", ".join(f"{c:g}" for c in p.center)
        if p.kind == "capsule":
            shape = "" if p.is_icosphere() else f" ({p.mesh or p.shape})"
            law = "" if p.membrane_law == "neo_hookean" else f", Skalak C = {_g(p.skalak_C)}"
            parts.append(f"capsule{shape} N = {p.vertex_count()}, R = {p.radius():.4g}, G = {_g(p.shear_modulus)}"
                         f"{law}, kappa = {_g(p.bending)}, center = [{x}]")
        else:
            parts.append(f"ring N = {p.n_beads}, R = {p.radius():.4g}, k = {_g(p.spring_k)}, center = [{x}]")
    parts.append(f"walls = {dom.walls}, d = {dom.d:g}")
    if fl.kind == "poiseuille":
        parts.append(f"Poiseuille u0 = {_g(fl.u0)}")
    elif fl.kind == "shear":
        parts.append(f"shear gammadot = {_g(fl.gammadot)}")
    else:
        parts.append("no imposed flow")
    if ef is not None:
        parts.append(f"F_g = {ef.F_g:g} ({ef.apply})")
    parts.append(sol.describe_step())
    parts.append(f"{sc.run.steps} steps")
    return "; ".join(parts)


def campaign_run_scene(scene: dict, run_dir: Path, overrides: dict | None = None) -> tuple[Scene, dict]:
    """The scene a campaign run really runs, and the extra ``/parameters`` entries of its
    ``run.h5``: ``output.directory`` is ``run_dir`` (absolute), ``meta.description`` is generated
    from the resolved values (:func:`describe_scene`) and names the run directory (whose name is
    the campaign's label of the run: variant and sweep values). The base scene's own description
    (written for the base's values, which the campaign's overrides change) goes to
    ``/parameters/base_description``, marked as such; ``overrides`` (the campaign's sweep point,
    when the caller knows it) to ``/parameters/overrides``."""
    run_dir = Path(run_dir)
    sc = scene_from_dict(scene, source=str(run_dir))
    desc = f"campaign run {run_dir.name}: {describe_scene(sc)}"
    sc = sc.model_copy(update={"meta": sc.meta.model_copy(update={"description": desc}),
                               "output": sc.output.model_copy(update={"directory": str(run_dir.absolute())})})
    extra = {"campaign_run": run_dir.name}
    base = (scene.get("meta") or {}).get("description", "")
    if base:
        extra["base_description"] = {"text": base, "note": "the base scene's description: the values it names "
                                     "may differ from this run's (/parameters/scene holds the resolved ones)"}
    if overrides:
        extra["overrides"] = dict(overrides)
    return sc, extra


def _campaign_operations(run_dir: Path, every: int, parameters: dict | None = None) -> tuple[list, str]:
    """A campaign run's writers: the trajectory to ``run_dir/run.h5`` (H5MD, with ``parameters``
    as extra ``/parameters`` entries) and the last state to ``run_dir/vtk/`` (VTK goes through
    pyvista, a dependency a bare GPU machine may lack: then none is written and the returned
    string says so)."""
    ops = [FileOutput(run_dir, ["hdf5"], every, None, parameters=parameters)]
    vtk = importlib.util.find_spec("pyvista") is not None
    if vtk:
        ops.append(FinalSnapshot(run_dir))
    return ops, "vtk/series.pvd" if vtk else "not written (pyvista missing)"


def _quiet_warp() -> None:
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines from the campaign's workers


def run_campaign_scene(scene: dict, run_dir: Path, device: str,
                       overrides: dict | None = None) -> tuple[Trajectory, Scene, str]:
    """Run one campaign scene (a dict) on ``device`` with its trajectory written to
    ``run_dir/run.h5`` (H5MD) and its last state to ``run_dir/vtk/``; returns (trajectory, the
    validated scene, what was written as VTK). The scene stored (and returned) is the one that ran:
    its output directory ``run_dir`` and a description generated from its values
    (:func:`campaign_run_scene`; ``overrides`` go to ``/parameters/overrides``)."""
    _quiet_warp()
    run_dir = Path(run_dir)
    sc, extra = campaign_run_scene(scene, run_dir, overrides)
    ops, vtk = _campaign_operations(run_dir, sc.output.every, extra)
    traj = run(sc, device=device, operations=ops, out_dir=run_dir)
    return traj, sc, vtk


def run_campaign_batch(scenes: list[dict], run_dirs: list, device: str,
                       overrides: list[dict] | None = None) -> list[tuple]:
    """:func:`run_campaign_scene` for bead scenes that share a batch
    (:func:`validation.running.batch.run_batch`; ``overrides``: one dict per scene, or None): per scene
    ``(trajectory or the exception that ended it, the validated scene, what was written as VTK)``."""
    _quiet_warp()
    overrides = overrides or [None] * len(scenes)
    made = [campaign_run_scene(sc, Path(d), ov) for sc, d, ov in zip(scenes, run_dirs, overrides)]
    scs = [sc for sc, _ in made]
    vtks = {}

    def operations(k):
        ops, vtks[k] = _campaign_operations(Path(run_dirs[k]), scs[k].output.every, made[k][1])
        return ops

    res = run_batch(scs, device=device, out_dirs=[Path(d) for d in run_dirs], operations=operations)
    return [(r, sc, vtks.get(k, "not written (refused before the first step)")) for k, (r, sc) in enumerate(zip(res, scs))]


def measure_run(scene: dict, run_dir: Path, device: str, overrides: dict | None = None) -> dict:
    """Campaign measurement: :func:`run_campaign_scene` (``overrides``, the campaign's, stored in
    run.h5), then :func:`summarize`'s scalars."""
    traj, sc, vtk = run_campaign_scene(scene, run_dir, device, overrides)
    return summarize(traj, sc) | {"vtk": vtk}


def _per_member(outcomes: list[tuple], measure) -> list:
    """``measure(trajectory, scene, vtk)`` of each member, or the exception that ended it (a
    member's failed measurement is its own)."""
    out = []
    for traj, sc, vtk in outcomes:
        if isinstance(traj, BaseException):
            out.append(traj)
            continue
        try:
            out.append(measure(traj, sc, vtk))
        except Exception as exc:  # noqa: BLE001 - recorded as that member's failure
            out.append(exc)
    return out


def measure_run_remeasure(scene: dict, run_dir: Path, previous: dict) -> dict:
    """:func:`measure_run`'s measurement again from the run's own ``run.h5`` (its observables;
    nothing is stepped) for the campaign's ``scene`` of that run: the record ``previous`` with every
    field :func:`summarize` gives replaced (``sim_seconds`` kept: the file does not hold it)."""
    traj = Trajectory.from_h5md(Path(run_dir) / "run.h5")
    traj.wall_seconds = float(previous.get("sim_seconds", math.nan))
    sc, _ = campaign_run_scene(scene, run_dir)
    return {**previous, **summarize(traj, sc)}


def measure_run_batch(scenes: list[dict], run_dirs: list, device: str, overrides: list[dict] | None = None) -> list:
    """The batched form of :func:`measure_run` (what a campaign uses for bead runs that share a
    batch): per scene its result dict, or the exception that ended it."""
    return _per_member(run_campaign_batch(scenes, run_dirs, device, overrides),
                       lambda traj, sc, vtk: summarize(traj, sc) | {"vtk": vtk, "batch_size": len(scenes)})


#: seconds per unit of work, measured (docs/performance.md): LBM per lattice update (+ per vertex
#: and step for the IBM), bead model per bead pair and velocity evaluation
COST = {"cpu": {"lbm_cell": 1.0e-7, "ibm_vertex": 2.0e-6, "oseen_pair": 1.0e-8, "blake_pair": 5.0e-8, "launch": 1e-3},
        "cuda": {"lbm_cell": 1.0e-10, "ibm_vertex": 1.0e-8, "oseen_pair": 5e-11, "blake_pair": 2e-10, "launch": 5e-5}}


def estimate(scene: dict, device: str) -> float:
    """A rough wall time [s] of :func:`measure_run` for ``scene`` on ``device`` from :data:`COST`
    (compilation excluded): what a campaign prints before it starts."""
    sc = scene_from_dict(scene)
    c = COST["cpu" if device.startswith("cpu") else "cuda"]
    steps = sc.run.steps
    return steps * solver_kind(sc).step_cost(sc, c)


def measure_equilibrium(scene: dict, run_dir: Path, device: str, overrides: dict | None = None) -> dict:
    """Campaign measurement of the stable lateral position: run ``scene`` long enough for the
    particle to settle, and find the plateau of x_c(t) (:func:`equilibrium_summary`). Writes what
    :func:`run_campaign_scene` writes."""
    return equilibrium_summary(*run_campaign_scene(scene, run_dir, device, overrides))


def measure_equilibrium_batch(scenes: list[dict], run_dirs: list, device: str,
                              overrides: list[dict] | None = None) -> list:
    """The batched form of :func:`measure_equilibrium`: per scene its result dict, or the
    exception that ended it."""
    return _per_member(run_campaign_batch(scenes, run_dirs, device, overrides),
                       lambda traj, sc, vtk: equilibrium_summary(traj, sc, vtk) | {"batch_size": len(scenes)})


def equilibrium_summary(traj: Trajectory, sc: Scene, vtk: str) -> dict:
    """The plateau of x_c(t) (:func:`validation.analysis.measure.plateau_position`, band 2 % of the particle
    radius) once :func:`settled` says the particle has come to rest. Returns ``x_eq``,
    ``x_eq_se``, ``x_eq_over_d``, ``settled`` (False, with x_eq = NaN, when x_c still creeps at the
    end: run longer), ``settle_check`` (the reason), ``x_start_over_d``, ``x_final_over_d``,
    ``D_final``, ``sim_seconds``, ``steps``, ``vtk``."""
    d, R = sc.domain.d, sc.particle.radius()
    x = traj.center_of_mass[:, 0]
    out = {"x_start_over_d": float(x[0] / d), "x_final_over_d": float(x[-1] / d),
           "D_final": float(traj.taylor_deformation[-1]), "sim_seconds": float(traj.wall_seconds),
           "steps": int(traj.step[-1]), "vtk": vtk}
    atol = 0.02 * R
    ok, why = settled(traj.time, x, atol)
    out["settle_check"] = why
    if ok:
        xe, se, _ = plateau_position(traj.time, x, atol=atol)
        out.update(x_eq=float(xe), x_eq_se=float(se), x_eq_over_d=float(xe / d), settled=True)
    else:
        out.update(x_eq=math.nan, x_eq_se=math.nan, x_eq_over_d=math.nan, settled=False)
    return out


def settled(t: np.ndarray, x: np.ndarray, atol: float) -> tuple[bool, str]:
    """Whether a trajectory x(t) has come to rest at a stable position: either it decelerated
    (the drift over the last 30 % of the run is below 1/5 of the fastest drift along it, measured
    over 10 windows, and the particle moved by more than ``atol``) or it never moved (the fastest
    drift times the run's duration is below atol / 10: it started there); and
    :func:`validation.analysis.measure.plateau_position` finds the plateau. A slow steady creep is not
    settled. Returns (bool, reason)."""
    n = len(t)
    window = max(24, n // 10)
    if n < 2 * window:
        return False, f"too few records ({n}) to judge"
    _, v_loc, _ = local_velocity(t, x, window)
    v_max = float(np.max(np.abs(v_loc)))
    v_end = abs(fit_drift(t, x, start=int(0.7 * n), n_blocks=4, warn=False).v)
    span = float(t[-1] - t[0])
    if v_max * span < 0.1 * atol:
        why = f"never moved (max drift {v_max:.3g} x duration {span:.3g} < atol/10)"
    elif v_end < 0.2 * v_max and float(np.ptp(x)) > atol:
        why = f"decelerated (final drift {v_end:.3g} < max drift {v_max:.3g} / 5)"
    else:
        return False, f"still creeping (final drift {v_end:.3g}, max drift {v_max:.3g}): run longer"
    try:
        plateau_position(t, x, atol=atol)
    except ValueError as exc:
        return False, f"no plateau: {exc}"
    return True, why
