#!/usr/bin/env python3
"""MLUPS of an lbmpy 2.1.1 / pystencils 2.1 D3Q19 stream-collide kernel, to set beside lbib's bench.

What it times: one generated pull stream-collide kernel per step (lbmpy's default streaming
pattern), float32 populations in two fields of the "fzyx" layout (structure of arrays, x fastest),
lbmpy's default zero-centred storage (f_q - w_q), compressible second-order equilibrium, SRT (BGK)
and TRT (magic number 3/16), omega = 1/0.8. Periodicity is built into the kernel
(``LBMOptimisation(builtin_periodicity=(True, True, True))``: a fully periodic box, one unused ghost
layer), or with ``--periodicity none`` the plain kernel that reads the ghost layers, which are then
never refreshed (the kernel alone, no boundary handling). No walls, no forcing.

On CUDA (pystencils ``Target.CUDA``, cupy arrays, cupy's NVRTC), each kernel is generated once per
collision and launch block (pystencils' default block, and 128x1x1 through
``CreateKernelConfig().gpu.default_block_size``); each case is warmed up, calibrated to about
``--case-seconds``, and timed as the median of ``--repeats`` repeats with CUDA events on one stream,
(a) replaying a CUDA graph of ``--graph-steps`` steps captured from the kernel calls (as lbib's bench
does) and (b) as the plain Python loop of kernel calls (pystencils' wrapper on the host every step).
MLUPS = interior cells x steps / seconds / 1e6; "GB/s" counts 19 loads + 19 stores of 4 B per cell
and step (152 B, lbib's count). On the CPU (``Target.CPU``, gcc) the same code runs for testing, timed
with a host clock.

A shear-wave check (32^3, 220 steps: decay rate against nu k^2, mass) runs first on the same
device, so that the timed kernel is known to compute a viscous flow.

The benchmark runs in a child process; this process stops it after ``--seconds`` and writes a row
with the reason for every case that did not finish (time limit, crash, import error), so the table
always comes out. Rows are printed and written to ``--out`` (markdown) as they come.

    python3 benchmarks/lbmpy_bench.py --device cpu --shapes 32x32x32 --out /tmp/lbmpy_cpu.md
    python3 benchmarks/lbmpy_bench.py --device cuda:0 --shapes 256x256x256 120x100x100 --out out/peers/lbmpy.md
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import traceback

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peerbench as pb  # noqa: E402  (benchmarks/peerbench.py: table, child process, timing, check, arguments)
from peerbench import OMEGA, TAU, is_cuda, label  # noqa: E402

NAME = "lbmpy"


# ------------------------------------------------------------------------------------------------
# plan, table (the parent process needs no lbmpy, numpy or cupy)
# ------------------------------------------------------------------------------------------------
def parse_block(text: str):
    if text == "default":
        return None
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"block must be 'default' or BXxBYxBZ, got {text!r}")
    return tuple(int(p) for p in parts)


def block_label(block) -> str:
    return "default" if block is None else "x".join(str(b) for b in block)


def plan(args) -> list[dict]:
    """The timed cases, in the order the child runs them (kernel generation is per collision and block)."""
    cases = []
    blocks = args.blocks if is_cuda(args.device) else [None]
    launches = args.launches if is_cuda(args.device) else ["loop"]
    for method in args.methods:
        for block in blocks:
            for shape in args.shapes:
                for launch in launches:
                    key = f"{method}|{block_label(block)}|{label(shape)}|{launch}"
                    cases.append(dict(key=key, method=method, block=block, shape=shape, launch=launch))
    return cases


def launch_text(case, launch_grid=None, graph_steps=16) -> str:
    if case["launch"] == "graph":
        how = f"CUDA graph of {graph_steps} steps"
    elif case["launch"] == "loop":
        how = "Python loop of kernel calls"
    else:
        how = case["launch"]
    blk = block_label(case["block"])
    if launch_grid is not None:
        blk = f"{blk} = block {'x'.join(map(str, launch_grid[1]))}, grid {'x'.join(map(str, launch_grid[0]))}"
    return f"{blk}; {how}"


def header(args) -> list[str]:
    return pb.header_lines(args, f"# {NAME} (pystencils) D3Q19 stream-collide on {args.device}",
                           "Pull stream-collide, float32 fzyx SoA, zero-centred storage, compressible equilibrium, "
                           f"omega = 1/{TAU}, periodicity {args.periodicity}", "CUDA")


PEER = pb.Peer(NAME, __file__, header, plan, collision="", console_rule=False,
               failed_row=lambda args, case: dict(collision=case["method"].upper(),
                                                  launch=launch_text(case, graph_steps=args.graph_steps)))


# ------------------------------------------------------------------------------------------------
# the benchmark itself (child process)
# ------------------------------------------------------------------------------------------------
class Backend(pb.Clock):
    """numpy + host clock (CPU) or cupy + CUDA events on one stream (CUDA)."""

    def __init__(self, device: str):
        self.cuda = self.events = is_cuda(device)
        if self.cuda:
            import cupy as cp

            self.xp = cp
            self.dev_id = int(device.split(":")[1]) if ":" in device else 0
            cp.cuda.Device(self.dev_id).use()
            self.stream = cp.cuda.Stream(non_blocking=True)
            props = cp.cuda.runtime.getDeviceProperties(self.dev_id)
            name = props["name"]
            self.name = name.decode() if isinstance(name, bytes) else str(name)
            self.e0, self.e1 = cp.cuda.Event(), cp.cuda.Event()
        else:
            import numpy as np

            self.xp = np
            self.stream = None
            self.name = pb.cpu_name()

    def context(self):
        if self.cuda:
            return self.stream
        import contextlib

        return contextlib.nullcontext()

    def sync(self):
        if self.cuda:
            self.xp.cuda.Device(self.dev_id).synchronize()  # the work stream and the default one

    def start(self):
        self.e0.record(self.stream)

    def stop(self) -> float:
        self.e1.record(self.stream)
        self.e1.synchronize()
        return self.xp.cuda.get_elapsed_time(self.e0, self.e1)


def weights_and_stencil(method_obj):
    import numpy as np

    c = np.array(method_obj.stencil, dtype=np.int64)  # (19, 3)
    w = np.array([float(x) for x in method_obj.weights], dtype=np.float64)
    return c, w


def allocate(xp, shape):
    """A (nx+2, ny+2, nz+2, 19) float32 view of a (19, nz+2, ny+2, nx+2) buffer: pystencils' fzyx layout."""
    nx, ny, nz = shape
    base = xp.zeros((19, nz + 2, ny + 2, nx + 2), dtype=xp.float32)
    return base, base.transpose(3, 2, 1, 0)


