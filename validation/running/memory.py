"""The memory a scene will allocate, estimated from the scene alone before anything is allocated,
and the memory this machine has for it.

:func:`validation.running.solvers.estimate_memory` follows the allocation code item by item (bytes,
exact where the code is):

- LBM (:mod:`lbib.fluid`): two population buffers (ping-pong) of 19 x nodes in the storage format
  (float16: 2 B, float32: 4 B, float64: 8 B per population); the force field (nodes x 3 in the
  arithmetic dtype, one array shared by both states, only with a particle); rho and u (nodes x 4,
  one set shared by both states, allocated at the first field output); the watchdog's last good
  state (a device copy of the populations and the force field, taken at the first check); the
  transient host and device arrays of the equilibrium initialisation.
- IBM (:mod:`lbib.coupled`, :mod:`lbib.ibm.fused`): the particle's box (force and velocity, and the
  interior marker's flags), the vertex buffers of both states and of the fused step.
- The particle (:mod:`bead_model.particles`): mesh, force terms, the watchdog's triangle data;
  several particles (``[[particles]]``): each one's, and the repulsion's vertex ranges.
- The bead model (:mod:`bead_model.solver`): positions of both states, forces, the integrator's
  velocity buffers, the mobility's wall arrays; the preflight's Lanczos basis of the mobility check
  (3N x min(80, 3N) float64, on the CPU).
- Outputs (:mod:`validation.running.runner`): on CUDA the fluid fields copied to the host at every field
  output (on the CPU they are views); the VTK volume writer's copies (every field reordered for
  VTK, one vector field converted once more); the H5MD writer's copy and stack of a field; the
  H5MD record buffers (up to ``H5MDWriter.BUFFER_BYTES`` per element); the in-memory trajectory;
  on CUDA the host copy of the state written to a checkpoint.

The items live at different moments of a run; the peak is the largest sum over a moment
(:data:`MOMENTS`). Each solver kind's items are its hook in the solver registry
(:func:`lbm_items`, :func:`bead_items`); :func:`run_items` are every run's. On the CPU device and
host are the same memory (one sum); on CUDA the device and the host peaks are compared with the
free memory of each. Not counted: the interpreter, the
libraries and their kernels (a few hundred MB), files on disk.

:func:`available_memory` reads what the device has free: CUDA ``free_memory`` (Warp); the host's
``MemAvailable`` (/proc/meminfo; ``os.sysconf`` elsewhere), lowered by an address-space limit
(``RLIMIT_AS`` minus the address space in use) and a cgroup memory limit where one is set.
:meth:`MemoryReport.check` refuses a scene whose estimate exceeds it (:class:`MemoryLimitError`),
naming the numbers, the biggest items and what to change; :class:`RanOutOfMemory` is the error of a
run that ran out all the same.
"""
from __future__ import annotations

import math
import os
import resource
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import warp as wp

from bead_model.mobility import MOBILITIES
from bead_model.particles.watchdog import PARTICLE_COLUMNS
from bead_model.watch import WATCH_SLOTS
from lbib.box import BBOX_SIZE, BOXINFO_SIZE, bbox_slots, box_size, default_extent
from lbib.fluid import PRECISIONS
from lbib.lattice import Q
from lbib.storage import BYTES_PER_POPULATION, get_storage
from lbib.watchdog import FLUID_COLUMNS


from .io.h5md import H5MDWriter
from .scene import Scene
from .sims.observables import observables_of

WHEN = {
    "always": "held from assembly to the end",
    "running": "held from the first step (check, output) to the end",
    "assembly": "while the solver is assembled",
    "output": "while an output is written",
    "vtk": "while a VTK volume is written",
    "hdf5": "while a field is written to HDF5",
    "checkpoint": "while a checkpoint is written",
}
"""When an item is allocated (the ``when`` of a :class:`MemoryItem`)."""

MOMENTS = {
    "assembly": ("always", "assembly"),
    "stepping": ("always", "running"),
    "VTK output": ("always", "running", "output", "vtk"),
    "HDF5 output": ("always", "running", "output", "hdf5"),
    "checkpoint": ("always", "running", "checkpoint"),
}
"""The moments of a run and the items alive at each; the peak is the largest moment."""

