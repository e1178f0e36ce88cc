"""Run a validated scene: one loop for both solvers, with operations attached on their own periods.

HOOMD-style: :func:`run` assembles the :class:`validation.running.sims.Simulation` from the scene's effects,
then repeats, in order,

1. ``advance`` to the next step at which some operation is due (no host reads in between);
2. the :class:`Checker` (the device watchdog, :mod:`validation.running.sims.watchdog`) every
   ``run.check_every`` steps and whenever any operation is due, so that nothing non-finite is ever
   recorded or written; a failed check writes the last good state as an HDF5 checkpoint
   (``last_good_state.h5``) and raises :class:`SimulationDiverged` naming the checks, the step and
   the values;
3. every due operation in the order given: the :class:`Recorder` (observables into the in-memory
   :class:`Trajectory`), writers (:class:`FileOutput`: H5MD + VTK; :class:`FinalSnapshot`;
   :class:`Checkpoint`: the whole state, :mod:`validation.running.checkpoint`), progress.

``run(..., restart=CHECKPOINT)`` continues a run from a checkpoint (the same trajectory, bitwise on
the CPU; ``lbib run --restart``).

:func:`run` returns the :class:`Trajectory`; :func:`run_scene` is ``run`` with the scene's own
outputs attached (``<dir>/run.h5``, ``<dir>/vtk/series.pvd``, ``<dir>/trajectory.png``), which is what
``lbib run`` does. Campaigns, studies and figures use these two functions only.
"""
from __future__ import annotations

import copy
import errno
import json
import os
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from tqdm import tqdm

from .figures import plot_trajectory
from .io import H5MDWriter, PVDCollection, XDMFWriter, wrap_into_box, write_membrane_vtp, write_ring_vtp, write_vti
from .io.written import remove_written, snapshot
from .devices import resolve_device
from .checkpoint import Checkpoint as StoredCheckpoint, read_checkpoint, restart_mismatch
from .memory import MemoryReport, RanOutOfMemory, available_memory, is_out_of_memory
from .scene import Scene
from .solvers import assemble, estimate_memory, solver_kind


class SimulationDiverged(RuntimeError):
    """A run produced non-finite or invalid values. ``step`` (int), ``cause`` (str: every failed
    watchdog check with its values), ``saved`` (path of the last good state, an HDF5 checkpoint that
    ``lbib run --restart`` accepts, or None) are attributes."""

    def __init__(self, step: int, cause: str, saved: Path | None):
        self.step, self.cause, self.saved = step, cause, saved
        super().__init__(f"run diverged at step {step}: {cause}; last good state saved to {saved}")


class OutputFolderError(OSError):
    """An output folder that cannot be created or written (:func:`check_output_folder`): ``path``
    and ``reason`` are attributes; ``str()`` is one line naming both."""

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = Path(path), reason
        super().__init__(f"output folder {self.path}: {reason}")


