"""Fluid benchmark: MLUPS of the fused stream-collide step against the device's measured bandwidth.

Every run measures, on the same device and in the same process:

- the device-to-device copy bandwidth: a large ``wp.copy`` timed over several repeats, counting
  the bytes read plus the bytes written;
- for each cubic size n^3 and precision, the million lattice updates per second (MLUPS) of a
  Poiseuille channel (TRT, walls at x = +-d, uniform body force: the production configuration);
- the bytes a step moves per cell, 2 * 19 * sizeof(float) (each population read once and written
  once: 152 B in float32, 304 B in float64), the bandwidth this means, and its fraction of the
  measured copy bandwidth (the roofline of a memory-bound kernel).

On CUDA the timed steps are replayed from a captured graph, so launch overhead is excluded only
where it would be in production. Run ``python -m lbib.bench --device cuda:0``; the markdown table
goes to ``docs/bench/fluid_<device name>.md``.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import time

import numpy as np
import warp as wp

from .fluid import FluidModel, FluidSolver

_ITEMSIZE = {"float32": 4, "float64": 8}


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
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        wp.copy(dst, src)
        _sync(dev)
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n * 4 / best


def _time_steps(solver: FluidSolver, a, b, steps: int, use_graph: bool) -> float:
    """Seconds for ``steps`` (even) steps, ping-ponging a -> b -> a."""
    dev = solver.model.device
    if use_graph:
        with wp.ScopedCapture(device=dev) as capture:
            solver.step(a, b)
            solver.step(b, a)
        wp.capture_launch(capture.graph)  # warm-up replay
        _sync(dev)
        t0 = time.perf_counter()
        for _ in range(steps // 2):
            wp.capture_launch(capture.graph)
        _sync(dev)
        return time.perf_counter() - t0
    _sync(dev)
    t0 = time.perf_counter()
    for _ in range(steps // 2):
        solver.step(a, b)
        solver.step(b, a)
    _sync(dev)
    return time.perf_counter() - t0


def run_fluid_benchmark(device="cpu", sizes=(32, 64), precisions=("float32", "float64"), steps=None,
                        collision: str = "trt", target_seconds: float = 1.0, copy_bandwidth: float | None = None,
                        block_dim: int = 256) -> list[dict]:
    """Benchmark the fluid step on cubic n^3 Poiseuille channels.

    Args:
        device: Warp device ("cpu", "cuda:0").
        sizes: edge lengths n (even, walls at x = +-n/2).
        precisions: subset of ("float32", "float64").
        steps: timed steps per case (rounded up to even); None calibrates to about ``target_seconds``.
        collision: "trt" or "bgk".
        copy_bandwidth: bytes/s to compare with; None measures it first (same run, same device).
        block_dim: CUDA threads per block of the step (see :class:`lbib.fluid.FluidSolver`).

    Returns:
        One dict per (size, precision) with keys: device, n, cells, precision, collision, block_dim, steps,
        seconds, mlups, bytes_per_cell (per step: 19 reads + 19 writes), bandwidth_GBs (effective,
        1e9 B/s), copy_bandwidth_GBs, roofline_fraction (effective / copy bandwidth).
    """
    dev = wp.get_device(device)
    name = device_name(dev)
    if copy_bandwidth is None:
        copy_bandwidth = measure_copy_bandwidth(dev)
    rows = []
    for n in sizes:
        for prec in precisions:
            if prec not in _ITEMSIZE:
                raise ValueError(f"precisions must be 'float32' or 'float64', got {prec!r}")
            model = FluidModel(int(n), int(n), int(n), 0.8, collision=collision, walls="two",
                               body_force=(0.0, 1e-6, 0.0), dtype=prec, device=str(dev))
            solver = FluidSolver(model, block_dim=block_dim)
            a, b = solver.state_pair()
            solver.step(a, b)  # compile and record the launches
            solver.step(b, a)
            use_graph = dev.is_cuda
            if steps is None:
                probe = 2
                t = _time_steps(solver, a, b, probe, use_graph)
                while t < 0.05 * target_seconds and probe < 1 << 16:
                    probe *= 4
                    t = _time_steps(solver, a, b, probe, use_graph)
                nsteps = max(2, int(probe * target_seconds / max(t, 1e-9)))
            else:
                nsteps = int(steps)
            nsteps += nsteps % 2
            seconds = _time_steps(solver, a, b, nsteps, use_graph)
            bytes_per_cell = 2 * 19 * _ITEMSIZE[prec]
            mlups = model.ncell * nsteps / seconds / 1e6
            bandwidth = mlups * 1e6 * bytes_per_cell
            rows.append(
                dict(device=name, n=int(n), cells=model.ncell, precision=prec, collision=collision, block_dim=block_dim, steps=nsteps,
                     seconds=seconds, mlups=mlups, bytes_per_cell=bytes_per_cell, bandwidth_GBs=bandwidth / 1e9,
                     copy_bandwidth_GBs=copy_bandwidth / 1e9, roofline_fraction=bandwidth / copy_bandwidth)
            )
            del a, b, solver, model
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown table of benchmark rows (see :func:`run_fluid_benchmark`)."""
    head = "| device | n^3 | precision | collision | block | steps | MLUPS | B/cell/step | GB/s | copy GB/s | of copy BW |\n"
    head += "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|\n"
    lines = [
        f"| {r['device']} | {r['n']}^3 | {r['precision']} | {r['collision']} | {r.get('block_dim', 256)} | {r['steps']} | {r['mlups']:.1f} | "
        f"{r['bytes_per_cell']} | {r['bandwidth_GBs']:.1f} | {r['copy_bandwidth_GBs']:.1f} | {100 * r['roofline_fraction']:.1f} % |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


def main(argv=None) -> int:
    """Command line: ``python -m lbib.bench [--device D] [--sizes 32 64] [--precisions float32 float64]
    [--steps N] [--out PATH]``; prints the table and writes it to docs/bench/fluid_<device>.md."""
    p = argparse.ArgumentParser(prog="python -m lbib.bench", description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--sizes", type=int, nargs="+", default=None, help="cube edges (default 32 64 on cpu, 64 128 256 on cuda)")
    p.add_argument("--precisions", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    p.add_argument("--steps", type=int, default=None, help="timed steps per case (default: about 1 s)")
    p.add_argument("--collision", default="trt", choices=["trt", "bgk"])
    p.add_argument("--block-dim", type=int, default=256, help="CUDA threads per block of the step")
    p.add_argument("--out", default=None, help="markdown output (default docs/bench/fluid_<device>.md)")
    p.add_argument("--quick", action="store_true", help="small sizes, about 0.2 s per case")
    args = p.parse_args(argv)
    wp.init()
    dev = wp.get_device(args.device)
    if args.quick:
        sizes = args.sizes or ([64, 128] if dev.is_cuda else [16, 32])
    else:
        sizes = args.sizes or ([64, 128, 256] if dev.is_cuda else [32, 64])
    for n in sizes:
        if n < 2 or n % 2:
            p.error(f"--sizes: each size must be even and >= 2, got {n}")
    copy_bw = measure_copy_bandwidth(dev)
    rows = run_fluid_benchmark(dev, sizes, args.precisions, args.steps, collision=args.collision, copy_bandwidth=copy_bw,
                               block_dim=args.block_dim, target_seconds=0.2 if args.quick else 1.0)
    table = format_table(rows)
    name = device_name(dev)
    header = (
        f"# Fluid benchmark on {name}\n\n"
        f"Date: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; Warp {wp.__version__}; command: "
        f"`python -m lbib.bench --device {args.device} --sizes {' '.join(map(str, sizes))} --block-dim {args.block_dim}`.\n"
        f"Copy bandwidth (device-to-device, read + write): {copy_bw / 1e9:.1f} GB/s. Poiseuille channel, "
        f"{args.collision.upper()}, walls at x = +-n/2, two lattices.\n\n"
    )
    print(header + table)
    out = args.out or os.path.join("docs", "bench", f"fluid_{_slug(name)}.md")
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out, "w") as fh:
        fh.write(header + table)
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