SAMPLE_OVERHEAD = 128
"""Bytes a buffered H5MD sample costs besides its data (the numpy object, its step and time, the
list slots)."""

TRAJECTORY_BYTES = 72
"""Bytes per record of the in-memory :class:`validation.running.runner.Trajectory`: step (int64), time,
3 centre-of-mass components and 4 scalars (float64)."""

LANCZOS_ITERATIONS = 80
"""Iterations of the bead preflight's Lanczos check (:func:`bead_model.stability.smallest_mobility_eigenvalue`)."""

_VEC3D, _VEC4D, _VEC3I, _VEC4I, _VEC2I, _I32, _F64 = 24, 32, 12, 16, 8, 4, 8


@dataclass(frozen=True)
class MemoryItem:
    """One allocation of a run: ``name``; ``nbytes`` [bytes]; ``where`` "device" or "host" (the
    same memory on the CPU); ``when`` a key of :data:`WHEN`; ``detail`` how it is counted; ``fix``
    what in the scene makes it smaller (empty: nothing)."""

    name: str
    nbytes: int
    where: str
    when: str
    detail: str = ""
    fix: str = ""

    def as_dict(self) -> dict:
        return {"name": self.name, "bytes": int(self.nbytes), "where": self.where, "when": self.when,
                "detail": self.detail}


def human(nbytes: float) -> str:
    """``nbytes`` in binary units, three significant digits: "512 B", "18.8 GiB", "1.11 TiB"."""
    n, units = float(nbytes), ["B", "KiB", "MiB", "GiB", "TiB", "PiB"]
    while abs(n) >= 1024.0 and len(units) > 1:
        n, units = n / 1024.0, units[1:]
    return f"{n:.0f} B" if units[0] == "B" else f"{n:.3g} {units[0]}"


@dataclass(frozen=True)
class MemoryEstimate:
    """What a scene allocates on ``device`` ("cpu" or "cuda:N"): ``items`` (:class:`MemoryItem`).
    ``scene`` is the scene's name."""

    scene: str
    device: str
    items: tuple = ()
    nodes: int = 0

    @property
    def one_memory(self) -> bool:
        """Whether device and host are the same memory (the CPU)."""
        return not self.device.startswith("cuda")

    def moment(self, name: str, where: str | None = None) -> int:
        """Bytes alive at moment ``name`` (:data:`MOMENTS`) in ``where`` ("device", "host"; None: both)."""
        whens = MOMENTS[name]
        return sum(i.nbytes for i in self.items if i.when in whens and (where is None or i.where == where))

    def peak(self, where: str | None = None) -> int:
        """The largest moment [bytes] in ``where`` ("device", "host"; None: both together)."""
        return max(self.moment(m, where) for m in MOMENTS)

    def needs(self) -> dict:
        """Peak bytes per memory: ``{"memory": ...}`` on the CPU, ``{"device": ..., "host": ...}`` on CUDA."""
        if self.one_memory:
            return {"memory": self.peak()}
        return {"device": self.peak("device"), "host": self.peak("host")}

    def biggest(self, n: int = 3, where: str | None = None) -> list:
        """The ``n`` largest items (in ``where``; None: any), largest first."""
        items = [i for i in self.items if where is None or i.where == where]
        return sorted(items, key=lambda i: -i.nbytes)[:n]

    def advice(self, where: str | None = None) -> list[str]:
        """What to change: the fixes of the items of at least 5 % of the peak, biggest first (each
        suggestion once)."""
        floor = 0.05 * self.peak(where)
        out = []
        for item in sorted((i for i in self.items if where is None or i.where == where), key=lambda i: -i.nbytes):
            for fix in item.fix.split("; ") if item.nbytes >= floor else ():
                if fix and fix not in out:
                    out.append(fix)
        return out

    def as_dict(self) -> dict:
        return {"device": self.device, "needs": self.needs(),
                "moments": {m: self.moment(m) for m in MOMENTS}, "items": [i.as_dict() for i in self.items]}

    def lines(self) -> list[str]:
        """The itemised estimate as text lines (largest first, empty items left out)."""
        items = sorted((i for i in self.items if i.nbytes), key=lambda i: -i.nbytes)
        width = max((len(i.name) for i in items), default=0)
        where = (lambda i: "") if self.one_memory else (lambda i: f"{i.where:<7}")
        return [f"  {i.name:<{width}}  {human(i.nbytes):>10}  {where(i)}{i.when:<10}  {i.detail}".rstrip()
                for i in items]


