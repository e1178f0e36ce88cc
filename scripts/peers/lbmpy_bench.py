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

    python3 scripts/peers/lbmpy_bench.py --device cpu --shapes 32x32x32 --out /tmp/lbmpy_cpu.md
    python3 scripts/peers/lbmpy_bench.py --device cuda:0 --shapes 256x256x256 120x100x100 --out $OUT/lbmpy.md
"""
from __future__ import annotations

import argparse
import datetime as _dt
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

PEER = "lbmpy"
BYTES_PER_CELL = 152  # 19 loads + 19 stores of float32 per cell and step
TAU = 0.8
OMEGA = 1.0 / TAU
COLUMNS = ("peer", "version", "device", "lattice", "precision", "collision", "block / launch", "steps timed",
           "MLUPS", "GB/s (152 B/cell)", "note")


# ------------------------------------------------------------------------------------------------
# plan, table, supervision (the parent process needs no lbmpy, numpy or cupy)
# ------------------------------------------------------------------------------------------------
def parse_shape(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"lattice must be NXxNYxNZ, got {text!r}")
    return tuple(int(p) for p in parts)


def parse_block(text: str):
    if text == "default":
        return None
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"block must be 'default' or BXxBYxBZ, got {text!r}")
    return tuple(int(p) for p in parts)


def label(shape) -> str:
    nx, ny, nz = shape
    return f"{nx}^3" if nx == ny == nz else f"{nx}x{ny}x{nz}"


def block_label(block) -> str:
    return "default" if block is None else "x".join(str(b) for b in block)


def is_cuda(device: str) -> bool:
    return device.startswith("cuda")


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


def row_cells(row: dict) -> list[str]:
    mlups = row.get("mlups")
    return [row.get("peer", PEER), row.get("version", ""), row.get("device", ""), row.get("lattice", ""),
            row.get("precision", "float32"), row.get("collision", ""), row.get("launch", ""),
            str(row.get("steps", "")) if row.get("steps") else "-",
            f"{mlups:.1f}" if isinstance(mlups, (int, float)) else "-",
            f"{row['gbs']:.1f}" if isinstance(row.get("gbs"), (int, float)) else "-",
            row.get("note", "").replace("|", "/").replace("\n", " ")]


def md_row(row: dict) -> str:
    return "| " + " | ".join(row_cells(row)) + " |"


def write_table(path, header_lines, rows, extra_lines=()):
    if not path:
        return
    text = "\n".join(header_lines) + "\n\n"
    text += "| " + " | ".join(COLUMNS) + " |\n" + "|" + "---|" * len(COLUMNS) + "\n"
    text += "\n".join(md_row(r) for r in rows) + "\n"
    if extra_lines:
        text += "\n" + "\n".join(extra_lines) + "\n"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def header(args) -> list[str]:
    return [f"# {PEER} (pystencils) D3Q19 stream-collide on {args.device}", "",
            f"Date: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; command: "
            f"`python3 {' '.join(sys.argv)}`; host {platform.node()}, Python {platform.python_version()}.",
            "Pull stream-collide, float32 fzyx SoA, zero-centred storage, compressible equilibrium, "
            f"omega = 1/{TAU}, periodicity {args.periodicity}; MLUPS = median of {args.repeats} repeats "
            "after warm-up and calibration, CUDA events (host clock on the CPU)."]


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
    fd, results = tempfile.mkstemp(prefix=f"{PEER}_bench_", suffix=".jsonl")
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
        rc = None
        reason_all = f"time limit: stopped after {args.seconds:.0f} s"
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
                             collision=case["method"].upper(), launch=launch_text(case, graph_steps=args.graph_steps),
                             note="FAILED: " + why))
    extra = [e["text"] for e in info if e.get("text")]
    extra.append(f"Wall time of the {PEER} benchmark: {time.time() - t0:.0f} s (limit {args.seconds:.0f} s).")
    write_table(args.out, header(args), out_rows, extra)
    print(f"\n## {PEER} results ({args.device})\n")
    print("| " + " | ".join(COLUMNS) + " |")
    for r in out_rows:
        print(md_row(r))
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


class Backend:
    """numpy + host clock (CPU) or cupy + CUDA events on one stream (CUDA)."""

    def __init__(self, device: str):
        self.cuda = is_cuda(device)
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
            self.name = "CPU " + (_cpu_model() or platform.machine())

    def context(self):
        if self.cuda:
            return self.stream
        import contextlib

        return contextlib.nullcontext()

    def sync(self):
        if self.cuda:
            self.xp.cuda.Device(self.dev_id).synchronize()  # the work stream and the default one

    def seconds(self, work, calls: int) -> float:
        if self.cuda:
            self.e0.record(self.stream)
            for _ in range(calls):
                work()
            self.e1.record(self.stream)
            self.e1.synchronize()
            return self.xp.cuda.get_elapsed_time(self.e0, self.e1) / 1e3
        t0 = time.perf_counter()
        for _ in range(calls):
            work()
        return time.perf_counter() - t0


def _cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def measure(be: Backend, work, target: float, repeats: int, deadline: float):
    """Warm-up, calibration to ``target`` seconds per repeat, median of ``repeats`` repeats (fewer calls
    per repeat where the time left before ``deadline`` would not hold them)."""
    work()
    be.sync()
    calls = 1
    while True:
        t = be.seconds(work, calls)
        if t >= 0.1 * target or calls >= 1 << 16:
            break
        calls *= 4
    per_call = max(t / calls, 1e-9)
    calls = max(1, min(1 << 16, int(target / per_call)))
    left = deadline - time.time()
    if repeats * calls * per_call > 0.8 * left:
        calls = max(1, int(0.8 * left / (repeats * per_call)))
    times = [be.seconds(work, calls) for _ in range(repeats)]
    return calls, statistics.median(times), times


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
    s = xp.sin(2.0 * math.pi * xp.arange(ny) / ny)
    return float((prof * s).sum() * 2.0 / ny)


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


def shear_check(be: Backend, kernel, c, w, rep: Reporter, what: str):
    xp = be.xp
    shape = (32, 32, 32)
    base_a, a = allocate(xp, shape)
    base_b, b = allocate(xp, shape)
    init_shear_wave(xp, base_a, c, w, shape)
    m0 = interior_sum(xp, a)
    with be.context():
        for _ in range(10):
            kernel(src=a, dst=b)
            kernel(src=b, dst=a)
        be.sync()
        a1 = shear_amplitude(xp, a, c, shape)
        s0 = time.perf_counter()
        for _ in range(100):
            kernel(src=a, dst=b)
            kernel(src=b, dst=a)
        be.sync()
        wall = time.perf_counter() - s0
    a2 = shear_amplitude(xp, a, c, shape)
    m1 = interior_sum(xp, a)
    nu = (1.0 / OMEGA - 0.5) / 3.0
    k = 2.0 * math.pi / shape[1]
    rate = math.log(a1 / a2) / 200.0 if a1 > 0 and a2 > 0 else float("nan")
    rel = rate / (nu * k * k) - 1.0
    ok = abs(rel) < 0.02 and abs(m1 - m0) < 1e-3 and math.isfinite(m1)
    text = (f"shear-wave check {what} (32^3, omega = {OMEGA:g}, steps 20..220): decay rate / (nu k^2) - 1 = "
            f"{rel:+.2e}, mass change {m1 - m0:+.2e} (of {32 ** 3} cells); 200 steps in {wall:.3f} s host wall "
            f"-> {'PASS' if ok else 'FAIL'}")
    rep.info(text, check=what, ok=ok, rel=rel)
    return ok


def child_main(args) -> int:
    rep = Reporter(args.results, args)
    deadline = time.time() + max(1.0, args.seconds - 5.0)
    rep.stage("import pystencils, lbmpy")
    try:
        import numpy as np
        import pystencils as ps
        import sympy
        import lbmpy
    except Exception as exc:  # noqa: BLE001 - the reason is the result
        rep.emit(kind="fatal", reason=f"import failed: {type(exc).__name__}: {exc}")
        traceback.print_exc()
        return 2
    version = f"lbmpy {lbmpy.__version__}, pystencils {ps.__version__}"
    try:
        be = Backend(args.device)
    except Exception as exc:  # noqa: BLE001
        rep.emit(kind="fatal", reason=f"device {args.device}: {type(exc).__name__}: {exc}")
        traceback.print_exc()
        return 2
    extra = f"sympy {sympy.__version__}, numpy {np.__version__}"
    if be.cuda:
        extra += f", cupy {be.xp.__version__}, CUDA runtime {be.xp.cuda.runtime.runtimeGetVersion()}"
    rep.info(f"{version}; {extra}; device {be.name}", version=version, device_name=be.name)
    cases = plan(args)
    compiled = {}
    for case in cases:
        method, block, shape, launch = case["method"], case["block"], case["shape"], case["launch"]
        common = dict(version=version, device=be.name, lattice=label(shape), precision="float32",
                      collision=method.upper() + ("" if args.periodicity == "builtin" else ", ghost layers not updated"))
        if time.time() > deadline:
            rep.row(case["key"], **common, launch=launch_text(case, graph_steps=args.graph_steps),
                    note=f"FAILED: time limit ({args.seconds:.0f} s) reached before this case")
            continue
        try:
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
                target = args.case_seconds
                calls, sec, times = measure(be, work, target, args.repeats, deadline)
                be.sync()
            m1 = interior_sum(xp, a)
            cells = shape[0] * shape[1] * shape[2]
            steps = calls * steps_per_call
            mlups = cells * steps / sec / 1e6
            lg = launch_grid_of(kernel) if be.cuda else None
            spread = (max(times) - min(times)) / sec if sec > 0 else 0.0
            note = (f"{1e6 * sec / steps:.1f} us/step; repeats spread {100 * spread:.1f} %; "
                    f"mass change {m1 - m0:+.1e}{'' if math.isfinite(m1) else ' NON-FINITE'}")
            rep.row(case["key"], **common, launch=launch_text(case, lg, args.graph_steps), steps=steps,
                    mlups=mlups, gbs=mlups * 1e6 * BYTES_PER_CELL / 1e9, note=note)
            del base_a, base_b, a, b, work
        except Exception as exc:  # noqa: BLE001 - the reason is the result
            traceback.print_exc()
            rep.row(case["key"], **common, launch=launch_text(case, graph_steps=args.graph_steps),
                    note=f"FAILED: {type(exc).__name__}: {' '.join(str(exc).split())}"[:400])
        finally:
            if be.cuda:
                try:
                    be.xp.get_default_memory_pool().free_all_blocks()
                except Exception:  # noqa: BLE001
                    pass
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu", help="cpu or cuda:N")
    p.add_argument("--shapes", type=parse_shape, nargs="+", default=None,
                   help="lattices NXxNYxNZ (default 256x256x256 120x100x100 on cuda, 32x32x32 on cpu)")
    p.add_argument("--methods", nargs="+", default=["srt", "trt"], choices=["srt", "trt"])
    p.add_argument("--blocks", type=parse_block, nargs="+", default=[None, (128, 1, 1)],
                   help="CUDA launch blocks: 'default' (pystencils' choice) and/or BXxBYxBZ (default: default 128x1x1)")
    p.add_argument("--launches", nargs="+", default=["graph", "loop"], choices=["graph", "loop"],
                   help="CUDA: replay of a captured graph and/or the plain Python loop (cpu: loop)")
    p.add_argument("--periodicity", default="builtin", choices=["builtin", "none"])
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
