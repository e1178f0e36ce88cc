"""Two particles crossing in linear shear: the lateral offsets before and after the encounter.

Set-up (``scenes/two_capsules_shear_*.toml``): two particles in a shear flow u_y = gammadot x,
started apart along the flow (Delta y_0 < 0: particle 0 behind particle 1) with an offset
Delta x_0 > 0 along the gradient, Delta = c_0 - c_1 of their centres of mass. The faster one catches
the slower one up, they pass and recede. For two force-free rigid spheres in Stokes flow an open
trajectory is symmetric fore and aft (Batchelor & Green, J. Fluid Mech. 56, 375 (1972)): Delta x
at Delta y equals Delta x at -Delta y, so the pair leaves with the offset it came with. A net shift
needs an irreversible ingredient: deformation (Lac, Morel & Barthes-Biesel, J. Fluid Mech. 573, 149
(2007)), contact forces, or walls (swapping trajectories).

:func:`crossing_offsets` reads the offsets off two centre-of-mass series (a pure function, tested
on synthetic trajectories); :func:`measure_pair_crossing` is the campaign measure (one run, both
particles' ``/observables/particle_<i>/center_of_mass`` from ``run.h5``), registered as one that
reads several particles; :func:`pair_crossing_report` writes the campaign's table and figure.
"""
from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
from matplotlib.figure import Figure  # no pyplot: no backend is chosen for the caller
from scipy.spatial import cKDTree

from bead_model.particles.geometry import volume_equivalent_radius
from bead_model.particles.shape import batch_volume_moments

from ..campaigns.tables import write_records
from .reports import save_figure
from .vm import campaign_run_scene, run_campaign_scene

#: the fields of a run's row that the report's table keeps, in order
RECORD_FIELDS = ("Ca", "R", "dx0_over_R", "dx_mirror_over_R", "asymmetry_over_R", "dx_end_over_R",
                 "shift_over_R", "dy_end_over_R", "min_gap_over_R", "min_vertex_gap", "repulsion_range")


def closest_vertex_gap(x0: np.ndarray, x1: np.ndarray) -> float:
    """The smallest distance between a vertex of one particle and a vertex of the other over the
    records: ``x0`` (T, N0, 3) and ``x1`` (T, N1, 3) float64 vertex positions [L] at the same T
    records; returns min over t, i, j of |x0[t, i] - x1[t, j]| [L] (no periodic images: the pair's
    own encounter). Where it stays at or above the membrane repulsion's cutoff the repulsion never
    acted at a record."""
    x0, x1 = np.asarray(x0, dtype=np.float64), np.asarray(x1, dtype=np.float64)
    if x0.ndim != 3 or x1.ndim != 3 or x0.shape[0] != x1.shape[0] or x0.shape[0] == 0 \
            or x0.shape[2] != 3 or x1.shape[2] != 3:
        raise ValueError(f"closest_vertex_gap needs (T, N, 3) positions of both particles at the same T > 0 "
                         f"records, got {x0.shape} and {x1.shape}")
    return float(min(cKDTree(a).query(b, k=1)[0].min() for a, b in zip(x0, x1)))


