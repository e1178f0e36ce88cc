"""Run one validated scene: assemble the solver from its effects, step it, write outputs on the
cadences, stop a diverging run with the last good state saved.

The loop is written out in order (HOOMD-style): ``advance`` the simulation to the next event (output
or check step) without host reads, then on the host: finiteness check -> outputs. Outputs:

- ``<dir>/run.h5``: H5MD file (trajectory, observables, resolved scene, effects, units);
- ``<dir>/trajectory.png``: centre-of-mass trajectory (with HDF5 output);
- ``<dir>/vtk/``: ``particle_<step>.vtp`` (+ ``fluid_<step>.vti`` for the LBM) and ``series.pvd``
  listing both series on one time axis (ParaView opens it);
- on divergence: ``<dir>/last_good_state.npz`` and :class:`SimulationDiverged` naming the step and
  the cause.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

from .io import H5MDWriter, PVDCollection, write_membrane_vtp, write_ring_vtp, write_vti
from .scene import Scene


class SimulationDiverged(RuntimeError):
    """A run produced non-finite values. ``step`` (int), ``cause`` (str), ``saved`` (path of the last
    good state) are attributes."""

    def __init__(self, step: int, cause: str, saved: Path | None):
        self.step, self.cause, self.saved = step, cause, saved
        super().__init__(f"run diverged at step {step}: {cause}; last good state saved to {saved}")


@dataclass
class RunResult:
    """What a finished run produced: output paths (H5MD file, ParaView collection, trajectory
    figure), the number of steps, wall time [s], and the last observables (name -> value)."""

    directory: Path
    h5: Path | None
    pvd: Path | None
    figure: Path | None
    steps: int
    wall_seconds: float
    effects: list[str]
    observables: dict = field(default_factory=dict)


def resolve_device(name: str) -> str:
    """``"auto"`` -> ``"cuda:0"`` when Warp sees a CUDA device, else ``"cpu"``; other names pass."""
    import warp as wp

    wp.init()
    if name == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device = {name!r}: no CUDA device is available (use 'cpu' or 'auto')")
    return name


def _next_event(step: int, every: list[int], last: int) -> int:
    nxt = [((step // e) + 1) * e for e in every if e]
    return min(min(nxt), last) if nxt else last


def run_scene(scene: Scene, out_dir: str | Path | None = None, device: str | None = None,
              steps: int | None = None, progress: bool = True) -> RunResult:
    """Run ``scene`` and write its outputs.

    Parameters
    ----------
    scene : validated scene; out_dir : output directory (default ``scene.output_directory()``);
    device : overrides ``scene.device``; steps : overrides ``scene.run.steps``;
    progress : show a tqdm progress bar.
    """
    from .assemble import assemble  # solver code is imported only when a run is asked for

    dev = resolve_device(device or scene.device)
    out = Path(out_dir or scene.output_directory())
    n_steps = int(steps or scene.run.steps)
    sim = assemble(scene, dev)  # refuses bad parameters before anything is written
    out.mkdir(parents=True, exist_ok=True)
    effects = scene.effects()
    fmts = set(scene.output.formats)
    every, check, fields_every = scene.output.every, scene.check_every(), scene.output.fields_every

    cells = sim.connectivity()  # (F, 3) triangles or (N, 2) bonds
    h5 = None
    if "hdf5" in fmts:
        h5 = H5MDWriter(out / "run.h5", scene=scene.resolved() | {"device": dev}, effects=effects,
                        units=sim.units)
        if sim.has_particle:
            edges, boundary = sim.box()
            h5.set_box(sim.particle_name, edges, boundary)
            h5.set_connectivity(f"{sim.particle_name}_{'triangles' if cells.shape[1] == 3 else 'bonds'}",
                                cells, f"/particles/{sim.particle_name}")
    pvd = PVDCollection(out / "vtk" / "series.pvd") if "vtk" in fmts else None

    def write_outputs(with_fields: bool):
        obs = sim.observables()
        pos = sim.positions() if sim.has_particle else None
        if h5 is not None:
            if pos is not None:
                h5.append_particles(sim.particle_name, sim.step, sim.time, pos)
            for name, (value, unit) in obs.items():
                h5.append_observable(name, sim.step, sim.time, value, unit)
            h5.flush()
        if pvd is not None and pos is not None:
            path = out / "vtk" / f"particle_{sim.step:08d}.vtp"
            if cells.shape[1] == 3:
                write_membrane_vtp(path, pos, cells, sim.point_data())
            else:
                write_ring_vtp(path, pos, sim.point_data())
            pvd.add(sim.time, path, part=0)
        if with_fields:
            fl = sim.fields()
            if fl is not None:
                if pvd is not None:
                    path = out / "vtk" / f"fluid_{sim.step:08d}.vti"
                    write_vti(path, fl["arrays"], fl["origin"], fl["spacing"])
                    pvd.add(sim.time, path, part=1)
                if h5 is not None:
                    for name, arr in fl["arrays"].items():
                        h5.append_observable(f"fluid/{name}", sim.step, sim.time, arr, fl["units"].get(name, ""))
        return obs

    t0 = _time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, desc=scene.meta.name, unit="step", dynamic_ncols=True)
    try:
        obs = write_outputs(with_fields=sim.has_fields and fields_every is not None)
        sim.mark_good()
        while sim.step < n_steps:
            target = _next_event(sim.step, [every, check, fields_every or 0], n_steps)
            before = sim.step
            sim.advance(target - sim.step)
            if bar is not None:
                bar.update(sim.step - before)
            last = sim.step == n_steps
            want_fields = sim.has_fields and (
                (fields_every is not None and sim.step % fields_every == 0) or last)
            want_output = sim.step % every == 0 or last or want_fields
            # check before any output, so that no non-finite value is ever written
            if want_output or sim.step % check == 0:
                ok, cause = sim.check()
                if not ok:
                    saved = sim.save_last_good(out / "last_good_state.npz")
                    raise SimulationDiverged(sim.step, cause, saved)
                sim.mark_good()
            if want_output:
                obs = write_outputs(with_fields=want_fields)
    except SimulationDiverged:
        if h5 is not None:
            h5.close()  # keep the trajectory up to the last output, under its final name
        raise
    except BaseException:
        if h5 is not None:
            h5.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    h5_path = h5.close() if h5 is not None else None
    figure = None
    if h5_path is not None and sim.has_particle:
        from .figures import plot_trajectory

        figure = plot_trajectory(h5_path, out / "trajectory.png")
    return RunResult(out, h5_path, pvd.path if pvd else None, figure, sim.step,
                     _time.perf_counter() - t0, effects, {k: v for k, (v, _) in obs.items()})
