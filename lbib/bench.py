"""lbib benchmark: fluid MLUPS against the device's measured bandwidth, and the coupled IBM step.

Every run measures, on the same device and in the same process:

- the device-to-device copy bandwidth: a large ``wp.copy`` (1 GiB on CUDA) timed over several
  repeats, counting the bytes read plus the bytes written (the best repeat is the roofline);
- for each lattice (cubes n^3 and boxes NXxNYxNZ, default 256^3 and the comparison scene's
  120x100x100) and precision, the million lattice updates per second (MLUPS) of a Poiseuille
  channel (walls at x = +-nx/2, uniform body force; TRT by default, the production configuration),
  as the median over repeats of graph replays after a warm-up, timed with device events;
- the bytes a step moves per cell, 2 * 19 * (bytes per stored population) (each population read
  once and written once: 152 B in float32, 304 B in float64, 76 B for precision "float16", i.e.
  float16 storage of the populations with float32 arithmetic, :mod:`lbib.storage`), the bandwidth
  this means, and its fraction of the measured copy bandwidth (the roofline of a memory-bound
  kernel);
- optionally (``--variants``) the same cases for several launch configurations of the kernel
  (threads per block, Warp's lean launch or its grid-stride loop, and on CUDA the grid-stride loop
  on a persistent grid of ``max_blocks`` = 4 and 8 blocks per SM);
- the coupled LBM + IBM step of the comparison scene (``--coupled``, default on CUDA): a 642-vertex
  capsule (neo-Hookean, bending, volume; 4-point kernel) in the BGK float32 Poiseuille channel
  120x100x100 with F_g on the surface or on the enclosed nodes, as microseconds per step (median
  of repeats of ``IBMSolver.run``, CUDA-graph replay) and as a ratio to the fluid-only step of the
  same lattice; both the fused step (default) and the reference formulation (``LaunchConfig(fused=False)``);
- with ``--particles CASE ...`` the same rows for other particles in the comparison lattice
  (:mod:`lbib.bench_cases`: ``rbc2562``, one 2562-vertex red blood cell; ``capsules10x642``, ten
  642-vertex capsules as one particle group, target ratio <= 1.3; ``capsule642``, the comparison
  capsule), ``--quick`` shrinking each for a CPU smoke run.

Run ``python -m lbib.bench --device cuda:0`` (or ``lbib bench fluid --device cuda:0``); the markdown
tables go to ``out/bench/fluid_<device name>.md`` under the current directory (``--out`` to change).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import statistics
import time
from dataclasses import replace

import numpy as np
import warp as wp

from bead_model.bench import write_report as bead_write_report

from .bench_cases import CASES, COMPARISON_SHAPE, DELTA, ParticleCase, build_case, get_case, quick_case
from .collision import COLLISIONS
from .coupled import IBMSolver
from .flows import poiseuille_body_force, poiseuille_profile
from .fluid import PRECISIONS, FluidModel, FluidSolver, kinematic_viscosity, precision_options
from .launch import BBOX_REDUCES, MAX_BLOCKS_LIMIT, SWEEPS, LaunchConfig, default_pdl

DEFAULT_PRECISIONS = ("float32", "float64", "float16")
"""Precisions the fluid benchmark times by default ("float16": float16 storage, float32 arithmetic)."""
PERSISTENT_BLOCKS_PER_SM = (4, 8)
"""``--variants`` on CUDA: grid-stride launches capped at ``max_blocks`` = k * (number of SMs) for
these k (a persistent grid, without the tail of a last partial wave of blocks)."""


def device_name(device) -> str:
    """Human-readable name of a Warp device (the GPU's product name, or the CPU model)."""
    dev = wp.get_device(device)
    if dev.is_cuda:
        return dev.name
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return "CPU " + line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "CPU " + (platform.processor() or platform.machine())


def _sync(device) -> None:
    wp.synchronize_device(device)


def _sm_count(device) -> int:
    """Number of streaming multiprocessors of a CUDA device (0 on the CPU)."""
    dev = wp.get_device(device)
    return int(getattr(dev, "sm_count", 0) or 0) if dev.is_cuda else 0


class _Timer:
    """Seconds of the work issued between start() and stop(): CUDA events on a GPU (device time of
    the stream), a host clock after a device synchronisation on the CPU."""

    def __init__(self, device):
        self.dev = wp.get_device(device)
        if self.dev.is_cuda:
            self.e0 = wp.Event(self.dev, enable_timing=True)
            self.e1 = wp.Event(self.dev, enable_timing=True)

    def start(self):
        if self.dev.is_cuda:
            self.dev.stream.record_event(self.e0)  # the timed device's stream, not the default's
        else:
            _sync(self.dev)
            self.t0 = time.perf_counter()

    def stop(self) -> float:
        if self.dev.is_cuda:
            self.dev.stream.record_event(self.e1)
            return wp.get_event_elapsed_time(self.e0, self.e1, synchronize=True) / 1e3
        _sync(self.dev)
        return time.perf_counter() - self.t0


def measure_copy_bandwidth(device, nbytes: int | None = None, repeats: int = 10) -> float:
    """Device-to-device copy bandwidth in bytes/s (bytes read + bytes written per second).

    Args:
        device: Warp device.
        nbytes: size of each buffer; default 1 GiB on CUDA (capped at 1/8 of free memory), 128 MiB on CPU.
        repeats: timed copies (after one untimed warm-up copy); the best time is used.
    """
    dev = wp.get_device(device)
    if nbytes is None:
        nbytes = 1 << 30 if dev.is_cuda else 128 << 20
        if dev.is_cuda:
            nbytes = min(nbytes, int(dev.free_memory) // 8)
    n = max(1, nbytes // 4)
    src = wp.zeros(n, dtype=wp.float32, device=dev)
    dst = wp.empty(n, dtype=wp.float32, device=dev)
    wp.copy(dst, src)
    _sync(dev)
    timer = _Timer(dev)
    best = float("inf")
    for _ in range(repeats):
        timer.start()
        wp.copy(dst, src)
        best = min(best, timer.stop())
    return 2.0 * n * 4 / best


def _median_seconds(device, work, calls: int, repeats: int) -> float:
    """Median over ``repeats`` of the seconds of ``calls`` calls of ``work()`` (after one warm-up call)."""
    work()
    timer = _Timer(device)
    times = []
    for _ in range(repeats):
        timer.start()
        for _ in range(calls):
            work()
        times.append(timer.stop())
    return statistics.median(times)


def _calibrate(device, work, target_seconds: float, max_calls: int = 1 << 16) -> int:
    """Number of calls of ``work`` taking about ``target_seconds``."""
    calls = 1
    timer = _Timer(device)
    work()
    while True:
        timer.start()
        for _ in range(calls):
            work()
        t = timer.stop()
        if t >= 0.1 * target_seconds or calls >= max_calls:
            return max(1, min(max_calls, int(calls * target_seconds / max(t, 1e-9))))
        calls *= 4


GRAPH_PAIRS = LaunchConfig().graph_pairs
"""Pairs of steps per captured CUDA graph in the timed loops by default (:attr:`LaunchConfig.graph_pairs`)."""


def _step_pair(solver: FluidSolver, a, b, use_graph: bool, pairs: int = 1):
    """A callable advancing ``pairs`` times a -> b -> a (a captured CUDA graph on the GPU; with
    ``solver.launch.pdl`` its consecutive steps joined by programmatic edges)."""
    if use_graph:
        solver.step(a, b)  # record the launches, load the module
        solver.step(b, a)
        graph = solver._capture(a, b, pairs)  # the graphs of FluidSolver.run
        return lambda: wp.capture_launch(graph)

    def pair():
        for _ in range(pairs):
            solver.step(a, b)
            solver.step(b, a)

    return pair


def _shape_label(shape) -> str:
    nx, ny, nz = shape
    return f"{nx}^3" if nx == ny == nz else f"{nx}x{ny}x{nz}"


#: the collision operator the fluid benchmark times unless told otherwise: TRT, the operator of the
#: peers' rows it is compared with (docs/performance.md)
BENCH_COLLISION = "trt"


def run_fluid_benchmark(device="cpu", sizes=(32, 64), precisions=DEFAULT_PRECISIONS, steps=None,
                        collision: str = BENCH_COLLISION, target_seconds: float = 1.0, copy_bandwidth: float | None = None,
                        shapes=(), repeats: int | None = None, force_field: bool = False,
                        launch: LaunchConfig | None = None) -> list[dict]:
    """Benchmark the fluid step on Poiseuille channels (walls at x = +-nx/2, body force along y).

    Args:
        device: Warp device ("cpu", "cuda:0").
        sizes: cube edges n (even), lattices n^3.
        shapes: further lattices (nx, ny, nz) (nx even).
        precisions: subset of ("float32", "float64", "float16") (:data:`lbib.fluid.PRECISIONS`;
            "float16" stores the populations in float16 and computes in float32).
        steps: timed steps per repeat (rounded up to even); None calibrates to about
            ``target_seconds / repeats``.
        collision: a name of :data:`lbib.collision.COLLISIONS`.
        copy_bandwidth: bytes/s to compare with; None measures it first (same run, same device).
        repeats: timed repeats, the median is reported (default 5 on CUDA, 1 on CPU).
        force_field: with a (zero) dense per-node force field (+12 B per cell in float32).
        launch: the fluid solver's launch configuration (:class:`lbib.launch.LaunchConfig`: block
            size, launch bounds, lean or grid-stride form, grid cap, node order, programmatic
            dependent launch, and ``graph_pairs``, the pairs of steps per captured graph on CUDA with
            calibrated ``steps``); None: its default for the device.

    Returns:
        One dict per (lattice, precision) with keys: device, n (nx), shape, label, cells,
        precision, collision, block_dim, lean, min_blocks, max_blocks, sweep, steps, repeats, seconds (median per
        repeat), mlups, bytes_per_cell (per step: 19 reads + 19 writes of a stored population:
        152, 304 or 76 B), bandwidth_GBs (effective,
        1e9 B/s), copy_bandwidth_GBs, roofline_fraction (effective / copy bandwidth).
    """
    dev = wp.get_device(device)
    name = device_name(dev)
    if copy_bandwidth is None:
        copy_bandwidth = measure_copy_bandwidth(dev)
    if repeats is None:
        repeats = 5 if dev.is_cuda else 1
    lattices = [(int(n), int(n), int(n)) for n in sizes] + [tuple(int(v) for v in s) for s in shapes]
    rows = []
    for shape in lattices:
        for prec in precisions:
            if prec not in PRECISIONS:
                raise ValueError(f"precisions must be among {sorted(PRECISIONS)}, got {prec!r}")
            model = FluidModel(*shape, 0.8, collision=collision, walls="two", body_force=(0.0, 1e-6, 0.0),
                               force_field=force_field, device=str(dev), **precision_options(prec))
            solver = FluidSolver(model, launch=launch)
            lc = solver.launch
            a, b = solver.state_pair()
            k = lc.graph_pairs if steps is None and dev.is_cuda else 1
            pair = _step_pair(solver, a, b, dev.is_cuda, k)
            if steps is None:
                calls = _calibrate(dev, pair, target_seconds / repeats)
            else:
                calls = max(1, (int(steps) + 1) // 2)
            seconds = _median_seconds(dev, pair, calls, repeats)
            nsteps = 2 * k * calls
            bytes_per_cell = model.bytes_per_cell
            mlups = model.ncell * nsteps / seconds / 1e6
            bandwidth = mlups * 1e6 * bytes_per_cell
            rows.append(
                dict(device=name, n=shape[0], shape=shape, label=_shape_label(shape), cells=model.ncell,
                     precision=prec, collision=collision, block_dim=lc.block_dim, lean=lc.lean,
                     min_blocks=lc.min_blocks, max_blocks=lc.max_blocks, sweep=lc.sweep, pdl=lc.pdl, steps=nsteps,
                     repeats=repeats,
                     seconds=seconds,
                     mlups=mlups,
                     bytes_per_cell=bytes_per_cell, bandwidth_GBs=bandwidth / 1e9,
                     copy_bandwidth_GBs=copy_bandwidth / 1e9, roofline_fraction=bandwidth / copy_bandwidth,
                     us_per_step=seconds / nsteps * 1e6, steps_per_graph=2 * k if dev.is_cuda else 0)
            )
            del a, b, solver, model, pair
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown table of benchmark rows (see :func:`run_fluid_benchmark`)."""
    head = ("| device | lattice | precision | collision | launch | steps | MLUPS | B/cell/step | GB/s | copy GB/s "
            "| of copy BW |\n")
    head += "|---|---:|---|---|---|---:|---:|---:|---:|---:|---:|\n"
    lines = []
    for r in rows:
        launch = f"{r.get('block_dim', 256)} {'lean' if r.get('lean', False) else 'grid-stride'}"
        if r.get("max_blocks"):
            launch += f" x{r['max_blocks']} blocks"
        if r.get("sweep", "alternate") != "alternate":
            launch += f", {r['sweep']} sweep"
        if r.get("pdl"):
            launch += ", PDL"
        if r.get("steps_per_graph") and r["steps_per_graph"] != 2 * GRAPH_PAIRS:
            launch += f", {r['steps_per_graph']} steps/graph"
        if r.get("min_blocks"):
            launch += f" mb{r['min_blocks']}"
        lines.append(
            f"| {r['device']} | {r.get('label', str(r['n']) + '^3')} | {r['precision']} | {r['collision']} | {launch} | "
            f"{r['steps']} | {r['mlups']:.1f} | {r['bytes_per_cell']} | {r['bandwidth_GBs']:.1f} | "
            f"{r['copy_bandwidth_GBs']:.1f} | {100 * r['roofline_fraction']:.1f} % |")
    return head + "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# coupled LBM + IBM step of the comparison scene
# ------------------------------------------------------------------------------------------------
def comparison_scene(mode: str, device, shape=COMPARISON_SHAPE, n_vertices: int = 642,
                     launch: LaunchConfig | None = None, case: ParticleCase | None = None):
    """The LBM comparison scene of scenes/fig7_lbm_capsule_{surface,interior}_force.toml, built
    from lbib and bead_model alone: BGK, tau = 1, float32, walls at x = +-60, Poiseuille body force
    for u0 = 0.01, the capsule (G = kappa = 0.001, k_v = 0.01; float64) at (30, 50, 50) with
    F_g = -1e-4 e_y on its surface or its enclosed nodes (each particle's), 4-point kernel;
    ``launch``: the launch configuration of its fluid and coupled solvers
    (:class:`lbib.launch.LaunchConfig`), None: ``LaunchConfig(overlap=False)``, the serial fused step;
    ``case``: other particles and their lattice (:mod:`lbib.bench_cases`; ``shape`` and
    ``n_vertices`` are then ignored), None: the capsule of ``n_vertices`` in ``shape``.

    Returns (IBMSolver, state_a, state_b)."""
    if mode not in ("surface", "interior"):
        raise ValueError(f"mode must be 'surface' or 'interior', got {mode!r}")
    if case is None:
        case = ParticleCase("capsule", tuple(shape), "capsule", n_vertices, 1)
    nx, ny, nz = case.shape
    d = nx / 2.0
    tau, u0, Fg = 1.0, 0.01, -1e-4
    model = FluidModel(nx, ny, nz, tau, collision="bgk", walls="two",
                       body_force=(0.0, poiseuille_body_force(u0, d, kinematic_viscosity(tau)), 0.0), force_field=True,
                       dtype=wp.float32, device=str(device))
    fs = FluidSolver(model, launch=LaunchConfig(overlap=False) if launch is None else launch)
    particle, positions = build_case(case, (0.0, Fg, 0.0) if mode == "surface" else None, device)
    s = IBMSolver(fs, particle, delta=DELTA, interior_force=(0.0, Fg, 0.0) if mode == "interior" else None)
    a, b = s.state_pair(positions)
    x = model.x_coordinates()
    prof = np.zeros((nx, 3))
    prof[:, 1] = poiseuille_profile(x, u0, d)
    fs.init_equilibrium(a.fluid, u=prof)
    return s, a, b


EXPERIMENT_REGION_BLOCK = 256
"""Threads per block of the region launch in the bench's region-block rows (the fluid's block; the
default is :attr:`lbib.launch.LaunchConfig.region_block`)."""


BBOX_LABELS = {"atomic": "bbox atomics per vertex", "block": "bbox reduced per block"}
"""How a coupled row's case name says its :attr:`lbib.launch.LaunchConfig.bbox_reduce` (where not the
default)."""


def _variants(dev, fused_options, overlap_options, pdl: bool = False,
              base: LaunchConfig | None = None) -> list[LaunchConfig]:
    """The launch configurations of the coupled rows, variants of ``base`` (default
    ``LaunchConfig()``): the fused step serial and overlapped, the reference; on CUDA also the
    overlapped step with region blocks of :data:`EXPERIMENT_REGION_BLOCK` threads, with the region
    launch on a grid of one block per SM and with the other ``bbox_reduce`` (the bounding boxes
    reduced per thread block instead of per vertex, or the reverse) (these with the default
    ``chain_pdl``, None); with ``pdl`` also the fused steps with programmatic edges into their fluid
    launch (``coupled_pdl``, with the fluid's ``pdl`` on), with the other ``chain_pdl`` than the
    default, and both."""
    base = LaunchConfig() if base is None else base

    def cfg(fused, overlap, region_block=None, region_max_blocks=None, coupled_pdl=False, chain_pdl=None,
            bbox_reduce=None):
        return replace(base, fused=fused, overlap=overlap, coupled_pdl=coupled_pdl, chain_pdl=chain_pdl,
                       pdl=True if coupled_pdl else base.pdl,
                       region_block=base.region_block if region_block is None else region_block,
                       region_max_blocks=region_max_blocks,
                       bbox_reduce=base.bbox_reduce if bbox_reduce is None else bbox_reduce)

    keys = [(f, o) for f in fused_options for o in (overlap_options if f else (False,))]
    out = [cfg(f, o) for f, o in keys]
    if wp.get_device(dev).is_cuda and True in fused_options and True in overlap_options:
        i = keys.index((True, True)) + 1
        out[i:i] = [cfg(True, True, region_block=EXPERIMENT_REGION_BLOCK),
                    cfg(True, True, region_max_blocks=wp.get_device(dev).sm_count)]
        # the explicit forms beside the default ("auto" resolves per case: both, so each case has the other)
        others = [m for m in BBOX_REDUCES if m not in ("auto", base.bbox_reduce)]
        out[i + 2:i + 2] = [cfg(True, True, bbox_reduce=m) for m in others]
    if pdl and True in fused_options:
        other = not default_pdl(dev)
        out += [cfg(True, o, coupled_pdl=p, chain_pdl=c) for p, c in ((True, None), (False, other), (True, other))
                for o in overlap_options]
    return out


def _variant_label(launch: LaunchConfig) -> str:
    """The case name of a coupled row from its solver's (resolved) launch configuration."""
    if not launch.fused:
        return "reference"
    rb = launch.region_block
    return ("fused" + (", overlapped" if launch.overlap else "")
            + (f", region blocks of {rb or launch.block_dim}" if rb != LaunchConfig.region_block else "")
            + (f", region grid of {launch.region_max_blocks} blocks" if launch.region_max_blocks else "")
            + (f", {BBOX_LABELS[launch.bbox_reduce]}" if launch.bbox_reduce != LaunchConfig.bbox_reduce else "")
            + (", pdl" if launch.coupled_pdl else "") + (", chain pdl" if launch.chain_pdl else ""))


def run_coupled_benchmark(device="cuda:0", shape=COMPARISON_SHAPE, n_vertices: int = 642,
                          modes=("surface", "interior"), fused_options=(True, False), steps=None,
                          repeats: int | None = None, target_seconds: float = 1.0,
                          overlap_options=(False, True), pdl: bool = False,
                          launch: LaunchConfig | None = None, particles=None) -> list[dict]:
    """Microseconds per coupled step of the comparison scene (median of ``repeats`` runs of
    ``steps`` steps through :meth:`IBMSolver.run`, after a warm-up run that captures the graph),
    and of the fluid-only step of the same lattice (BGK float32 channel, no force field; also with
    the dense force field), each as a row; coupled rows carry ``ratio`` = coupled / fluid-only.
    ``launch``: the configuration every row starts from (:class:`lbib.launch.LaunchConfig`, e.g. the
    fluid's node order; None: the default); the coupled rows vary its coupled knobs (:func:`_variants`).
    ``overlap_options``: the fused step serial (False) and overlapped (True, ``LaunchConfig.overlap``).
    ``pdl``: also the fluid row in the other form than :func:`lbib.launch.default_pdl`'s, and the fused
    rows with programmatic edges into the fluid launch (``LaunchConfig.coupled_pdl``). The fluid rows'
    case names say ", pdl" where their graphs had programmatic edges; the ratios are against the
    first fluid row of the same lattice (the fluid solver's default form).
    ``particles``: None, the capsule of ``n_vertices`` in ``shape``; or a list of
    :class:`lbib.bench_cases.ParticleCase` (or their names in :data:`lbib.bench_cases.CASES`), each
    timed in its own lattice (``shape``, ``n_vertices`` ignored; the fluid rows once per lattice), its
    coupled rows' case names carrying the case's title.
    Every row also has ``particles`` (count; 0 for fluid rows) and ``vertices`` (their total)."""
    dev = wp.get_device(device)
    name = device_name(dev)
    if repeats is None:
        repeats = 5 if dev.is_cuda else 1
    cases = [None] if particles is None else [get_case(c) if isinstance(c, str) else c for c in particles]
    rows = []
    base = LaunchConfig() if launch is None else launch
    other = not default_pdl(dev)
    fluid_us = {}  # lattice -> us per step of its first fluid row
    variants = _variants(dev, fused_options, overlap_options, pdl, base)
    for case in cases:
        lattice = tuple(shape) if case is None else case.shape
        if lattice not in fluid_us:
            for field, p in [(False, base.pdl), (True, base.pdl)] + ([(False, other)] if pdl else []):
                r = run_fluid_benchmark(dev, sizes=(), shapes=(lattice,), precisions=("float32",), collision="bgk",
                                        copy_bandwidth=1.0, repeats=repeats, target_seconds=target_seconds,
                                        force_field=field, steps=steps, launch=replace(base, pdl=p))[0]
                rows.append(dict(device=name, case="fluid" + (" + dense force field" if field else "")
                                 + (", pdl" if r["pdl"] else ""), label=r["label"], steps=r["steps"],
                                 us_per_step=r["us_per_step"], mlups=r["mlups"], ratio=None, particles=0,
                                 vertices=0))
                fluid_us.setdefault(lattice, r["us_per_step"])
        for mode in modes:
            for variant in variants:
                s, a, b = comparison_scene(mode, dev, shape, n_vertices, launch=variant, case=case)
                state = {"cur": a, "nxt": b}
                n_run = [2]

                def work():
                    out = s.run(state["cur"], state["nxt"], n_run[0])
                    if out is not state["cur"]:
                        state["cur"], state["nxt"] = state["nxt"], state["cur"]

                work()  # compile, record, capture
                if steps is None:
                    n_run[0] = 2 * max(1, _calibrate(dev, work, target_seconds / repeats, max_calls=1 << 12))
                else:
                    n_run[0] = max(2, int(steps) + int(steps) % 2)
                sec = _median_seconds(dev, work, 1, repeats)
                s.check(state["cur"])
                us = sec / n_run[0] * 1e6
                title = "" if case is None else f"{case.title}, "
                rows.append(dict(device=name, case=f"coupled, {title}{mode} force, {_variant_label(s.launch)}",
                                 label=_shape_label(lattice), steps=n_run[0], us_per_step=us,
                                 mlups=s.geometry.ncell / us, ratio=us / fluid_us[lattice],
                                 particles=len(s.members), vertices=s.particle.n_vertices))
                del s, a, b, state
    return rows


def profile_coupled_kernels(device="cuda:0", modes=("surface", "interior"), fused_options=(True, False),
                            calls: int = 200, repeats: int = 3, overlap_options=(False, True),
                            shape=COMPARISON_SHAPE, n_vertices: int = 642,
                            launch: LaunchConfig | None = None, case: ParticleCase | None = None) -> list[dict]:
    """Microseconds per launch of each kernel of one coupled step of the comparison scene, each
    replayed ``calls`` times back to back from a CUDA graph (on the CPU: plain replays). The
    repeated launches leave the scene's state meaningless; the solver is discarded afterwards.
    ``overlap_options``: the fused step serial and overlapped (its region and bulk launches);
    ``launch``: the configuration the variants start from (:func:`_variants`; None: the default);
    ``case``: other particles (:func:`comparison_scene`; their title leads the rows' case names).
    Rows: device, case, index, kernel (Warp key), us (median over repeats)."""
    dev = wp.get_device(device)
    name = device_name(dev)
    rows = []
    variants = _variants(dev, fused_options, overlap_options, base=launch)
    for mode in modes:
        for variant in variants:
            s, a, b = comparison_scene(mode, dev, shape, n_vertices, launch=replace(variant, use_graph=False),
                                       case=case)
            fused, overlap = s.launch.fused, s.launch.overlap
            s.run(a, b, 2)  # record the launches of a -> b
            plan = s._plans[next(iter(s._plans))]
            if fused:
                launches = list(plan[0])
                if dev.is_cuda and not overlap:  # for comparison: K4 in its one-thread-per-vertex (CPU) form
                    launches.append(s._fused.move_launch(a, b, False, split=False))
            else:  # spread [+ marking, interior force] | the fluid step (writes u, rho) | interpolate, move
                launches = list(plan[0]) + [c for c in s.fluid._launches.values() if c is not None][:1] \
                    + list(plan[1] or [])
            for idx, launch in enumerate(launches):
                if dev.is_cuda:
                    launch.launch()
                    with wp.ScopedCapture(device=dev) as cap:
                        for _ in range(calls):
                            launch.launch()
                    graph = cap.graph
                    sec = _median_seconds(dev, lambda: wp.capture_launch(graph), 1, repeats)
                else:
                    sec = _median_seconds(dev, launch.launch, calls, repeats)
                label = _variant_label(s.launch)
                title = "" if case is None else f"{case.title}, "
                rows.append(dict(device=name, case=f"{title}{mode}, {label}", index=idx,
                                 kernel=launch.kernel.key, us=sec / calls * 1e6))
            del s, a, b, plan, launches
    return rows


def format_profile_table(rows: list[dict]) -> str:
    head = "| device | case | # | kernel | us / launch |\n|---|---|---:|---|---:|\n"
    return head + "\n".join(f"| {r['device']} | {r['case']} | {r['index']} | `{r['kernel']}` | {r['us']:.2f} |"
                             for r in rows) + "\n"


def format_coupled_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_coupled_benchmark` rows."""
    head = "| device | case | lattice | steps | us / step | MLUPS | / fluid step |\n|---|---|---:|---:|---:|---:|---:|\n"
    lines = []
    for r in rows:
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.3f}x"
        lines.append(f"| {r['device']} | {r['case']} | {r['label']} | {r['steps']} | {r['us_per_step']:.1f} | "
                     f"{r['mlups']:.0f} | {ratio} |")
    return head + "\n".join(lines) + "\n"


def write_report(text: str, out: str) -> None:
    """Print a benchmark's Markdown ``text`` and write it to the path ``out`` (folders made;
    :func:`bead_model.bench.write_report`), then name the file."""
    bead_write_report(text, out)
    print(f"written {out}")


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


def _parse_shape(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"lattice must be NXxNYxNZ, got {text!r}")
    return tuple(int(p) for p in parts)


def main(argv=None) -> int:
    """Command line: ``python -m lbib.bench [--device D] [--sizes 256] [--shapes 120x100x100]
    [--precisions float32 float64 float16] [--steps N] [--grid-stride] [--max-blocks N] [--min-blocks N] [--variants]
    [--coupled|--no-coupled] [--particles CASE ...] [--quick] [--out PATH]``;
    prints the tables and writes them to out/bench/fluid_<device>.md."""
    p = argparse.ArgumentParser(prog="python -m lbib.bench", description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--sizes", type=int, nargs="*", default=None,
                   help="cube edges (default 32 64 on cpu, 256 on cuda)")
    p.add_argument("--shapes", type=_parse_shape, nargs="*", default=None,
                   help="further lattices NXxNYxNZ (default: the comparison lattice 120x100x100 on cuda)")
    p.add_argument("--precisions", nargs="+", default=list(DEFAULT_PRECISIONS), choices=sorted(PRECISIONS),
                   help="float16: float16 storage of the populations, float32 arithmetic (76 B/cell/step)")
    p.add_argument("--steps", type=int, default=None, help="timed steps per repeat (default: calibrated)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats, median reported (default 5 on cuda)")
    p.add_argument("--collision", default=BENCH_COLLISION, choices=sorted(COLLISIONS))
    p.add_argument("--block-dim", type=int, default=256, help="CUDA threads per block of the step")
    p.add_argument("--grid-stride", action="store_true", help="Warp's grid-stride launch instead of the lean one")
    p.add_argument("--max-blocks", type=int, default=None, metavar="N",
                   help="cap the step's launch at N CUDA blocks (a persistent grid; implies --grid-stride; "
                        "ignored by Warp on the cpu)")
    p.add_argument("--min-blocks", type=int, default=None, metavar="N",
                   help="CUDA launch bounds of the fluid step: N blocks of --block-dim threads per SM must fit "
                        "(caps the registers at 65536 / (N * block-dim); may spill; ignored on the cpu)")
    p.add_argument("--sweep", default="alternate", choices=list(SWEEPS),
                   help="node order of the stream-collide launches (alternate: every other step of the "
                        "ping-pong pair runs from the last node down, starting on what is still in L2)")
    p.add_argument("--pdl", action="store_true",
                   help="also time each fluid case in the other form: with its graph's steps joined by "
                        "programmatic edges (programmatic dependent launch: the next step's launch overlaps this "
                        "one's tail; the default on sm_90 and newer) or without; with --coupled also the fused "
                        "coupled steps with such edges into their fluid launch")
    p.add_argument("--variants", action="store_true",
                   help="also time block sizes 128/512, the grid-stride launch and (on cuda) the grid-stride "
                        "launch on 4 and 8 blocks per SM (for each precision)")
    p.add_argument("--coupled", dest="coupled", action="store_true", default=None,
                   help="time the coupled IBM step of the comparison scene (default on cuda)")
    p.add_argument("--no-coupled", dest="coupled", action="store_false")
    p.add_argument("--particles", nargs="+", default=None, choices=sorted(CASES), metavar="CASE",
                   help="time the coupled step with these particles instead of the comparison capsule (implies "
                        "--coupled): " + ", ".join(sorted(CASES)) + " (lbib.bench_cases); with --quick each "
                        "shrunk to 24x20x22, 42-vertex capsules, a 162-vertex cell, at most two particles")
    p.add_argument("--profile", action="store_true", help="with --coupled: time each kernel of the coupled step")
    p.add_argument("--out", default=None, help="markdown output (default out/bench/fluid_<device>.md)")
    p.add_argument("--quick", action="store_true", help="small sizes, about 0.2 s per case")
    args = p.parse_args(argv)
    wp.init()
    dev = wp.get_device(args.device)
    if args.quick:
        sizes = args.sizes if args.sizes is not None else ([64, 128] if dev.is_cuda else [16, 32])
    else:
        sizes = args.sizes if args.sizes is not None else ([256] if dev.is_cuda else [32, 64])
    shapes = args.shapes if args.shapes is not None else ([COMPARISON_SHAPE] if dev.is_cuda and not args.quick else [])
    if not sizes and not shapes:
        p.error("--sizes/--shapes: no lattice to time (name at least one)")
    for n in sizes:
        if n < 2 or n % 2:
            p.error(f"--sizes: each size must be even and >= 2, got {n}")
    for s in shapes:
        if s[0] < 2 or s[0] % 2 or min(s) < 1:
            p.error(f"--shapes: nx must be even and >= 2, got {s}")
    if args.max_blocks is not None and not 1 <= args.max_blocks <= MAX_BLOCKS_LIMIT:
        p.error(f"--max-blocks: must be an int in [1, 2**31 - 1], got {args.max_blocks}")
    if args.block_dim < 32 or args.block_dim > 1024 or args.block_dim % 32:
        p.error(f"--block-dim: must be a multiple of 32 in [32, 1024], got {args.block_dim}")
    if args.min_blocks is not None and not (1 <= args.min_blocks <= 32 and args.min_blocks * args.block_dim <= 2048):
        p.error(f"--min-blocks: must be an int >= 1 with min-blocks * block-dim <= 2048 threads per SM, "
                f"got {args.min_blocks} with --block-dim {args.block_dim}")
    if args.particles is not None and args.coupled is False:
        p.error(f"--particles {' '.join(args.particles)} times the coupled step: drop --no-coupled")
    coupled = args.particles is not None or (dev.is_cuda if args.coupled is None else args.coupled)
    cases = None
    if args.particles is not None:
        cases = [quick_case(get_case(c)) if args.quick else get_case(c) for c in args.particles]
    target = 0.2 if args.quick else 1.0
    t_start = time.time()
    copy_bw = measure_copy_bandwidth(dev)
    lean = not args.grid_stride and args.max_blocks is None
    base = LaunchConfig(block_dim=args.block_dim, lean=lean, max_blocks=args.max_blocks, sweep=args.sweep,
                        min_blocks=args.min_blocks)
    rows = run_fluid_benchmark(dev, sizes, args.precisions, args.steps, collision=args.collision, copy_bandwidth=copy_bw,
                               target_seconds=target, shapes=shapes, repeats=args.repeats, launch=base)
    if args.pdl:
        rows += run_fluid_benchmark(dev, sizes, args.precisions, args.steps, collision=args.collision,
                                    copy_bandwidth=copy_bw, target_seconds=target, shapes=shapes,
                                    repeats=args.repeats, launch=replace(base, pdl=not default_pdl(dev)))
    if args.variants:
        other = "forward" if args.sweep == "alternate" else "alternate"
        variants = [(128, True, GRAPH_PAIRS, None, args.sweep), (512, True, GRAPH_PAIRS, None, args.sweep),
                    (256, False, GRAPH_PAIRS, None, args.sweep), (256, True, 1, None, args.sweep),
                    (256, True, GRAPH_PAIRS, None, other)]
        variants += [(256, False, GRAPH_PAIRS, k * n_sm, args.sweep) for k in PERSISTENT_BLOCKS_PER_SM
                     for n_sm in [_sm_count(dev)] if n_sm > 0]
        for bd, ln, gp, mb, sw in variants:
            if (bd, ln, gp, mb, sw) == (args.block_dim, lean, GRAPH_PAIRS, args.max_blocks, args.sweep):
                continue
            rows += run_fluid_benchmark(dev, sizes, args.precisions, args.steps, collision=args.collision,
                                        copy_bandwidth=copy_bw, target_seconds=target, shapes=shapes,
                                        repeats=args.repeats, launch=LaunchConfig(block_dim=bd, lean=ln, graph_pairs=gp,
                                                                                  max_blocks=mb, sweep=sw))
    table = format_table(rows)
    name = device_name(dev)
    cmd = "python -m lbib.bench " + " ".join(argv if argv is not None else __import__("sys").argv[1:])
    header = (
        f"# lbib benchmark on {name}\n\n"
        f"Date: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; Warp {wp.__version__}; command: "
        f"`{cmd.strip()}`.\n"
        f"Copy bandwidth (device-to-device, read + write, best of 10): {copy_bw / 1e9:.1f} GB/s. Poiseuille channel, "
        f"{args.collision.upper()}, walls at x = +-nx/2, two lattices; MLUPS = median of {rows[0]['repeats']} "
        f"repeats of CUDA-graph replays ({2 * GRAPH_PAIRS} steps per graph on CUDA; the coupled step likewise, "
        f"IBMSolver.run), device events. Precision float16: the populations stored in float16 (shifted by "
        f"their weights, scaled by 2^15), float32 arithmetic, 76 B/cell/step.\n\n"
    )
    text = header + "## Fluid step\n\n" + table
    if coupled:
        crows = run_coupled_benchmark(dev, repeats=args.repeats, target_seconds=target, steps=args.steps,
                                      pdl=args.pdl, launch=LaunchConfig(sweep=args.sweep), particles=cases)
        if cases is None:
            text += ("\n## Coupled LBM + IBM step (comparison scene: 120x100x100, BGK float32, walls, Poiseuille "
                     "force, 642-vertex capsule, 4-point kernel)\n\n")
        else:
            text += ("\n## Coupled LBM + IBM step, particle cases (the comparison scene's channel: BGK float32, "
                     "walls, Poiseuille force, 4-point kernel; lbib.bench_cases)\n\n"
                     + "".join(f"- `{c.name}`: {c.title} vertices ({c.total_vertices} in all) in "
                               f"{_shape_label(c.shape)}\n" for c in cases) + "\n")
        text += format_coupled_table(crows)
        if args.profile:
            prow = []
            for case in cases or [None]:
                prow += profile_coupled_kernels(dev, launch=LaunchConfig(sweep=args.sweep), case=case)
            text += ("\n### Kernels of one coupled step, each replayed back to back (graph; the reference "
                     "step's memset of the force field and its particle-term launches are not in this list)\n\n"
                     + format_profile_table(prow))
    text += f"\nTotal benchmark time {time.time() - t_start:.0f} s.\n"
    write_report(text, args.out or os.path.join("out", "bench", f"fluid_{_slug(name)}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