def crossing_offsets(c0, c1, R: float) -> dict:
    """The pair's offsets in units of ``R`` from the centre-of-mass series ``c0``, ``c1`` ((M, 3)
    float arrays [L], particle 0 and 1 at the same M record times, the flow along y and its
    gradient along x). Returns floats:

    - ``dx0_over_R``: Delta x = x_0 - x_1 at the first record;
    - ``dx_mirror_over_R``: Delta x at the first record after the crossing (Delta y changed sign)
      where Delta y reaches -Delta y_0, the mirror image of the start (linear interpolation in
      Delta y between the two records around it); NaN if the run ends before it;
    - ``asymmetry_over_R``: ``dx_mirror - dx0``, zero for a fore-aft symmetric (reversible) encounter;
    - ``dx_end_over_R``, ``dy_end_over_R``: Delta x and Delta y at the last record;
    - ``shift_over_R``: ``dx_end - dx0``, the net lateral shift;
    - ``min_gap_over_R``: the smallest centre distance |c_0 - c_1| over R, minus 2 (negative: the
      bounding spheres of radius R overlap, the membranes came into contact or deformed).

    Raises ValueError for series of other shapes, fewer than 2 records, R <= 0, or a start with
    Delta y_0 = 0 (no approach along the flow)."""
    c0, c1 = np.asarray(c0, dtype=float), np.asarray(c1, dtype=float)
    if c0.ndim != 2 or c0.shape[1] != 3 or c0.shape != c1.shape or len(c0) < 2:
        raise ValueError(f"c0 and c1 must be two (M, 3) arrays with M >= 2, got {c0.shape} and {c1.shape}")
    if not R > 0:
        raise ValueError(f"R must be > 0, got R={R!r}")
    d = (c0 - c1) / R
    dx, dy = d[:, 0], d[:, 1]
    if dy[0] == 0:
        raise ValueError("the pair starts with Delta y = 0: no approach along the flow to cross")
    target = -dy[0]
    after = np.nonzero(np.sign(dy) != np.sign(dy[0]))[0]
    mirror = math.nan
    if len(after):
        j0 = after[0]
        past = np.nonzero(np.abs(dy[j0:]) >= abs(target))[0]
        if len(past):
            j = j0 + past[0]
            if dy[j] == dy[j - 1]:  # j >= 1: the sign change puts j past the first record
                mirror = float(dx[j])
            else:
                w = (target - dy[j - 1]) / (dy[j] - dy[j - 1])
                mirror = float(dx[j - 1] + w * (dx[j] - dx[j - 1]))
    return {"dx0_over_R": float(dx[0]), "dx_mirror_over_R": mirror, "asymmetry_over_R": mirror - float(dx[0]),
            "dx_end_over_R": float(dx[-1]), "dy_end_over_R": float(dy[-1]),
            "shift_over_R": float(dx[-1] - dx[0]),
            "min_gap_over_R": float(np.min(np.linalg.norm(d, axis=1)) - 2.0)}