# --------------------------------------------------------------------------------------------------
def _records(steps: int, every: int | None, at_start: bool = True) -> int:
    """Outputs of a run of ``steps`` steps every ``every`` steps: at the start (when ``at_start``),
    at every multiple of ``every``, and at the last step."""
    if not every:
        return 1
    return steps // every + (1 if at_start else 0) + (1 if steps % every else 0)


def _h5_element(nbytes: int, samples: int) -> tuple[int, int]:
    """(held, transient) bytes of one H5MD element of ``nbytes`` per sample and ``samples`` samples
    (:meth:`validation.running.io.h5md.H5MDWriter._append`): up to BUFFER_BYTES of copies are buffered, then
    written as one stacked block."""
    buf = H5MDWriter.BUFFER_BYTES
    per = max(1, nbytes)
    in_block = min(samples, max(1, math.ceil(buf / per)))
    held = (in_block - 1) * (nbytes + SAMPLE_OVERHEAD)
    return held, (in_block + 1) * nbytes + SAMPLE_OVERHEAD  # the new copy and the stacked block


@dataclass
class Parts:
    """The items of an estimate as they are added (an item of zero bytes is left out)."""

    items: list = field(default_factory=list)

    def add(self, name, nbytes, where, when, detail="", fix=""):
        if nbytes:
            self.items.append(MemoryItem(name, int(nbytes), where, when, detail, fix))


def _particle_counts(p) -> dict:
    """Vertices, triangles, hinges (edges) and bonds of the scene's particle."""
    if p.kind == "ring":
        return {"v": p.n_beads, "f": 0, "e": 0, "b": p.n_beads}
    v, f, e = p.mesh_counts()  # icosphere: F = 2 (V - 2), E = 3 (V - 2)
    return {"v": v, "f": f, "e": e, "b": 0}


def _particle_model_bytes(p, c: dict) -> tuple[int, int]:
    """(device, host) bytes of :func:`validation.running.sims.particle.build_particle` (float64) of
    the particle section ``p`` (``c`` its :func:`_particle_counts`): the mesh or bonds and every
    declared term's arrays (:mod:`bead_model.particles`)."""
    v, f, e, b = c["v"], c["f"], c["e"], c["b"]
    dev, host = f * _VEC3I + b * _VEC2I, v * _VEC3D + f * _VEC3I + b * _VEC2I
    if p.kind == "ring":
        if p.spring_k is not None:
            dev += b * _VEC2I
        return dev, host
    if p.shear_modulus is not None:  # triangles, Dm^-1 (vec4), reference areas
        dev += f * (_VEC3I + _VEC4D + _F64)
        host += f * (4 * _F64 + _F64)
    if p.bending is not None:  # hinges, rest angles
        dev += e * (_VEC4I + _F64)
        host += e * (_VEC4I + _F64)
    for modulus in (p.volume_modulus, p.area_modulus):  # triangles, gradient, one float64 sum
        if modulus is not None:
            dev += f * _VEC3I + v * _VEC3D + _F64
    return dev, host


def _watch_bytes(c: dict, fluid: bool, parts: int = 1) -> int:
    """The watchdog's device arrays: the particles' triangle data (:class:`ParticleWatchModel`) and
    the watch buffer (values and its initial copy, WATCH_SLOTS x columns float64; one set of the
    particle's columns per particle of ``parts``)."""
    cols = parts * len(PARTICLE_COLUMNS) + (len(FLUID_COLUMNS) if fluid else 0)
    return c["f"] * (2 * _VEC3I + _F64) + 2 * WATCH_SLOTS * cols * _F64


def _lattice_fix(nx: int, ny: int, nz: int, precision: str) -> str:
    fix = f"fewer lattice nodes ({nx} x {ny} x {nz} = {nx * ny * nz:,} now: domain.d or domain.length_x, length_y, length_z)"
    if precision == "float64":
        fix += '; solver.precision = "float32" (half the bytes per node)'
    elif precision == "float32":
        fix += '; solver.precision = "float16" (populations in 2 bytes)'
    return fix