def init_shear_wave(xp, base, c, w, shape, amplitude=0.01):
    """Equilibrium of u_x = A sin(2 pi y / ny) (y of the interior nodes, periodic ghost layers), rho = 1,
    stored as f_q - w_q (lbmpy's zero-centred storage)."""
    nx, ny, nz = shape
    j = xp.arange(ny + 2, dtype=xp.float64) - 1.0  # interior j = 0..ny-1 at array index 1..ny
    ux = amplitude * xp.sin(2.0 * math.pi * j / ny)  # ghost rows wrap periodically by construction
    ux = ux.reshape(1, ny + 2, 1)
    for q in range(19):
        cu = float(c[q, 0]) * ux
        base[q] = (w[q] * (3.0 * cu + 4.5 * cu * cu - 1.5 * ux * ux)).astype(xp.float32)


def shear_amplitude(xp, view, c, shape):
    """Amplitude of the sin(2 pi y / ny) mode of u_x over the interior."""
    nx, ny, nz = shape
    f = view[1:-1, 1:-1, 1:-1, :].astype(xp.float64)  # (nx, ny, nz, 19), deviations f_q - w_q
    rho = 1.0 + f.sum(axis=3)
    jx = (f * xp.asarray(c[:, 0], dtype=xp.float64)).sum(axis=3) / rho
    prof = jx.mean(axis=(0, 2))
    return pb.sine_mode(xp, prof, ny)


