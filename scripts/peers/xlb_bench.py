#!/usr/bin/env python3
"""MLUPS of XLB 0.3.1's Warp stepper (D3Q19, BGK, float32, periodic box), to set beside lbib's bench.

XLB 0.3.1 imports jax, matplotlib, pyvista and trimesh at import time and uses ``wp.vec``, ``wp.mat``
and ``warp.utils.ScopedTimer``, which Warp 1.19 no longer exports. Its Warp path needs none of jax
and pyvista at run time, so before ``import xlb`` this script puts into ``sys.modules``
(through a meta-path finder, for this process only):

- a stub ``jax`` (and every ``jax.*`` submodule): ``jax.jit`` returns the function it decorates,
  ``jax.config.update`` does nothing, ``jax.numpy`` is numpy; any other name is a stand-in object
  whose calls are counted (the report says how many happened after the import: 0 means the timed
  path never touched jax);
- a stub ``pyvista``, and stubs for ``trimesh`` and ``matplotlib`` only where the real ones do not
  import;
- ``wp.vec = wp.types.vector``, ``wp.mat = wp.types.matrix``, ``warp.utils.ScopedTimer =
  wp.ScopedTimer``, each only where missing.

What it times, per lattice (after a warm-up that compiles the kernels): XLB's
``IncompressibleNavierStokesStepper(grid, boundary_conditions=[], collision_type="BGK")`` with
``PrecisionPolicy.FP32FP32`` (pull streaming, periodic wrap in the kernel, no boundary conditions),
omega = 1/0.8, from the equilibrium of a shear wave, as the median of ``--repeats`` repeats with
device events (a host clock after a device synchronisation on the CPU) of:

- ``graph``: a CUDA graph of ``--graph-steps`` stepper calls captured with ``wp.ScopedCapture``
  (lbib's method), Warp's default launch (block 256);
- ``loop``: the plain Python loop of stepper calls, as XLB's examples/performance/mlups_3d.py runs it
  (XLB's operator dispatch on the host every step);
- ``graph128``: the stepper's Warp kernel launched directly with ``block_dim=128``, captured likewise.

MLUPS = cells x steps / seconds / 1e6; "GB/s" counts 152 B per cell and step (19 float32 loads + 19
stores, lbib's count; XLB's kernel also reads a uint8 boundary id and 19 bytes of missing-mask per
cell). A shear-wave check (32^3, decay rate against nu k^2, mass) runs first on the same device.

The benchmark runs in a child process; this process stops it after ``--seconds`` and writes a row
with the exact reason for every case that did not finish (import error, time limit, crash).

    python3 scripts/peers/xlb_bench.py --device cpu --shapes 32x32x32 --out /tmp/xlb_cpu.md
    python3 scripts/peers/xlb_bench.py --device cuda:0 --shapes 256x256x256 120x100x100 --out $OUT/xlb.md
"""
from __future__ import annotations

import argparse
import datetime as _dt
import importlib.abc
import importlib.machinery
import importlib.util
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
import types

PEER = "XLB"
BYTES_PER_CELL = 152
TAU = 0.8
OMEGA = 1.0 / TAU
COLUMNS = ("peer", "version", "device", "lattice", "precision", "collision", "block / launch", "steps timed",
           "MLUPS", "GB/s (152 B/cell)", "note")
LAUNCHES = {
    "graph": "Warp default launch (block 256); CUDA graph of {n} stepper calls",
    "loop": "Warp default launch (block 256); Python loop of stepper calls (XLB's mlups_3d.py way)",
    "graph128": "block_dim=128, stepper kernel launched directly; CUDA graph of {n} steps",
}


# ------------------------------------------------------------------------------------------------
# compatibility: stub modules for jax / pyvista (/ trimesh / matplotlib), Warp names
# ------------------------------------------------------------------------------------------------
STUB_CALLS: list[str] = []


class _StandIn:
    """What a stub module hands out for any name: callable, subscriptable, attribute-rich; calls are
    recorded in STUB_CALLS (and answered with another stand-in)."""

    def __init__(self, name):
        object.__setattr__(self, "_name", name)

    def __getattr__(self, attr):
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)
        return _StandIn(f"{self._name}.{attr}")

    def __call__(self, *args, **kwargs):
        STUB_CALLS.append(self._name)
        return _StandIn(f"{self._name}()")

    def __getitem__(self, key):
        return _StandIn(f"{self._name}[...]")

    def __repr__(self):
        return f"<stub {self._name}>"