def lbm_items(scene: Scene, cuda: bool, steps: int, out: "Parts") -> None:
    """The LBM's items (:mod:`lbib.fluid`, and with a particle :func:`ibm_items`) into ``out``."""
    sol, p = scene.solver, (scene.particle_entries() or [(None, None)])[0][1]
    nx, ny, nz = scene.lattice_shape()
    n = nx * ny * nz
    dtype, storage = PRECISIONS[sol.precision]
    it = 4 if dtype.__name__ == "float32" else 8
    bpp = BYTES_PER_POPULATION[get_storage(storage).array_dtype(dtype)]
    fix = _lattice_fix(nx, ny, nz, sol.precision)
    prec = f"{sol.precision}" + (" storage" if storage == "float16" else "")
    out.add("LBM populations", 2 * Q * n * bpp, "device", "always", f"2 buffers x 19 x {n:,} nodes x {bpp} B ({prec})",
            fix)
    if p is not None:
        out.add("force field", 3 * n * it, "device", "always", f"{n:,} nodes x 3 x {it} B", fix)
    # FluidSolver.init_equilibrium: rho and u on the host (a float64 copy, then the model dtype) and
    # on the device; the host's reshape copies of the broadcast rho0 and profile are the peak
    if cuda:
        out.add("initial equilibrium (device)", 4 * it * n, "device", "assembly", f"rho, u: {n:,} nodes x 4 x {it} B", fix)
        out.add("initial equilibrium (host)", (24 + 3 * it) * n, "host", "assembly",
                f"u in float64 and the model dtype: {n:,} nodes x {24 + 3 * it} B", fix)
    else:
        per = max(8 + 2 * it, 24 + 4 * it, 7 * it)
        out.add("initial equilibrium", per * n, "host", "assembly", f"rho, u copies: {n:,} nodes x {per} B", fix)
    out.add("rho, u (field output)", 4 * it * n, "device", "running", f"{n:,} nodes x 4 x {it} B", fix)
    good = Q * n * bpp + (3 * n * it if p is not None else 0)
    out.add("last good state (watchdog copy)", good, "device", "running",
            "the populations" + (" and the force field" if p is not None else "") + ", one copy", fix)
    if cuda:  # the run loop's frame (validation.running.sims.frame): the state staged at each event
        out.add("frame: staged state", good, "device", "running",
                "a second copy, the candidate last good state while the next steps run", fix)
    fields = (1, 3) + ((3,) if p is not None else ())  # rho, u[, force]
    field_bytes = [k * it * n for k in fields]
    if cuda:
        out.add("fields copied to the host", sum(field_bytes), "host", "output", "rho, u" + (", force" if p else ""), fix)
    if "vtk" in scene.output.formats:
        out.add("VTK volume copies", sum(field_bytes) + max(field_bytes), "host", "vtk",
                "every field reordered for VTK, one vector field converted", 'output.formats = ["hdf5"]; ' + fix)
    if "hdf5" in scene.output.formats:
        n_fields = _records(steps, scene.output.fields_every, at_start=True)
        h5 = [_h5_element(b, n_fields) for b in field_bytes]
        out.add("HDF5 field buffers", sum(held for held, _ in h5), "host", "running", "fields below 256 KiB are buffered")
        out.add("HDF5 field write", max(tr for _, tr in h5), "host", "hdf5", "a field copied and stacked", fix)
    if cuda and scene.output.checkpoint_every:
        out.add("checkpoint (host copy)", good, "host", "checkpoint", "the state copied to the host", fix)
    if p is not None:
        ibm_items(scene, (nx, ny, nz), it, out, frame=cuda)
    else:
        out.add("watchdog", 2 * WATCH_SLOTS * len(FLUID_COLUMNS) * _F64, "device", "always", "watch buffer")