def interior_sum(xp, view) -> float:
    return float(xp.sum(view[1:-1, 1:-1, 1:-1, :], dtype=xp.float64))


def make_update_rule(method: str, periodicity: str):
    import pystencils as ps
    from lbmpy import LBMConfig, LBMOptimisation, LBStencil, Method, Stencil, create_lb_update_rule

    src, dst = ps.fields("src(19), dst(19): float32[3D]", layout="fzyx")
    lbm_method = {"srt": Method.SRT, "trt": Method.TRT}[method]
    cfg = LBMConfig(stencil=LBStencil(Stencil.D3Q19), method=lbm_method, relaxation_rate=OMEGA, compressible=True,
                    streaming_pattern="pull")
    opt = LBMOptimisation(symbolic_field=src, symbolic_temporary_field=dst, cse_global=True,
                          builtin_periodicity=(True, True, True) if periodicity == "builtin" else (False, False, False))
    return create_lb_update_rule(lbm_config=cfg, lbm_optimisation=opt)


def compile_kernel(update_rule, cuda: bool, block):
    import pystencils as ps

    kc = ps.CreateKernelConfig(target=ps.Target.CUDA if cuda else ps.Target.CPU, default_dtype="float32",
                               ghost_layers=1)
    if cuda and block is not None:
        kc.gpu.default_block_size = tuple(block)
    ast = ps.create_kernel(update_rule, config=kc)
    return ast, ast.compile()


def launch_grid_of(kernel):
    """(grid, block) that pystencils' cupy wrapper chose for the last arrays (its private argument cache)."""
    try:
        lg = list(kernel._args_cache.values())[-1][1]
        return tuple(lg.grid), tuple(lg.block)
    except Exception:
        return None


