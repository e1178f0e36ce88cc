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

    python3 benchmarks/xlb_bench.py --device cpu --shapes 32x32x32 --out /tmp/xlb_cpu.md
    python3 benchmarks/xlb_bench.py --device cuda:0 --shapes 256x256x256 120x100x100 --out out/peers/xlb.md
"""
from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import math
import os
import sys
import time
import traceback
import types

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peerbench as pb  # noqa: E402  (benchmarks/peerbench.py: table, child process, timing, check, arguments)
from peerbench import OMEGA, TAU, is_cuda, label  # noqa: E402

NAME = "XLB"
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
# plan, table (the parent process imports neither warp nor xlb)
# ------------------------------------------------------------------------------------------------
def plan(args) -> list[dict]:
    return [dict(key=f"{label(s)}|{launch}", shape=s, launch=launch) for s in args.shapes for launch in args.launches]


def launch_text(case, graph_steps, device="cuda") -> str:
    text = LAUNCHES[case["launch"]].format(n=graph_steps)
    return text if is_cuda(device) else text.replace("CUDA graph", "Warp CPU capture")


def header(args) -> list[str]:
    return pb.header_lines(args, f"# {NAME} Warp stepper (D3Q19, BGK) on {args.device}",
                           "IncompressibleNavierStokesStepper, no boundary conditions (periodic box), "
                           f"PrecisionPolicy.FP32FP32, omega = 1/{TAU}, shear-wave start", "device",
                           " jax/pyvista are stubs (see the notes).")


PEER = pb.Peer(NAME, __file__, header, plan, collision="BGK", console_rule=True,
               failed_row=lambda args, case: dict(launch=launch_text(case, args.graph_steps, args.device)))


# ------------------------------------------------------------------------------------------------
# the benchmark itself (child process)
# ------------------------------------------------------------------------------------------------
class Timer(pb.Clock):
    """Seconds of the work issued by ``calls`` calls: device events on CUDA, host clock on the CPU."""

    def __init__(self, wp, device):
        self.wp, self.dev = wp, wp.get_device(device)
        self.events = self.dev.is_cuda
        if self.dev.is_cuda:
            self.e0 = wp.Event(self.dev, enable_timing=True)
            self.e1 = wp.Event(self.dev, enable_timing=True)

    def sync(self):
        self.wp.synchronize_device(self.dev)

    def start(self):
        self.wp.record_event(self.e0)

    def stop(self) -> float:
        self.wp.record_event(self.e1)
        return self.wp.get_event_elapsed_time(self.e0, self.e1, synchronize=True)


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
        return pb.sine_mode(np, prof, ny)


def shear_check(xlb_mod, wp, np, device, rep: pb.Reporter):
    case = XLBCase(xlb_mod, wp, np, pb.SHEAR_SHAPE, device)
    return pb.shear_check(rep, f"on {device}", device, case.step_pair, lambda: wp.synchronize_device(device),
                          case.shear_amplitude, case.mass, mass_tolerance=lambda m0: 1e-4 * abs(m0),
                          mass_of=lambda m0: f"{m0:.1f}")


def child_main(args) -> int:
    rep = pb.Reporter(PEER, args.results, args)
    deadline = pb.deadline_of(args)
    rep.stage("stub modules and Warp shims, import warp and xlb")
    try:
        compat = install_compat()
        import numpy as np
        import warp as wp

        import xlb
    except Exception as exc:  # noqa: BLE001 - the reason is the result
        traceback.print_exc()
        last = traceback.extract_tb(exc.__traceback__)[-1]
        rep.fatal(f"import xlb failed: {type(exc).__name__}: {exc} "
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
        name = dev.name if dev.is_cuda else pb.cpu_name()
    except Exception as exc:  # noqa: BLE001
        traceback.print_exc()
        rep.fatal(f"xlb.init / device {args.device}: {type(exc).__name__}: {exc}")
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
    current = None  # the XLBCase of the last lattice (the launches of one lattice share it)

    def fields(case):
        return dict(version=version, device=name, lattice=label(case["shape"]), precision="float32", collision="BGK",
                    launch=launch_text(case, args.graph_steps, args.device))

    def run(case, common):
        nonlocal current
        shape, launch = case["shape"], case["launch"]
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
        calls, sec, times = pb.measure(timer, work, args.case_seconds, args.repeats, deadline)
        wp.synchronize_device(args.device)
        m1 = current.mass()
        cols, note = pb.rates(shape, calls, steps_per_call, sec, times)
        stub_calls = len(STUB_CALLS) - calls_before
        rep.row(case["key"], **common, **cols,
                note=f"{note}; {pb.mass_note(m0, m1, f' of {m0:.3g}')}; jax stub calls {stub_calls}")
        del work

    pb.run_cases(rep, args, deadline, fields, run)
    return 0


def add_arguments(p):
    p.add_argument("--launches", nargs="+", default=None, choices=sorted(LAUNCHES),
                   help="launch modes (default graph loop graph128 on cuda, loop on cpu; on the cpu a 'graph' is "
                        "Warp's CPU capture)")


def finish_arguments(args):
    if args.launches is None:
        args.launches = ["graph", "loop", "graph128"] if is_cuda(args.device) else ["loop"]


def main(argv=None) -> int:
    return pb.main(PEER, argv, __doc__.split("\n")[0], child_main, add_arguments, finish_arguments)


if __name__ == "__main__":
    raise SystemExit(main())