def _centres(h5_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Particles 0's and 1's centre-of-mass series ((M, 3) float64 [L]) from a run's ``run.h5``."""
    with h5py.File(h5_path, "r") as f:
        return (f["observables/particle_0/center_of_mass/value"][:],
                f["observables/particle_1/center_of_mass/value"][:])


def summarize_pair_crossing(h5_path: Path, scene, wall_seconds: float | None = None) -> dict:
    """:func:`crossing_offsets` of a finished run from its ``run.h5`` (particles 0 and 1), with ``R``
    [L] particle 0's volume-equivalent radius (3 V / (4 pi))^(1/3) at the first record and
    ``Ca = eta gammadot R / G_s`` (G_s particle 0's ``shear_modulus``, eta the fluid's dynamic
    viscosity, ``solver.viscosity()``), the closest vertex gap of the two particles over the records
    ``min_vertex_gap`` [L] (:func:`closest_vertex_gap`) beside the repulsion's cutoff
    ``repulsion_range`` [L] (NaN without a repulsion)."""
    c0, c1 = _centres(h5_path)
    with h5py.File(h5_path, "r") as f:
        x0 = f["particles/particle_0/position/value"][:]
        x1 = f["particles/particle_1/position/value"][:]
        tri = f["connectivity/particle_0_triangles"][:]
    V, _, _ = batch_volume_moments(x0[:1], tri)
    R = float(volume_equivalent_radius(V[0]))
    out = crossing_offsets(c0, c1, R)
    ca = float(scene.solver.viscosity()) * float(scene.flow.gammadot) * R / float(scene.particles[0].shear_modulus)
    rep = getattr(scene, "repulsion", None)
    out |= {"R": R, "Ca": ca, "records": len(c0), "min_vertex_gap": closest_vertex_gap(x0, x1),
            "repulsion_range": float(rep.range) if rep is not None else math.nan}
    if wall_seconds is not None:
        out["sim_seconds"] = float(wall_seconds)
    return out


def _check_scene(sc) -> None:
    if len(sc.particles or []) != 2:
        raise ValueError(f"measure_pair_crossing needs a scene of two particles ([[particles]]), "
                         f"got {len(sc.particles or [])}")
    if sc.flow is None or sc.flow.kind != "shear":
        raise ValueError(f"measure_pair_crossing needs flow.kind = 'shear', got {getattr(sc.flow, 'kind', None)!r}")


def measure_pair_crossing(scene: dict, run_dir: Path, device: str, overrides: dict | None = None) -> dict:
    """Campaign measurement: run ``scene`` (two particles in linear shear;
    :func:`validation.analysis.vm.run_campaign_scene`), then :func:`summarize_pair_crossing` on its
    ``run.h5``. Refuses a scene of other than two particles or without shear flow before any step
    (ValueError)."""
    sc, _ = campaign_run_scene(scene, Path(run_dir))
    _check_scene(sc)
    traj, sc, vtk = run_campaign_scene(scene, run_dir, device, overrides)
    return summarize_pair_crossing(Path(run_dir) / "run.h5", sc, traj.wall_seconds) | {"vtk": vtk}


def measure_pair_crossing_remeasure(scene: dict, run_dir: Path, previous: dict) -> dict:
    """:func:`measure_pair_crossing`'s measurement again from the run's own ``run.h5``."""
    sc, _ = campaign_run_scene(scene, Path(run_dir))
    return {**previous, **summarize_pair_crossing(Path(run_dir) / "run.h5", sc, previous.get("sim_seconds"))}


def pair_crossing_report(campaign, result, device: str, stream=None) -> dict:
    """The campaign's table (``pair_crossing.csv``/``.h5``: one row per finished run, the fields
    :data:`RECORD_FIELDS`) and figure (``pair_crossing.png``/``.pdf``: Delta x / R against
    Delta y / R of every run, read back from its ``run.h5``, with each start's offset dashed: a
    reversible encounter returns to it)."""
    out_dir = Path(result.output_dir)
    specs = {s.run_id: s for s in campaign.expand(device, result.output_dir)}
    rows = [r for r in result.rows if r.get("status") == "ok" and r["run_id"] in specs]
    records = [{"label": r["label"], **{k: r.get(k, math.nan) for k in RECORD_FIELDS}} for r in rows]
    lengths = ("R", "min_vertex_gap", "repulsion_range")
    write_records(out_dir / "pair_crossing", records,
                  units={"label": "", **{k: "L" if k in lengths else "1" for k in RECORD_FIELDS}})
    fig = Figure(figsize=(6.4, 4.4), constrained_layout=True)
    ax = fig.subplots()
    for k, r in enumerate(rows):
        c0, c1 = _centres(Path(specs[r["run_id"]].run_dir) / "run.h5")
        d = (c0 - c1) / r["R"]
        ax.plot(d[:, 1], d[:, 0], color=f"C{k}", lw=1.2,
                label=f"Ca = {r['Ca']:.2g}, Delta x_0 = {r['dx0_over_R']:.2f} R ({r['variant'] or r['label']})")
        ax.axhline(d[0, 0], color=f"C{k}", lw=0.8, ls="--")
    ax.set_xlabel("Delta y / R (along the flow)")
    ax.set_ylabel("Delta x / R (along the gradient)")
    ax.set_title(f"{campaign.name}: dashed, each start's offset (a reversible encounter returns to it)", fontsize=8)
    ax.legend(fontsize=6)
    if stream is not None:
        print(f"{'label':<40} " + " ".join(f"{k:>16}" for k in RECORD_FIELDS), file=stream)
        for rec in records:
            print(f"{rec['label']:<40} " + " ".join(f"{rec[k]:>16.4g}" for k in RECORD_FIELDS), file=stream)
    return {"table": str(out_dir / "pair_crossing.csv"), "paths": save_figure(fig, out_dir, "pair_crossing")}