def pair_work(be: Backend, kernel, a, b, launch: str, graph_steps: int):
    """A callable advancing a -> b -> a ``graph_steps // 2`` times (one graph launch or a host loop)."""
    pairs = max(1, graph_steps // 2)

    def loop():
        for _ in range(pairs):
            kernel(src=a, dst=b)
            kernel(src=b, dst=a)

    if launch == "loop" or not be.cuda:
        return loop, 2 * pairs
    with be.stream:
        kernel(src=a, dst=b)
        kernel(src=b, dst=a)
        be.stream.synchronize()
        be.stream.begin_capture()
        try:
            loop()
        finally:
            graph = be.stream.end_capture()
    return (lambda: graph.launch(be.stream)), 2 * pairs


def shear_check(be: Backend, kernel, c, w, rep: pb.Reporter, what: str):
    xp = be.xp
    shape = pb.SHEAR_SHAPE
    base_a, a = allocate(xp, shape)
    base_b, b = allocate(xp, shape)
    init_shear_wave(xp, base_a, c, w, shape)

    def step_pair():
        kernel(src=a, dst=b)
        kernel(src=b, dst=a)

    cells = shape[0] * shape[1] * shape[2]
    return pb.shear_check(rep, what, what, step_pair, be.sync, lambda: shear_amplitude(xp, a, c, shape),
                          lambda: interior_sum(xp, a), mass_tolerance=lambda m0: 1e-3,  # zero-centred: mass ~ 0
                          mass_of=lambda m0: f"{cells} cells", context=be.context())


def child_main(args) -> int:
    rep = pb.Reporter(PEER, args.results, args)
    deadline = pb.deadline_of(args)
    rep.stage("import pystencils, lbmpy")
    try:
        import numpy as np
        import pystencils as ps
        import sympy
        import lbmpy
    except Exception as exc:  # noqa: BLE001 - the reason is the result
        rep.fatal(f"import failed: {type(exc).__name__}: {exc}")
        traceback.print_exc()
        return 2
    version = f"lbmpy {lbmpy.__version__}, pystencils {ps.__version__}"
    try:
        be = Backend(args.device)
    except Exception as exc:  # noqa: BLE001
        rep.fatal(f"device {args.device}: {type(exc).__name__}: {exc}")
        traceback.print_exc()
        return 2
    extra = f"sympy {sympy.__version__}, numpy {np.__version__}"
    if be.cuda:
        extra += f", cupy {be.xp.__version__}, CUDA runtime {be.xp.cuda.runtime.runtimeGetVersion()}"
    rep.info(f"{version}; {extra}; device {be.name}", version=version, device_name=be.name)
    compiled = {}
    ghost = "" if args.periodicity == "builtin" else ", ghost layers not updated"

    def fields(case):
        return dict(version=version, device=be.name, lattice=label(case["shape"]), precision="float32",
                    collision=case["method"].upper() + ghost, launch=launch_text(case, graph_steps=args.graph_steps))

    def run(case, common):
        method, block, shape, launch = case["method"], case["block"], case["shape"], case["launch"]
        kkey = (method, block)
        if kkey not in compiled:
            if ("rule", method) not in compiled:
                rep.stage(f"generate {method.upper()} update rule (sympy)")
                t0 = time.time()
                compiled[("rule", method)] = make_update_rule(method, args.periodicity)
                rep.info(f"{method.upper()} update rule in {time.time() - t0:.1f} s")
            rep.stage(f"create + compile {method.upper()} kernel, block {block_label(block)}")
            t0 = time.time()
            ur = compiled[("rule", method)]
            compiled[kkey] = compile_kernel(ur, be.cuda, block)
            rep.info(f"{method.upper()} kernel, block {block_label(block)}: generated and compiled in "
                     f"{time.time() - t0:.1f} s")
            if args.check and block is None:
                c, w = weights_and_stencil(ur.method)
                rep.stage(f"shear-wave check {method.upper()}")
                shear_check(be, compiled[kkey][1], c, w, rep, f"{method.upper()} on {args.device}")
        ast, kernel = compiled[kkey]
        ur = compiled[("rule", method)]
        c, w = weights_and_stencil(ur.method)
        rep.stage(f"time {method.upper()} {label(shape)} block {block_label(block)} {launch}")
        xp = be.xp
        base_a, a = allocate(xp, shape)
        base_b, b = allocate(xp, shape)
        init_shear_wave(xp, base_a, c, w, shape)
        be.sync()
        m0 = interior_sum(xp, a)
        with be.context():
            work, steps_per_call = pair_work(be, kernel, a, b, launch, args.graph_steps)
            calls, sec, times = pb.measure(be, work, args.case_seconds, args.repeats, deadline)
            be.sync()
        m1 = interior_sum(xp, a)
        cols, note = pb.rates(shape, calls, steps_per_call, sec, times)
        lg = launch_grid_of(kernel) if be.cuda else None
        rep.row(case["key"], **dict(common, launch=launch_text(case, lg, args.graph_steps)), **cols,
                note=f"{note}; {pb.mass_note(m0, m1)}")
        del base_a, base_b, a, b, work

    def free_memory():
        if be.cuda:
            try:
                be.xp.get_default_memory_pool().free_all_blocks()
            except Exception:  # noqa: BLE001
                pass

    pb.run_cases(rep, args, deadline, fields, run, free_memory)
    return 0


def add_arguments(p):
    p.add_argument("--methods", nargs="+", default=["srt", "trt"], choices=["srt", "trt"])
    p.add_argument("--blocks", type=parse_block, nargs="+", default=[None, (128, 1, 1)],
                   help="CUDA launch blocks: 'default' (pystencils' choice) and/or BXxBYxBZ (default: default 128x1x1)")
    p.add_argument("--launches", nargs="+", default=["graph", "loop"], choices=["graph", "loop"],
                   help="CUDA: replay of a captured graph and/or the plain Python loop (cpu: loop)")
    p.add_argument("--periodicity", default="builtin", choices=["builtin", "none"])


def main(argv=None) -> int:
    return pb.main(PEER, argv, __doc__.split("\n")[0], child_main, add_arguments)


if __name__ == "__main__":
    raise SystemExit(main())