def ibm_items(scene: Scene, shape: tuple, it: int, out: Parts, frame: bool = False) -> None:
    """The IBM's items (:mod:`lbib.coupled`, :mod:`lbib.ibm.fused`) of the LBM particle into ``out``:
    the capsule in the lattice (:class:`lbib.coupled.IBMSolver`, fused step, default max_extent), or
    several side by side, one box each of the size the largest needs (3 R + 4); ``frame``: with the
    run loop's frame (CUDA: its staged particle state and positions)."""
    ef, entries = scene.external_force, scene.particle_entries()
    each = [_particle_counts(q) for _, q in entries]
    c = {k: sum(ci[k] for ci in each) for k in each[0]}  # all particles' vertices side by side
    v, f = c["v"], c["f"]
    P = len(entries)
    ext = default_extent(max(q.radius() for _, q in entries))  # IBMSolver's default max_extent
    bx, by, bz = box_size(SimpleNamespace(nx=shape[0], ny=shape[1], nz=shape[2]), ext)
    nbox = bx * by * bz
    interior = ef is not None and ef.apply == "interior"
    # force, u [, the step's toggles, the marker's flags, and for one box the marker's own toggles]
    box = 2 * P * nbox * 3 * it + ((2 * P + (P == 1)) * nbox * _I32 if interior else 0)
    vfix = ("fewer vertices (particle.n_vertices)" if len(entries) == 1 else
            "fewer vertices (particles.<i>.n_vertices) or fewer particles")
    out.add("IBM box", box, "device", "always",
            ("" if P == 1 else f"{P} boxes of ") + f"{bx} x {by} x {bz} nodes: force, u"
            + (", interior flags" if interior else ""))
    sizes = [_particle_model_bytes(q, ci) for (_, q), ci in zip(entries, each)]
    dev, host = sum(d for d, _ in sizes), sum(h for _, h in sizes)
    out.add("particle mesh and terms", dev, "device", "always", f"{v} vertices, {f} triangles", vfix)
    out.add("particle reference data", host, "host", "always", "numpy copies of the mesh and terms", vfix)
    vol = any(q.volume_modulus is not None for _, q in entries)
    area = any(q.area_modulus is not None for _, q in entries)
    per_vertex = (4 * _VEC3D  # positions, velocities of both states
                  + 2 * _VEC3D  # IBMSolver forces, fused accumulator
                  + 3 * (_I32 + _VEC4D)  # fused stencils (3 per vertex)
                  + (_VEC3D if vol else 0) + (_VEC3D if area else 0))  # constraint gradients
    # bounding boxes, sums, box info [, each vertex's particle]
    small = 2 * BBOX_SIZE * bbox_slots(P) * _I32 + 2 * _F64 + BOXINFO_SIZE * P * _VEC4I + (v * _I32 if P > 1 else 0)
    if interior:  # the marker: triangles, its box's bounds, origins, count, overflow
        small += f * _VEC3I + 6 * _F64 + 3 * P * _I32 + 2 * _I32
    else:
        small += 2 * _I32 + 3 * P * _I32  # count, overflow, box origins
    out.add("IBM vertex buffers", v * per_vertex + small, "device", "always", f"{v} vertices, both states", vfix)
    out.add("watchdog (particle)", _watch_bytes(c, fluid=True, parts=len(entries)), "device", "always", "triangle data, watch buffer")
    good = 2 * v * _VEC3D + BBOX_SIZE * bbox_slots(P) * _I32 + BOXINFO_SIZE * P * _VEC4I + P * nbox * 3 * it + _I32
    out.add("last good state (particle)", good, "device", "running", "positions, velocities, IBM box", vfix)
    if frame:
        out.add("frame: staged particle state", good + v * _VEC3D, "device", "running",
                "the staged state and a copy of the positions", vfix)