def _jit(fun=None, *args, **kwargs):
    """jax.jit stand-in: the decorated function itself (``@jit`` and ``partial(jit, ...)`` alike)."""
    if fun is None or not callable(fun):
        return lambda f: f
    return fun


class _StubModule(types.ModuleType):
    def __getattr__(self, attr):
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)
        return _StandIn(f"{self.__name__}.{attr}")


class _NumpyModule(types.ModuleType):
    """jax.numpy stand-in: numpy (dtypes and array constructors are all XLB's Warp path reads)."""

    def __getattr__(self, attr):
        import numpy

        return getattr(numpy, attr)


class _StubFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self, roots):
        self.roots = set(roots)

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.roots:
            return importlib.machinery.ModuleSpec(name, self, is_package=True)
        return None

    def create_module(self, spec):
        module = (_NumpyModule if spec.name == "jax.numpy" else _StubModule)(spec.name)
        module.__path__ = []
        module.__stub__ = True
        if spec.name == "jax":
            module.jit = _jit
            module.config = types.SimpleNamespace(update=lambda *a, **k: None)
            module.__version__ = "0.0-stub"
        return module

    def exec_module(self, module):
        pass


def install_compat() -> dict:
    """Stub modules and Warp shims; returns what was done (for the report)."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    stubbed = ["jax", "pyvista"]
    for name in ("trimesh", "matplotlib"):
        try:
            __import__(name)
            if name == "matplotlib":
                import matplotlib.pylab  # noqa: F401  (what XLB imports)
        except Exception:  # noqa: BLE001 - any failure: stub it
            for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
                del sys.modules[key]
            stubbed.append(name)
    for key in [k for k in sys.modules if k.split(".")[0] in stubbed]:
        del sys.modules[key]
    sys.meta_path.insert(0, _StubFinder(stubbed))
    import warp as wp
    import warp.utils

    shims = []
    if not hasattr(wp, "vec"):
        wp.vec = wp.types.vector
        shims.append("wp.vec = wp.types.vector")
    if not hasattr(wp, "mat"):
        wp.mat = wp.types.matrix
        shims.append("wp.mat = wp.types.matrix")
    if not hasattr(warp.utils, "ScopedTimer"):
        warp.utils.ScopedTimer = wp.ScopedTimer
        shims.append("warp.utils.ScopedTimer = wp.ScopedTimer")
    return dict(stubbed=stubbed, shims=shims)


# ------------------------------------------------------------------------------------------------
# plan, table, supervision (the parent process imports neither warp nor xlb)
# ------------------------------------------------------------------------------------------------
def parse_shape(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"lattice must be NXxNYxNZ, got {text!r}")
    return tuple(int(p) for p in parts)


def label(shape) -> str:
    nx, ny, nz = shape
    return f"{nx}^3" if nx == ny == nz else f"{nx}x{ny}x{nz}"


def is_cuda(device: str) -> bool:
    return device.startswith("cuda")


def plan(args) -> list[dict]:
    return [dict(key=f"{label(s)}|{launch}", shape=s, launch=launch) for s in args.shapes for launch in args.launches]


def launch_text(case, graph_steps, device="cuda") -> str:
    text = LAUNCHES[case["launch"]].format(n=graph_steps)
    return text if is_cuda(device) else text.replace("CUDA graph", "Warp CPU capture")


def row_cells(row: dict) -> list[str]:
    mlups = row.get("mlups")
    return [row.get("peer", PEER), row.get("version", ""), row.get("device", ""), row.get("lattice", ""),
            row.get("precision", "float32"), row.get("collision", "BGK"), row.get("launch", ""),
            str(row.get("steps", "")) if row.get("steps") else "-",
            f"{mlups:.1f}" if isinstance(mlups, (int, float)) else "-",
            f"{row['gbs']:.1f}" if isinstance(row.get("gbs"), (int, float)) else "-",
            row.get("note", "").replace("|", "/").replace("\n", " ")]


def md_row(row: dict) -> str:
    return "| " + " | ".join(row_cells(row)) + " |"


def table_head() -> str:
    return "| " + " | ".join(COLUMNS) + " |\n" + "|" + "---|" * len(COLUMNS)


def write_table(path, header_lines, rows, extra_lines=()):
    if not path:
        return
    text = "\n".join(header_lines) + "\n\n" + table_head() + "\n"
    text += "\n".join(md_row(r) for r in rows) + "\n"
    if extra_lines:
        text += "\n" + "\n".join(extra_lines) + "\n"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def header(args) -> list[str]:
    return [f"# {PEER} Warp stepper (D3Q19, BGK) on {args.device}", "",
            f"Date: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; command: "
            f"`python3 {' '.join(sys.argv)}`; host {platform.node()}, Python {platform.python_version()}.",
            "IncompressibleNavierStokesStepper, no boundary conditions (periodic box), PrecisionPolicy.FP32FP32, "
            f"omega = 1/{TAU}, shear-wave start; MLUPS = median of {args.repeats} repeats after warm-up and "
            "calibration, device events (host clock on the CPU). jax/pyvista are stubs (see the notes)."]


def read_events(path) -> list[dict]:
    events = []
    try:
        with open(path) as fh:
            for line in fh:
                line = line.strip()
                if line:
                    try:
                        events.append(json.loads(line))
                    except json.JSONDecodeError:
                        pass
    except OSError:
        pass
    return events


def supervise(args, argv) -> int:
    """Run the benchmark in a child process, stop it after ``args.seconds``, write every row."""
    fd, results = tempfile.mkstemp(prefix=f"{PEER.lower()}_bench_", suffix=".jsonl")
    os.close(fd)
    cmd = [sys.executable, os.path.abspath(__file__), *argv, "--child", "--results", results]
    t0 = time.time()
    proc = subprocess.Popen(cmd, start_new_session=True)
    reason_all = None
    try:
        rc = proc.wait(timeout=args.seconds)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            proc.kill()
        proc.wait()
        rc, reason_all = None, f"time limit: stopped after {args.seconds:.0f} s"
    except KeyboardInterrupt:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        rc, reason_all = None, "interrupted"
    events = read_events(results)
    os.unlink(results)
    rows = {e["key"]: e for e in events if e.get("kind") == "row"}
    info = [e for e in events if e.get("kind") == "info"]
    fatal = [e for e in events if e.get("kind") == "fatal"]
    stages = [e for e in events if e.get("kind") == "stage"]
    version = next((e.get("version") for e in info if e.get("version")), "")
    device_name = next((e.get("device_name") for e in info if e.get("device_name")), args.device)
    if reason_all is None and rc not in (0, None):
        reason_all = f"benchmark process ended with status {rc}" + (" (killed by a signal)" if rc < 0 else "")
    if fatal:
        reason_all = fatal[-1]["reason"]
    out_rows = []
    for case in plan(args):
        if case["key"] in rows:
            out_rows.append(rows[case["key"]])
            continue
        why = reason_all or "not run"
        if stages and reason_all and not fatal:
            why += f" (during: {stages[-1]['stage']})"
        out_rows.append(dict(peer=PEER, version=version, device=device_name, lattice=label(case["shape"]),
                             launch=launch_text(case, args.graph_steps, args.device), note="FAILED: " + why))
    extra = [e["text"] for e in info if e.get("text")]
    extra.append(f"Wall time of the {PEER} benchmark: {time.time() - t0:.0f} s (limit {args.seconds:.0f} s).")
    write_table(args.out, header(args), out_rows, extra)
    print(f"\n## {PEER} results ({args.device})\n")
    print(table_head())
    for r in out_rows:
        print(md_row(r))
    print()
    for line in extra:
        print(line)
    if args.out:
        print(f"written {args.out}")
    return 0 if all(isinstance(r.get("mlups"), (int, float)) for r in out_rows) else 1


# ------------------------------------------------------------------------------------------------
# the benchmark itself (child process)
# ------------------------------------------------------------------------------------------------
class Reporter:
    def __init__(self, path, args):
        self.path, self.args, self.rows, self.extra = path, args, [], []

    def emit(self, **event):
        with open(self.path, "a") as fh:
            fh.write(json.dumps(event, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def stage(self, text):
        print(f"[{PEER}] {text}", flush=True)
        self.emit(kind="stage", stage=text)

    def info(self, text=None, **kw):
        if text:
            print(f"[{PEER}] {text}", flush=True)
            self.extra.append(text)
        self.emit(kind="info", text=text, **kw)

    def row(self, key, **row):
        row.setdefault("peer", PEER)
        self.rows.append(row)
        print(md_row(row), flush=True)
        self.emit(kind="row", key=key, **row)
        write_table(self.args.out, header(self.args), self.rows, self.extra)


class Timer:
    """Seconds of the work issued by ``calls`` calls: device events on CUDA, host clock on the CPU."""

    def __init__(self, wp, device):
        self.wp, self.dev = wp, wp.get_device(device)
        if self.dev.is_cuda:
            self.e0 = wp.Event(self.dev, enable_timing=True)
            self.e1 = wp.Event(self.dev, enable_timing=True)

    def seconds(self, work, calls: int) -> float:
        wp = self.wp
        if self.dev.is_cuda:
            wp.record_event(self.e0)
            for _ in range(calls):
                work()
            wp.record_event(self.e1)
            return wp.get_event_elapsed_time(self.e0, self.e1, synchronize=True) / 1e3
        wp.synchronize_device(self.dev)
        t0 = time.perf_counter()
        for _ in range(calls):
            work()
        wp.synchronize_device(self.dev)
        return time.perf_counter() - t0


def measure(timer: Timer, work, target: float, repeats: int, deadline: float):
    """Warm-up, calibration to ``target`` seconds per repeat, median of ``repeats`` repeats (fewer calls
    per repeat where the time left before ``deadline`` would not hold them)."""
    work()
    timer.wp.synchronize_device(timer.dev)
    calls = 1
    while True:
        t = timer.seconds(work, calls)
        if t >= 0.1 * target or calls >= 1 << 16:
            break
        calls *= 4
    per_call = max(t / calls, 1e-9)
    calls = max(1, min(1 << 16, int(target / per_call)))
    left = deadline - time.time()
    if repeats * calls * per_call > 0.8 * left:
        calls = max(1, int(0.8 * left / (repeats * per_call)))
    times = [timer.seconds(work, calls) for _ in range(repeats)]
    return calls, statistics.median(times), times


class XLBCase:
    """One lattice: grid, stepper, the two population fields and the masks, started from a shear wave."""

    def __init__(self, xlb_mod, wp, np, shape, device, amplitude=0.01):
        from xlb.compute_backend import ComputeBackend
        from xlb.grid import grid_factory
        from xlb.helper import initialize_eq
        from xlb.operator.stepper import IncompressibleNavierStokesStepper
        from xlb.precision_policy import Precision

        self.wp, self.np, self.shape, self.device = wp, np, shape, device
        nx, ny, nz = shape
        self.grid = grid_factory(shape, compute_backend=ComputeBackend.WARP)
        self.stepper = IncompressibleNavierStokesStepper(grid=self.grid, boundary_conditions=[], collision_type="BGK")
        self.f0, self.f1, self.bc_mask, self.missing_mask = self.stepper.prepare_fields()
        vs = self.stepper.velocity_set
        self.c = np.array(vs._c)  # (3, 19)
        u = np.zeros((3, nx, ny, nz), dtype=np.float32)
        u[0] = (amplitude * np.sin(2.0 * math.pi * np.arange(ny) / ny)).astype(np.float32)[None, :, None]
        rho = self.grid.create_field(cardinality=1, fill_value=1.0, dtype=Precision.FP32)
        u_wp = wp.array(u, dtype=wp.float32, device=device)
        self.f0 = initialize_eq(self.f0, self.grid, vs, self.stepper.precision_policy, ComputeBackend.WARP,
                                rho=rho, u=u_wp)
        wp.copy(self.f1, self.f0)
        wp.synchronize_device(device)
        del rho, u_wp, u
        self.t = 0

    def step_pair(self):
        s = self.stepper
        s(self.f0, self.f1, self.bc_mask, self.missing_mask, OMEGA, self.t)
        s(self.f1, self.f0, self.bc_mask, self.missing_mask, OMEGA, self.t + 1)
        self.t += 2

    def kernel_pair(self, block_dim):
        wp, s = self.wp, self.stepper
        dim = self.f0.shape[1:]
        wp.launch(s.warp_kernel, dim=dim, inputs=[self.f0, self.f1, self.bc_mask, self.missing_mask, OMEGA, 0],
                  block_dim=block_dim)
        wp.launch(s.warp_kernel, dim=dim, inputs=[self.f1, self.f0, self.bc_mask, self.missing_mask, OMEGA, 1],
                  block_dim=block_dim)

    def work(self, launch: str, graph_steps: int):
        """A callable advancing f0 -> f1 -> f0 ``graph_steps // 2`` times, and the steps it makes."""
        wp = self.wp
        pairs = max(1, graph_steps // 2)
        if launch == "graph128":
            one = lambda: self.kernel_pair(128)  # noqa: E731
        else:
            one = self.step_pair

        def loop():
            for _ in range(pairs):
                one()

        if launch == "loop":
            return loop, 2 * pairs
        one()  # load the module, resolve the overloads
        wp.synchronize_device(self.device)
        with wp.ScopedCapture(device=self.device) as capture:
            loop()
        graph = capture.graph
        return (lambda: wp.capture_launch(graph)), 2 * pairs

    def populations(self):
        return self.f0.numpy()

    def mass(self) -> float:
        return float(self.populations().sum(dtype=self.np.float64))

    def shear_amplitude(self) -> float:
        np = self.np
        f = self.populations().astype(np.float64)  # (19, nx, ny, nz)
        rho = f.sum(axis=0)
        ux = np.tensordot(self.c[0].astype(np.float64), f, axes=(0, 0)) / rho
        ny = self.shape[1]
        prof = ux.mean(axis=(0, 2))
        return float((prof * np.sin(2.0 * math.pi * np.arange(ny) / ny)).sum() * 2.0 / ny)


def shear_check(xlb_mod, wp, np, device, rep: Reporter):
    case = XLBCase(xlb_mod, wp, np, (32, 32, 32), device)
    m0 = case.mass()
    for _ in range(10):
        case.step_pair()
    wp.synchronize_device(device)
    a1 = case.shear_amplitude()
    t0 = time.perf_counter()
    for _ in range(100):
        case.step_pair()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    a2 = case.shear_amplitude()
    m1 = case.mass()
    nu = (1.0 / OMEGA - 0.5) / 3.0
    k = 2.0 * math.pi / 32
    rate = math.log(a1 / a2) / 200.0 if a1 > 0 and a2 > 0 else float("nan")
    rel = rate / (nu * k * k) - 1.0
    ok = abs(rel) < 0.02 and abs(m1 - m0) < 1e-4 * abs(m0) and math.isfinite(m1)
    rep.info(f"shear-wave check on {device} (32^3, omega = {OMEGA:g}, steps 20..220): decay rate / (nu k^2) - 1 = "
             f"{rel:+.2e}, mass change {m1 - m0:+.2e} (of {m0:.1f}); 200 steps in {wall:.3f} s host wall "
             f"-> {'PASS' if ok else 'FAIL'}", check=device, ok=ok, rel=rel)
    del case
    return ok


def child_main(args) -> int:
    rep = Reporter(args.results, args)
    deadline = time.time() + max(1.0, args.seconds - 5.0)
    rep.stage("stub modules and Warp shims, import warp and xlb")
    try:
        compat = install_compat()
        import numpy as np
        import warp as wp

        import xlb
    except Exception as exc:  # noqa: BLE001 - the reason is the result
        traceback.print_exc()
        last = traceback.extract_tb(exc.__traceback__)[-1]
        rep.emit(kind="fatal", reason=f"import xlb failed: {type(exc).__name__}: {exc} "
                                      f"(at {os.path.basename(last.filename)}:{last.lineno})")
        return 2
    n_import_calls = len(STUB_CALLS)
    version = f"XLB {getattr(xlb, '__version__', '?')}, warp {wp.__version__}"
    rep.info(f"{version}; numpy {np.__version__}; stubbed modules: {', '.join(compat['stubbed'])}; "
             f"Warp shims: {'; '.join(compat['shims']) or 'none needed'}; stub calls during import: {n_import_calls}",
             version=version)
    try:
        from xlb.compute_backend import ComputeBackend
        from xlb.precision_policy import PrecisionPolicy

        pp = PrecisionPolicy.FP32FP32
        xlb.init(velocity_set=xlb.velocity_set.D3Q19(precision_policy=pp, compute_backend=ComputeBackend.WARP),
                 default_backend=ComputeBackend.WARP, default_precision_policy=pp)
        wp.set_device(args.device)
        dev = wp.get_device(args.device)
        name = dev.name if dev.is_cuda else "CPU " + (_cpu_model() or platform.machine())
    except Exception as exc:  # noqa: BLE001
        traceback.print_exc()
        rep.emit(kind="fatal", reason=f"xlb.init / device {args.device}: {type(exc).__name__}: {exc}")
        return 2
    rep.info(f"device {name}", device_name=name)
    if args.check:
        rep.stage("shear-wave check (32^3)")
        try:
            shear_check(xlb, wp, np, args.device, rep)
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            rep.info(f"shear-wave check FAILED to run: {type(exc).__name__}: {exc}")
    timer = Timer(wp, args.device)
    current = None
    for case in plan(args):
        shape, launch = case["shape"], case["launch"]
        common = dict(version=version, device=name, lattice=label(shape), precision="float32", collision="BGK",
                      launch=launch_text(case, args.graph_steps, args.device))
        if time.time() > deadline:
            rep.row(case["key"], **common, note=f"FAILED: time limit ({args.seconds:.0f} s) reached before this case")
            continue
        try:
            if current is None or current.shape != shape:
                current = None
                rep.stage(f"set up {label(shape)} (fields, masks, shear-wave equilibrium)")
                t0 = time.time()
                current = XLBCase(xlb, wp, np, shape, args.device)
                rep.info(f"{label(shape)}: stepper and fields set up in {time.time() - t0:.1f} s")
            rep.stage(f"time {label(shape)} {launch}")
            calls_before = len(STUB_CALLS)
            m0 = current.mass()
            work, steps_per_call = current.work(launch, args.graph_steps)
            calls, sec, times = measure(timer, work, args.case_seconds, args.repeats, deadline)
            wp.synchronize_device(args.device)
            m1 = current.mass()
            cells = shape[0] * shape[1] * shape[2]
            steps = calls * steps_per_call
            mlups = cells * steps / sec / 1e6
            spread = (max(times) - min(times)) / sec if sec > 0 else 0.0
            stub_calls = len(STUB_CALLS) - calls_before
            note = (f"{1e6 * sec / steps:.1f} us/step; repeats spread {100 * spread:.1f} %; mass change "
                    f"{m1 - m0:+.1e} of {m0:.3g}{'' if math.isfinite(m1) else ' NON-FINITE'}; jax stub calls {stub_calls}")
            rep.row(case["key"], **common, steps=steps, mlups=mlups, gbs=mlups * 1e6 * BYTES_PER_CELL / 1e9, note=note)
            del work
        except Exception as exc:  # noqa: BLE001 - the reason is the result
            traceback.print_exc()
            rep.row(case["key"], **common, note=f"FAILED: {type(exc).__name__}: {' '.join(str(exc).split())}"[:400])
    return 0


def _cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu", help="cpu or cuda:N")
    p.add_argument("--shapes", type=parse_shape, nargs="+", default=None,
                   help="lattices NXxNYxNZ (default 256x256x256 120x100x100 on cuda, 32x32x32 on cpu)")
    p.add_argument("--launches", nargs="+", default=None, choices=sorted(LAUNCHES),
                   help="launch modes (default graph loop graph128 on cuda, loop on cpu; on the cpu a 'graph' is "
                        "Warp's CPU capture)")
    p.add_argument("--graph-steps", type=int, default=16, help="steps per graph (and per timed call), even")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats (default 5 on cuda, 3 on cpu)")
    p.add_argument("--case-seconds", type=float, default=None, help="seconds per repeat (default 0.3 cuda, 0.5 cpu)")
    p.add_argument("--no-check", dest="check", action="store_false", help="skip the shear-wave check")
    p.add_argument("--seconds", type=float, default=120.0, help="time limit of the whole benchmark")
    p.add_argument("--out", default=None, help="markdown output")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--results", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    cuda = is_cuda(args.device)
    if args.shapes is None:
        args.shapes = [(256, 256, 256), (120, 100, 100)] if cuda else [(32, 32, 32)]
    if args.launches is None:
        args.launches = ["graph", "loop", "graph128"] if cuda else ["loop"]
    if args.repeats is None:
        args.repeats = 5 if cuda else 3
    if args.case_seconds is None:
        args.case_seconds = 0.3 if cuda else 0.5
    args.graph_steps = max(2, args.graph_steps + args.graph_steps % 2)
    if args.child:
        return child_main(args)
    return supervise(args, argv)


if __name__ == "__main__":
    raise SystemExit(main())