def check_output_folder(path: str | Path) -> Path:
    """Create ``path`` (with its parents) and write and delete a probe file in it, before anything
    runs; returns it as a Path. Raises :class:`OutputFolderError` naming the folder and the reason
    ("cannot be created: /x/afile is a file", "not writable: Read-only file system", ...)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputFolderError(path, "cannot be created: a file of that name is in the way") from None
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno == errno.ENOTDIR:
            blocker = next((p for p in [path, *path.parents] if p.exists() and not p.is_dir()), None)
            if blocker is not None:
                reason = f"{blocker} is a file, not a folder"
        raise OutputFolderError(path, f"cannot be created: {reason}") from None
    probe = path / f".lbib-write-probe-{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, b"probe\n")
        finally:
            os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        try:
            probe.unlink()
        except OSError:
            pass
        raise OutputFolderError(path, f"not writable: {exc.strerror or exc}") from None
    return path


# --------------------------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """The observables of one run, in memory, on the recording cadence (M records).

    Attributes (scene units: lattice units for the LBM, the scene's for the bead model; paper frame):
        scene: the resolved scene (dict, :meth:`Scene.resolved`).
        device: the device it ran on.  effects: the active effects.  units: the unit table.
        step: ``(M,)`` int64.  time: ``(M,)`` float64 [time].
        center_of_mass: ``(M, 3)`` float64 [length] (x_c, y_c, z_c).
        taylor_deformation: ``(M,)`` D = (L - B)/(L + B) of the shape in the flow plane.
        taylor_deformation_vertices: ``(M,)`` D of the vertex gyration (capsules: biased low).
        inclination_angle: ``(M,)`` [rad], major axis to +y, positive towards +x.
        volume_ratio: ``(M,)`` V/V0 (NaN for rings).
        wall_seconds: wall time of the stepping loop [s].
        particles: a scene of several particles: one :class:`Trajectory` per particle, by its part
            name ("particle_0", ...; its observables ``<name>/<observable>``), whose arrays are that
            particle's; the arrays above are then NaN. Empty for one particle.
    """

    scene: dict
    device: str
    effects: list
    units: dict
    step: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    center_of_mass: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    taylor_deformation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    taylor_deformation_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0))
    inclination_angle: np.ndarray = field(default_factory=lambda: np.zeros(0))
    volume_ratio: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_seconds: float = 0.0
    particles: dict = field(default_factory=dict)

    _FIELDS = ("step", "time", "center_of_mass", "taylor_deformation", "taylor_deformation_vertices",
               "inclination_angle", "volume_ratio")

    def append(self, step: int, time: float, obs: dict) -> None:
        """Append one record from an observables dict (name -> (value, unit) or value).

        The arrays of :attr:`_FIELDS` are views of buffers that double when full, so that M records
        cost O(M) copies rather than the O(M^2) of growing each array by one; an array replaced from
        outside (a view of no buffer) is taken over into new buffers first."""
        def val(name):
            v = obs.get(name, np.nan)
            return v[0] if isinstance(v, tuple) else v

        n = len(self.step)
        bufs = self.__dict__.get("_bufs")
        if bufs is None or bufs["step"].shape[0] <= n or \
                any(getattr(self, k).base is not bufs[k] for k in self._FIELDS if len(getattr(self, k))):
            cap = max(16, 2 * (n + 1))
            bufs = {}
            for k in self._FIELDS:
                cur = getattr(self, k)
                b = np.empty((cap,) + cur.shape[1:], dtype=cur.dtype)
                b[:n] = cur
                bufs[k] = b
            self.__dict__["_bufs"] = bufs
        bufs["step"][n] = np.int64(step)
        bufs["time"][n] = float(time)
        bufs["center_of_mass"][n] = np.broadcast_to(np.asarray(val("center_of_mass"), dtype=np.float64), (3,))
        for name in self._FIELDS[3:]:
            bufs[name][n] = float(val(name))
        for k in self._FIELDS:
            setattr(self, k, bufs[k][:n + 1])
        parts: dict = {}
        for name, value in obs.items():
            head, sep, rest = name.partition("/")
            if sep and head != "fluid":
                parts.setdefault(head, {})[rest] = value
        for head, sub in parts.items():
            if head not in self.particles:
                self.particles[head] = Trajectory(self.scene, self.device, self.effects, self.units)
            self.particles[head].append(step, time, sub)

    def __getstate__(self) -> dict:
        # the arrays travel as themselves; their growth buffers stay behind
        state = dict(self.__dict__)
        state.pop("_bufs", None)
        return state

    # --- dimensionless views ------------------------------------------------------------------------
    @property
    def x_over_d(self) -> np.ndarray:
        """``(M,)`` x_c / d (d the half-width of the scene's channel or flow length scale)."""
        return self.center_of_mass[:, 0] / float(self.scene["domain"]["d"])

    @property
    def flow_time_scale(self) -> float | None:
        """The flow's time unit: d / |u0| (Poiseuille), 1 / |gammadot| (shear), None without flow."""
        fl = self.scene["flow"]
        if fl["kind"] == "poiseuille" and fl["u0"]:
            return float(self.scene["domain"]["d"]) / abs(float(fl["u0"]))
        if fl["kind"] == "shear" and fl["gammadot"]:
            return 1.0 / abs(float(fl["gammadot"]))
        return None

    @property
    def t_dimensionless(self) -> np.ndarray | None:
        """``(M,)`` t u0 / d (Poiseuille) or t gammadot (shear); None without an imposed flow."""
        ts = self.flow_time_scale
        return None if ts is None else self.time / ts

    def as_dict(self) -> dict:
        """The arrays by name (for writers and tables)."""
        return {name: getattr(self, name) for name in self._FIELDS}

    @classmethod
    def from_h5md(cls, path: str | Path) -> "Trajectory":
        """The trajectory a run wrote to its H5MD file (``run.h5``): the scene that ran
        (``/parameters/scene``), its device and effects, and the observables of :attr:`_FIELDS`
        (``/observables/<name>/{step,time,value}``; one absent, e.g. the volume of a ring, is NaN).
        ``wall_seconds`` is not stored there and is NaN. Raises ValueError naming the file when it
        holds no scene or no centre of mass."""
        with h5py.File(path, "r") as f:
            if "parameters/scene" not in f or "observables/center_of_mass" not in f:
                raise ValueError(f"{path}: no /parameters/scene or /observables/center_of_mass: not a run's H5MD file")
            raw = f["parameters/scene"][()]
            scene = json.loads(raw.decode() if isinstance(raw, bytes) else raw)
            effects = [e.decode() if isinstance(e, bytes) else str(e) for e in f["parameters/effects"][()]] \
                if "parameters/effects" in f else []
            com = f["observables/center_of_mass"]
            traj = cls(scene=scene, device=str(scene.get("device", "")), effects=effects, units={},
                       step=np.asarray(com["step"][()], dtype=np.int64), time=np.asarray(com["time"][()], dtype=np.float64),
                       center_of_mass=np.asarray(com["value"][()], dtype=np.float64).reshape(-1, 3),
                       wall_seconds=float("nan"))
            for name in cls._FIELDS[3:]:
                key = f"observables/{name}/value"
                val = np.asarray(f[key][()], dtype=np.float64).reshape(-1) if key in f else np.full(len(traj.step), np.nan)
                setattr(traj, name, val)
        return traj


# --------------------------------------------------------------------------------------------------
class Operation:
    """Something that runs between steps. Subclasses set ``period`` (steps; None: only at the first
    and last step) and implement ``__call__(sim, ctx)``; ``attach``/``close``/``abort`` are
    optional. ``ctx`` is the :class:`RunContext`."""

    period: int | None = None
    at_start: bool = True
    at_end: bool = True

    def next_event(self, step: int) -> int | None:
        """The next step after ``step`` at which this operation wants to run (None: none)."""
        if not self.period:
            return None
        return (step // self.period + 1) * self.period

    def due(self, step: int, last: int) -> bool:
        if step == 0:
            return self.at_start
        if step == last:
            return self.at_end
        return bool(self.period) and step % self.period == 0

    def reads_frame(self, sim, step: int, last: int) -> bool:
        """Whether this operation, due at ``step``, reads only what a frame holds
        (:class:`validation.running.sims.frame.FrameView`: step, time, positions, observables and
        what does not change with the step), so that the run may queue the next steps before it
        runs. Default False: it reads the live state (the whole state, fields, point data)."""
        return False

    def attach(self, sim, ctx) -> None:
        pass

    def __call__(self, sim, ctx) -> None:
        raise NotImplementedError

    def close(self, sim, ctx) -> None:
        pass

    def abort(self, sim, ctx, diverged: bool) -> None:
        pass


@dataclass
class RunContext:
    """What operations share: the scene, the trajectory, the total number of steps, the output
    directory (or None) and the wall-clock start of the loop."""

    scene: Scene
    trajectory: Trajectory
    steps: int
    out_dir: Path | None
    t0: float = 0.0
    _obs: tuple = (None, None)

    def observables(self, sim) -> dict:
        """``sim.observables()`` of the current step, computed once however many operations ask."""
        if self._obs[0] != sim.step:
            self._obs = (sim.step, sim.observables())
        return self._obs[1]


class Recorder(Operation):
    """Appends the simulation's observables to the trajectory every ``period`` steps (and at the
    first and last step)."""

    def __init__(self, period: int):
        self.period = int(period)

    def reads_frame(self, sim, step, last):
        return True

    def __call__(self, sim, ctx) -> None:
        ctx.trajectory.append(sim.step, sim.time, ctx.observables(sim))


class Checker(Operation):
    """The watchdog every ``period`` steps, and before any other operation runs: ``sim.check()``
    (device reductions and one small copy). On failure it writes the last good state as the HDF5
    checkpoint ``last_good_state.h5`` (into ``ctx.out_dir``, when there is one) and raises
    :class:`SimulationDiverged`; otherwise it keeps a device copy of the state as the last good one."""

    def __init__(self, period: int):
        self.period = int(period)

    def __call__(self, sim, ctx) -> None:
        ok, cause = sim.check()
        if not ok:
            saved = None
            if ctx.out_dir is not None:
                ctx.out_dir.mkdir(parents=True, exist_ok=True)
                saved = sim.save_last_good(ctx.out_dir / "last_good_state.h5")
            raise SimulationDiverged(sim.step, cause, saved)
        sim.mark_good()


class Checkpoint(Operation):
    """The whole state as an HDF5 checkpoint (:mod:`validation.running.checkpoint`) at ``path`` every
    ``every`` steps and at the end, replacing the previous one atomically (temporary file, then
    ``os.replace``). Runs after the check, so a checkpoint always holds a state that passed it."""

    at_start = False

    def __init__(self, path: Path, every: int):
        self.path = Path(path)
        self.period = int(every)

    def __call__(self, sim, ctx) -> None:
        sim.save_checkpoint(self.path)


def vtk_positions(sim) -> np.ndarray:
    """The particles' positions as the VTK files show them: along periodic axes (the LBM box) each
    whole particle shifted by whole box lengths so that its centroid lies in the box, where the
    ``.vti`` fluid is (:func:`validation.running.io.vtk.wrap_into_box`); unchanged without periodic axes
    (the bead model). HDF5 keeps :meth:`positions` (unwrapped)."""
    pos = sim.positions()
    edges, boundary = sim.box()
    if "periodic" not in boundary:
        return pos
    parts = sim.particle_parts()
    if len(parts) == 1:
        return wrap_into_box(pos, sim.box_lower(), edges, boundary)
    return np.concatenate([wrap_into_box(pos[p.vertices], sim.box_lower(), edges, boundary) for p in parts])


def _part_data(part, pos: np.ndarray, point_data: dict) -> tuple[np.ndarray, dict]:
    """The rows of ``pos`` and of every ``point_data`` array that belong to ``part``."""
    return pos[part.vertices], {k: v[part.vertices] for k, v in point_data.items()}


def _write_particles_vtk(sim, directory: Path, pos=None, point_data=None) -> list[Path]:
    """Each particle's ``.vtp`` (``<part name>_<step>.vtp``: ``particle_<step>.vtp`` for the one
    particle) in ``directory``: ``pos`` and ``point_data`` as given (one copy shared with the XDMF
    series), else :func:`vtk_positions` and :meth:`Simulation.point_data`. Returns the paths in the
    order of :meth:`Simulation.particle_parts`."""
    pos = vtk_positions(sim) if pos is None else pos
    point_data = sim.point_data() if point_data is None else point_data
    out = []
    for part in sim.particle_parts():
        x, data = _part_data(part, pos, point_data)
        path = directory / f"{part.name}_{sim.step:08d}.vtp"
        if part.cells.shape[1] == 3:
            out.append(write_membrane_vtp(path, x, part.cells, data))
        else:
            out.append(write_ring_vtp(path, x, data))
    return out


def _fluid_part(sim) -> int:
    """The ``.pvd`` part number of the fluid: after the particles' (0, 1, ...), and 1 at least."""
    return max(1, len(sim.particle_parts()))


def _part_file(name: str, part: str) -> str:
    """The file of ``part`` for a file ``name`` of the one particle: "particle.xdmf" ->
    "particle_0.xdmf" (unchanged for the one particle, whose part is "particle")."""
    stem = "particle"
    return part + name[len(stem):] if name.startswith(stem) else f"{part}_{name}"


class FileOutput(Operation):
    """The scene's outputs: H5MD (``run.h5``: particle positions and every observable every
    ``every`` steps; fluid fields every ``fields_every`` and at the end), VTK (``vtk/``:
    ``particle_<step>.vtp``, ``fluid_<step>.vti``, ``series.pvd`` on one time axis) and XDMF
    (``xdmf``, default ``particle.xdmf`` + ``.h5``: the particle's mesh with its displacement,
    velocity and force every ``every`` steps, :class:`validation.running.io.XDMFWriter`).

    A scene of several particles writes each under its own name (``particle_0``, ...): the H5MD
    groups ``/particles/<name>``, ``/connectivity/<name>_triangles`` (or ``_bonds``) and
    ``/observables/<name>/<observable>``, one ``<name>_<step>.vtp`` per particle (a part each of
    ``series.pvd``) and ``<name>.xdmf``.

    ``/parameters/scene`` is the resolved scene as it ran: ``output.directory`` the directory
    written to (absolute), ``run.steps`` the step the run stops at, ``device`` the device;
    ``parameters`` adds ``/parameters/<name>`` JSON entries (a campaign run's overrides). The VTK
    and XDMF files show a particle in a periodic box wrapped into it (:func:`vtk_positions`), the
    HDF5 trajectory's positions are unwrapped."""

    def __init__(self, out_dir: Path, formats, every: int, fields_every: int | None, name: str = "run.h5",
                 parameters: dict | None = None, xdmf: str = "particle.xdmf"):
        self.out = Path(out_dir)
        self.name = name
        self.xdmf_name = xdmf
        self.xdmf = []  # (part, XDMFWriter) of each particle
        self.parameters = dict(parameters or {})
        self.formats = set(formats)
        self.period = int(every)
        self.fields_every = fields_every
        self.h5 = None
        self.pvd = None

    def next_event(self, step):
        nxt = [super().next_event(step)]
        if self.fields_every:
            nxt.append((step // self.fields_every + 1) * self.fields_every)
        return min(nxt)

    def due(self, step, last):
        return super().due(step, last) or bool(self.fields_every and step % self.fields_every == 0)

    def attach(self, sim, ctx):
        self.out.mkdir(parents=True, exist_ok=True)
        if "hdf5" in self.formats:
            self.h5 = H5MDWriter(self.out / self.name, scene=self.scene_as_run(ctx),
                                 effects=ctx.trajectory.effects, units=sim.units, parameters=self.parameters)
            if sim.has_particle:
                edges, boundary = sim.box()
                for part in sim.particle_parts():
                    self.h5.set_box(part.name, edges, boundary)
                    kind = "triangles" if part.cells.shape[1] == 3 else "bonds"
                    self.h5.set_connectivity(f"{part.name}_{kind}", part.cells, f"/particles/{part.name}")
        if "vtk" in self.formats:
            self.pvd = PVDCollection(self.out / "vtk" / "series.pvd")
        if "xdmf" in self.formats and sim.has_particle:
            self.xdmf = [(part, XDMFWriter(self.out / _part_file(self.xdmf_name, part.name), part.cells))
                         for part in sim.particle_parts()]

    def scene_as_run(self, ctx) -> dict:
        """The resolved scene with what this run really did: its output directory (absolute), the
        step it stops at and its device."""
        scene = copy.deepcopy(ctx.trajectory.scene) | {"device": ctx.trajectory.device}
        scene.setdefault("output", {})["directory"] = str(self.out.absolute())
        scene.setdefault("run", {})["steps"] = int(ctx.steps)
        return scene

    def _with_fields(self, sim, step: int, last: int) -> bool:
        return sim.has_fields and (step == last or bool(self.fields_every and step % self.fields_every == 0)
                                   or (step == 0 and self.fields_every is not None))

    def reads_frame(self, sim, step, last):
        # HDF5 positions and observables only: VTK and XDMF read point data, fields the lattice
        return self.pvd is None and not self.xdmf and not self._with_fields(sim, step, last)

    def __call__(self, sim, ctx):
        step, last = sim.step, ctx.steps
        with_fields = self._with_fields(sim, step, last)
        if self.h5 is not None:
            if sim.has_particle:
                pos = sim.positions()
                for part in sim.particle_parts():
                    self.h5.append_particles(part.name, step, sim.time, pos[part.vertices], clock="records")
            for name, (value, unit) in ctx.observables(sim).items():
                self.h5.append_observable(name, step, sim.time, value, unit, clock="records")
        if (self.pvd is not None or self.xdmf) and sim.has_particle:
            pos, pdata = vtk_positions(sim), sim.point_data()
            if self.pvd is not None:
                for k, path in enumerate(_write_particles_vtk(sim, self.out / "vtk", pos, pdata)):
                    self.pvd.add(sim.time, path, part=k)
            for part, writer in self.xdmf:
                writer.append(sim.time, *_part_data(part, pos, pdata))
        if with_fields:
            fl = sim.fields()
            if self.pvd is not None:
                path = write_vti(self.out / "vtk" / f"fluid_{step:08d}.vti", fl["arrays"], fl["origin"], fl["spacing"])
                self.pvd.add(sim.time, path, part=_fluid_part(sim))
            if self.h5 is not None:
                for name, arr in fl["arrays"].items():
                    self.h5.append_observable(f"fluid/{name}", step, sim.time, arr, fl["units"].get(name, ""),
                                              clock="fields")

    def close(self, sim, ctx):
        self.h5_path = self.h5.close() if self.h5 is not None else None
        self.xdmf_paths = [writer.close() for _, writer in self.xdmf]
        self.xdmf_path = self.xdmf_paths[0] if self.xdmf_paths else None

    def abort(self, sim, ctx, diverged):
        for w in [self.h5] + [writer for _, writer in self.xdmf]:
            if w is not None:
                if diverged:
                    w.close()  # keep the trajectory up to the last good output, under its final name
                else:
                    w.abort()


class FinalSnapshot(Operation):
    """VTK of the last state only (membrane, and the fluid for the LBM) into ``<out_dir>/vtk/`` with
    a ``series.pvd``: what a campaign run keeps for ParaView without a file per output step."""

    period = None
    at_start = False

    def __init__(self, out_dir: Path):
        self.out = Path(out_dir)

    def __call__(self, sim, ctx):
        pvd = PVDCollection(self.out / "vtk" / "series.pvd")
        if sim.has_particle:
            for k, path in enumerate(_write_particles_vtk(sim, self.out / "vtk")):
                pvd.add(sim.time, path, part=k)
        if sim.has_fields:
            fl = sim.fields()
            pvd.add(sim.time, write_vti(self.out / "vtk" / f"fluid_{sim.step:08d}.vti", fl["arrays"],
                                        fl["origin"], fl["spacing"]), part=_fluid_part(sim))


class Progress(Operation):
    """A tqdm progress bar over steps (updated about 200 times per run) that, once the first
    stretch after start-up (compilation, graph capture) is timed, prints the estimated wall time
    of the whole run (remaining steps x measured time per step). The bar is drawn only on a
    terminal: to a pipe or a file (a log) only the estimate line is written, once."""

    at_start = False

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label, self.enabled = label, enabled
        self.stream = stream or sys.stderr
        self.bar = None
        self._marks = []

    def attach(self, sim, ctx):
        self.period = max(1, ctx.steps // 200)
        if self.enabled and _isatty(self.stream):
            self.bar = tqdm(total=ctx.steps, desc=self.label, unit="step", dynamic_ncols=True, file=self.stream)

    def reads_frame(self, sim, step, last):
        return True

    def __call__(self, sim, ctx):
        now = _time.perf_counter()
        self._marks.append((sim.step, now))
        if len(self._marks) == 2 and ctx.steps - sim.step > 0:
            (s0, t0), (s1, t1) = self._marks
            per_step = (t1 - t0) / max(1, s1 - s0)
            est = (now - ctx.t0) + per_step * (ctx.steps - sim.step)
            msg = (f"{self.label}: {per_step * 1e3:.3g} ms/step on {ctx.trajectory.device}; "
                   f"estimated wall time {est:.0f} s for {ctx.steps} steps")
            if self.bar is not None:
                self.bar.write(msg)
            else:
                print(msg, file=self.stream)
        if self.bar is not None:
            self.bar.n = sim.step
            self.bar.refresh()

    def close(self, sim, ctx):
        if self.bar is not None:
            self.bar.close()

    def abort(self, sim, ctx, diverged):
        self.close(sim, ctx)


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


# --------------------------------------------------------------------------------------------------
def gpu_sized_warning(scene: Scene, device: str, steps: int) -> str | None:
    """A warning when a scene of GPU size (its solver kind's work over ``cpu_sized_limit``,
    :data:`validation.running.solvers.SOLVERS`) is about to run on the CPU, else None."""
    if not device.startswith("cpu"):
        return None
    kind = solver_kind(scene)
    work, what = kind.cpu_work(scene, steps)
    if work > kind.cpu_sized_limit:
        return (f"warning: scene {scene.meta.name!r} is GPU-sized ({work:.2g} {what}) and runs on the CPU; "
                f"expect a long run (use a CUDA device, or fewer steps/a smaller domain)")
    return None


def memory_report(scene: Scene, device: str | None = None, steps: int | None = None) -> MemoryReport:
    """The scene's memory estimate (:func:`validation.running.solvers.estimate_memory`) on the device it runs
    on here (``device``, default the scene's; "auto" resolved as :func:`resolve_device` does) and
    what that device has free; ``available`` is None for a CUDA device this machine does not have."""
    name = device or scene.device
    try:
        dev = resolve_device(name)
    except ValueError:  # not on this machine: the estimate alone
        dev = "cuda:0" if name in ("auto", "cuda") else name
        return MemoryReport(estimate_memory(scene, dev, steps), None)
    return MemoryReport(estimate_memory(scene, dev, steps), available_memory(dev))


def restart_scene(scene: Scene | None, restart) -> tuple[Scene, object]:
    """The scene and the :class:`validation.running.checkpoint.Checkpoint` of a restart: ``scene`` None takes
    the checkpoint's; a given scene may differ from it only in ``meta``, ``run``, ``output`` and
    ``device`` (ValueError naming the sections otherwise)."""
    ck = restart if isinstance(restart, StoredCheckpoint) else read_checkpoint(restart)
    if scene is None:
        return ck.scene, ck
    bad = restart_mismatch(ck.scene, scene)
    if bad:
        raise ValueError(f"restart from {ck.path}: the scene differs from the checkpoint's in {bad} "
                         "(only meta, run, output and device may change)")
    return scene, ck


def run(scene: Scene | None, device: str | None = None, steps: int | None = None, operations=(),
        out_dir: str | Path | None = None, record_every: int | None = None,
        progress: bool = False, restart: str | Path | None = None, ahead: bool | None = None) -> Trajectory:
    """Run ``scene`` and return its :class:`Trajectory`.

    Parameters
    ----------
    scene : validated scene (None with ``restart``: the checkpoint's); device : overrides
    ``scene.device`` ("auto", "cpu", "cuda:0"); steps : overrides ``scene.run.steps`` (the step to
    stop at, counted from the start of the original run); operations : extra :class:`Operation`
    objects, run in the given order after the recorder; out_dir : where a failed check saves its
    last good state (None: nowhere); record_every : recording cadence of the trajectory (default
    ``scene.output.every``); progress : a progress bar with the wall-time estimate; restart : an
    HDF5 checkpoint (:class:`Checkpoint`, ``last_good_state.h5``) to continue from: the state, step
    and time are restored and the run goes on to ``steps`` (the trajectory then starts there);
    ahead : at an event step whose operations read only a frame (:meth:`Operation.reads_frame`),
    take the simulation's frame (``capture_frame``, :mod:`validation.running.sims.frame`) and queue
    the steps to the next event before the checks and records of this one, so that on a GPU the
    device steps while the host records. The same trajectory, divergence step and last good state
    either way (bitwise on the CPU); the frame holds a second copy of the state. Default (None): on
    CUDA, for a simulation that has ``capture_frame`` (the LBM).

    Raises :class:`SimulationDiverged` (with the last good state saved when ``out_dir`` is given),
    :class:`validation.running.scene.SceneError` for parameters refused at assembly (before any step) and
    ValueError for a checkpoint that does not fit the scene.
    """
    ck = None
    if restart is not None:
        scene, ck = restart_scene(scene, restart)
    dev = resolve_device(device or scene.device)
    n_steps = int(steps or scene.run.steps)
    sim = assemble(scene, dev)  # refuses bad parameters before any step or file
    if ahead is None:
        ahead = dev.startswith("cuda")
    ahead = bool(ahead) and hasattr(sim, "capture_frame")
    if ck is not None:
        sim.load_state(ck.arrays, ck.step, ck.time)
    traj = Trajectory(scene=scene.resolved() | {"device": dev}, device=dev, effects=scene.effects(),
                      units=dict(sim.units))
    warn = gpu_sized_warning(scene, dev, n_steps)
    if warn:
        print(warn, file=sys.stderr)
    ctx = RunContext(scene, traj, n_steps, Path(out_dir) if out_dir is not None else None)
    checker = Checker(scene.check_every())
    ops = [Recorder(record_every or scene.output.every)] + list(operations)
    if progress:
        ops.append(Progress(scene.meta.name))
    attached = []
    try:
        for op in ops:
            op.attach(sim, ctx)
            attached.append(op)
        ctx.t0 = _time.perf_counter()
        checker(sim, ctx)
        for op in ops:
            if op.due(0, n_steps):
                op(sim, ctx)

        def next_target(step: int) -> int:
            events = [e for e in (op.next_event(step) for op in [checker] + ops) if e is not None]
            return min(min(events, default=n_steps), n_steps)

        step = sim.step
        while step < n_steps:
            step = next_target(step)
            if sim.step < step:  # (the steps may be queued already: below)
                sim.advance(step - sim.step)
            due = [op for op in ops if op.due(step, n_steps)]
            if not (due or checker.due(step, n_steps)):
                continue
            view = sim
            if ahead and step < n_steps and all(op.reads_frame(sim, step, n_steps) for op in due):
                # the operations read this step's frame while the device takes the steps to the next event
                view = sim.capture_frame()
                sim.advance(next_target(step) - step)
            checker(view, ctx)  # before any output: nothing non-finite is ever written
            for op in due:
                op(view, ctx)
    except SimulationDiverged:
        for op in attached:
            op.abort(sim, ctx, diverged=True)
        raise
    except BaseException:
        for op in attached:
            op.abort(sim, ctx, diverged=False)
        raise
    traj.wall_seconds = _time.perf_counter() - ctx.t0
    for op in ops:
        op.close(sim, ctx)
    return traj


@dataclass
class RunResult:
    """What :func:`run_scene` produced: output paths (H5MD file, ParaView collection, trajectory
    figure), the number of steps, wall time [s], the effects, the last observables (of several
    particles: ``<part name>/<observable>``), the :class:`Trajectory` and the XDMF series
    (``output.formats`` with "xdmf"; of several particles the first's, the others beside it)."""

    directory: Path
    h5: Path | None
    pvd: Path | None
    figure: Path | None
    steps: int
    wall_seconds: float
    effects: list[str]
    observables: dict = field(default_factory=dict)
    trajectory: Trajectory | None = None
    xdmf: Path | None = None


def run_scene(scene: Scene | None, out_dir: str | Path | None = None, device: str | None = None,
              steps: int | None = None, progress: bool = True, restart: str | Path | None = None,
              try_anyway: bool = False) -> RunResult:
    """:func:`run` with the scene's outputs attached (``lbib run``): ``run.h5`` (H5MD), ``vtk/``
    (``series.pvd``), ``trajectory.png``, ``checkpoint.h5`` (with ``output.checkpoint_every``), in
    ``out_dir`` (default ``scene.output_directory()``). A diverging run keeps its HDF5 up to the last
    good output and ``last_good_state.h5`` (a checkpoint). With ``restart`` (a checkpoint; ``scene``
    None takes its scene) the run continues from it and writes its H5MD to ``run_from_<step>.h5``
    (``run.h5`` of the first part is kept). An output directory that cannot be created or written
    raises :class:`OutputFolderError` before anything is assembled.

    Memory: before anything is allocated or written, a scene whose estimated peak
    (:func:`memory_report`) exceeds the free memory of its device is refused with
    :class:`validation.running.memory.MemoryLimitError` (the numbers, the biggest items, what to change),
    unless ``try_anyway``. A run that runs out of memory all the same (MemoryError, Warp's
    "Failed to allocate") has what it wrote removed from the output directory and raises
    :class:`validation.running.memory.RanOutOfMemory`."""
    name, xdmf, ck = "run.h5", "particle.xdmf", None
    if restart is not None:
        scene, ck = restart_scene(scene, restart)
        name, xdmf = f"run_from_{ck.step:08d}.h5", f"particle_from_{ck.step:08d}.xdmf"
    report = memory_report(scene, device, steps)
    if not try_anyway:
        report.check()
    out = Path(out_dir or scene.output_directory())
    created = not out.exists()
    check_output_folder(out)  # before any step: one clear error, not a writer's deep in the run
    before = snapshot(out)
    files = FileOutput(out, scene.output.formats, scene.output.every, scene.output.fields_every, name=name,
                       xdmf=xdmf)
    ops = [files]
    if scene.output.checkpoint_every:
        ops.append(Checkpoint(out / "checkpoint.h5", scene.output.checkpoint_every))
    try:
        traj = run(scene, device=device, steps=steps, operations=ops, out_dir=out, progress=progress,
                   restart=ck if restart is not None else None)
    except BaseException as exc:
        oom = is_out_of_memory(exc)
        if oom:  # no partial output: what this run wrote goes (never the checkpoint it restarts from)
            remove_written(out, before, keep=[ck.path] if ck is not None and ck.path else [])
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # refused before anything was written: leave no empty folder behind
        if oom:
            raise RanOutOfMemory(exc, report, out) from exc
        raise
    h5_path = getattr(files, "h5_path", None)
    figure = None
    if h5_path is not None and files.h5 is not None and traj.center_of_mass.shape[0] and \
            scene.particle_entries():
        figure = plot_trajectory(h5_path, out / "trajectory.png")
    last = {}
    for prefix, t in ([("", traj)] if not traj.particles else [(f"{k}/", v) for k, v in traj.particles.items()]):
        if len(t.step):
            last |= {f"{prefix}center_of_mass": t.center_of_mass[-1],
                     f"{prefix}taylor_deformation": float(t.taylor_deformation[-1]),
                     f"{prefix}inclination_angle": float(t.inclination_angle[-1]),
                     f"{prefix}volume_ratio": float(t.volume_ratio[-1])}
    return RunResult(out, h5_path, files.pvd.path if files.pvd else None, figure, int(traj.step[-1]) if len(traj.step) else 0,
                     traj.wall_seconds, traj.effects, last, traj, getattr(files, "xdmf_path", None))