def bead_items(scene: Scene, cuda: bool, steps: int, out: "Parts") -> None:
    """The bead model's items (:mod:`bead_model.solver`, the preflight's Lanczos basis) into ``out``."""
    sol, dom, entries = scene.solver, scene.domain, scene.particle_entries()
    each = [_particle_counts(p) for _, p in entries]
    c = {k: sum(ci[k] for ci in each) for k in each[0]}  # all particles' beads side by side
    v = c["v"]
    key, p = entries[0] if len(entries) == 1 else ("particles.<i>", entries[0][1])
    what = f"beads ({key}.n_beads)" if p.kind == "ring" else f"vertices ({key}.n_vertices)"
    vfix = f"fewer {what}" if len(entries) == 1 else f"fewer {what} or fewer particles"
    sizes = [_particle_model_bytes(q, ci) for (_, q), ci in zip(entries, each)]
    dev, host = sum(d for d, _ in sizes), sum(h for _, h in sizes)
    out.add("particle mesh and terms", dev, "device", "always", f"{v} beads" + (f", {c['f']} triangles" if c["f"] else ""),
            vfix)
    out.add("particle reference data", host, "host", "always", "numpy copies of the mesh and terms", vfix)
    scratch = 1 if sol.integrator == "euler" else 2
    walls = {"none": 0, "one": 1, "two": 2}[dom.walls] if MOBILITIES[scene.resolved_mobility()].needs_walls else 0
    per = (2 + 1 + scratch) * v * _VEC3D  # two states, forces, the integrator's velocities
    out.add("bead states and work buffers", per + 2 * walls * _F64 + _I32, "device", "always",
            f"{v} beads: positions x 2, forces, {scratch} velocity buffer(s)", vfix)
    out.add("watchdog (particle)", _watch_bytes(c, fluid=False, parts=len(entries)), "device", "always",
            "triangle data, watch buffer")
    if scene.repulsion is not None and len(entries) > 1:
        out.add("repulsion", v * _VEC2I, "device", "always", "each bead's own particle's range", vfix)
    out.add("last good state (watchdog copy)", v * _VEC3D, "device", "running", "the positions", vfix)
    n3 = 3 * v
    k = min(LANCZOS_ITERATIONS, n3)
    pre = k * n3 * _F64 + 4 * k * k * _F64 + 6 * n3 * _F64 + 3 * v * _VEC3D + dev + host
    out.add("preflight (mobility check)", pre, "host", "assembly",
            f"Lanczos basis {k} x {n3} float64 and a CPU copy of the particle", vfix)
    out.add("particle output", v * _VEC3D, "device", "vtk", "the velocities of the VTK point data", vfix)


def run_items(scene: Scene, steps: int, out: Parts, fluid_observables: int = 0) -> None:
    """The items every run holds whatever its solver (into ``out``): the in-memory trajectory and
    the H5MD record buffers of the positions, the particle's observables
    (:data:`validation.running.sims.observables.OBSERVABLES`) and ``fluid_observables`` float64 scalars."""
    records = _records(steps, scene.output.every)
    rfix = "fewer records (a larger output.every)"
    out.add("trajectory (in memory)", records * TRAJECTORY_BYTES, "host", "running", f"{records:,} records", rfix)
    if "hdf5" in scene.output.formats:
        elements = [_F64] * fluid_observables
        for _, p in scene.particle_entries():  # positions, then one element per observable of each particle
            elements += [_particle_counts(p)["v"] * _VEC3D]
            elements += [o.components * _F64 for o in observables_of(p.kind)]
        held = sum(_h5_element(b, records)[0] for b in elements)
        out.add("HDF5 record buffers", held, "host", "running", f"{len(elements)} elements, {records:,} records", rfix)


# --------------------------------------------------------------------------------------------------
def _meminfo() -> dict:
    try:
        text = Path("/proc/meminfo").read_text()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        parts = rest.split()
        if parts and parts[0].isdigit():
            out[key] = int(parts[0]) * (1024 if parts[1:] == ["kB"] else 1)
    return out


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _vm_size() -> int | None:
    """The address space of this process [bytes] (VmSize of /proc/self/status)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def host_available() -> tuple[int, str]:
    """(bytes, where the number comes from) of host memory this process can still allocate: the
    least of MemAvailable (/proc/meminfo, else free physical pages by ``os.sysconf``), the
    address-space limit RLIMIT_AS less the address space in use, and the cgroup memory limit (v2
    ``memory.max``, v1 ``memory.limit_in_bytes``) less its usage, where those are set."""
    info = _meminfo()
    if "MemAvailable" in info:
        found = [(info["MemAvailable"], "MemAvailable")]
    else:
        found = [(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "free physical memory")]
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        found.append((max(0, soft - (_vm_size() or 0)), f"RLIMIT_AS {human(soft)} less the address space in use"))
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        lim = _read_int(limit)
        if lim is not None and lim < 2**60:
            found.append((max(0, lim - (_read_int(usage) or 0)), f"cgroup limit {human(lim)} less its usage"))
    return min(found)


def available_memory(device: str) -> dict:
    """What ``device`` ("cpu", "cuda:N") has free, per memory of :meth:`MemoryEstimate.needs`:
    name -> (bytes, where the number comes from). CUDA: Warp's ``free_memory`` of the device and
    :func:`host_available`; CPU: :func:`host_available`."""
    host = host_available()
    if not device.startswith("cuda"):
        return {"memory": host}
    d = wp.get_device(device)
    return {"device": (int(d.free_memory), f"free on {device} of {human(d.total_memory)}"), "host": host}


class MemoryLimitError(ValueError):
    """A scene whose estimated peak exceeds the free memory: ``estimate`` (:class:`MemoryEstimate`),
    ``available`` (:func:`available_memory`), ``memory`` (the one that is short) are attributes;
    ``str()`` is one message with the numbers, the biggest items and what to change."""

    def __init__(self, estimate: MemoryEstimate, available: dict, memory: str):
        self.estimate, self.available, self.memory = estimate, available, memory
        need = estimate.needs()[memory]
        have, source = available[memory]
        where = None if memory == "memory" else memory
        on = f"{estimate.device}" if memory in ("memory", "device") else f"the host of {estimate.device}"
        big = ", ".join(f"{i.name} {human(i.nbytes)}" for i in estimate.biggest(3, where))
        fits = ""
        if estimate.nodes and memory != "host":  # the lattice is nearly all of it: the nodes scale
            fits = f" (about {int(estimate.nodes * have / need):,} lattice nodes would fit)"
        advice = "; ".join(estimate.advice(where)) or "a machine with more memory"
        super().__init__(
            f"scene {estimate.scene!r} needs about {human(need)} of memory on {on} at its peak, "
            f"{human(have)} available ({source}){fits}; the biggest items: {big}. To fit: {advice}; "
            f"or run it regardless with --try-anyway")


@dataclass(frozen=True)
class MemoryReport:
    """A scene's :class:`MemoryEstimate` and the :func:`available_memory` of its device (None where
    the device is not on this machine)."""

    estimate: MemoryEstimate
    available: dict | None

    def short(self) -> str | None:
        """The first memory whose need exceeds what is available, else None."""
        if self.available is None:
            return None
        for memory, need in self.estimate.needs().items():
            if need > self.available[memory][0]:
                return memory
        return None

    def check(self) -> None:
        """Raise :class:`MemoryLimitError` if the estimate does not fit."""
        memory = self.short()
        if memory is not None:
            raise MemoryLimitError(self.estimate, self.available, memory)

    def summary(self) -> str:
        """One line: the peak per memory and what is available."""
        parts = []
        for memory, need in self.estimate.needs().items():
            label = "" if memory == "memory" else f"{memory} "
            have = "" if self.available is None else \
                f" of {human(self.available[memory][0])} available ({self.available[memory][1]})"
            parts.append(f"{label}{human(need)}{have}")
        return f"memory (estimated peak on {self.estimate.device}): " + "; ".join(parts)

    def as_dict(self) -> dict:
        avail = None if self.available is None else {k: {"bytes": int(b), "source": s}
                                                     for k, (b, s) in self.available.items()}
        return self.estimate.as_dict() | {"available": avail, "fits": self.short() is None}


def is_out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` is an allocation failure: MemoryError (numpy's ``_ArrayMemoryError`` among
    them) or Warp's RuntimeError "Failed to allocate ..."."""
    return isinstance(exc, MemoryError) or (isinstance(exc, RuntimeError) and "Failed to allocate" in str(exc))


class RanOutOfMemory(MemoryError):
    """A run that failed to allocate memory after it started (the estimate was passed or
    overridden): ``cause`` (the allocation error's message) and ``report`` (the scene's
    :class:`MemoryReport`) are attributes; ``str()`` says what happened, that nothing of the run
    was kept in ``out_dir`` and what to change."""

    def __init__(self, cause: BaseException, report: MemoryReport, out_dir):
        self.cause, self.report = str(cause) or type(cause).__name__, report
        advice = "; ".join(report.estimate.advice()) or "a machine with more memory"
        super().__init__(
            f"scene {report.estimate.scene!r} ran out of memory ({self.cause}); {report.summary()}; "
            f"the partial outputs of this run were removed from {out_dir}. To fit: {advice}")
