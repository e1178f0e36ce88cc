"""Throughput of the batched bead model: bead-steps per second against the batch size B for the
paper's capsule at three resolutions (N = 162, 642, 2562), two walls (Blake), Heun (or Euler),
float64 (or float32) pair arithmetic, Poiseuille flow, each member at its own lateral position and force.

``python -m bead_model.bench_batch [--device cuda:0] [--sizes 162,642,2562] [--batches 1,2,...]
[--seconds 1.0] [--integrator heun|euler] [--pair-precision float64|float32] [--out FILE]`` prints a
markdown table and writes it (default
``out/bench/bead_batch_<device>.md``). ``--profile N,B`` adds the GPU time of each kernel per step
for one batch (:func:`kernel_profile`), against the step's wall time replayed from a graph. The saturation point of a size is the smallest B beyond
which doubling B raises the bead-steps per second by less than 10 %.

Timing: a warm-up advance (module loading, graph capture), then enough steps for about
``seconds`` of wall time between two device synchronisations; steps are replayed as pairs from a
CUDA graph on the GPU (:meth:`bead_model.batched.BatchedBeadSolver.advance`).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import warp as wp

from .batched import BatchedBeadSolver
from .bench import write_report
from .flows import PoiseuilleFlow
from .mobility import PAIR_PRECISIONS, Blake, channel_walls
from .particles import build_capsule

__all__ = ["run_batch_benchmark", "saturation", "format_table", "kernel_profile", "format_profile", "main"]

D = 60.0


def _batch(n: int, members: int, device, integrator: str = "heun", pair_precision: str = "float64"):
    """B capsules of N vertices, edge 1 (R = sqrt((N - 2) sqrt(3) / (8 pi))), G = kappa = 0.1, k_v = 3,
    a = 0.2; member k at x_c = (0.1 + 0.6 k / B) d with F_g = -0.01 (1 + k / B), u0 = 0.05; the
    ``integrator`` ("heun" or "euler") and the Blake pairs' ``pair_precision``."""
    parts, xs = [], []
    for k in range(members):
        f = -0.01 * (1.0 + k / members)
        parts.append(build_capsule(n, 1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0,
                                   external_force=(0.0, f, 0.0), dtype=wp.float64, device=device))
        xs.append((0.1 + 0.6 * k / members) * D)
    solver = BatchedBeadSolver(parts, Blake(0.2, 1.0, channel_walls(D), pair_precision=pair_precision),
                               [PoiseuilleFlow(0.05, D)] * members, integrator, 0.1, device=device)
    ref = parts[0].reference_positions
    x0 = np.stack([ref + np.array([x, 0.0, 0.0]) for x in xs])
    return solver, solver.new_state(x0), solver.new_state(x0)


def _memory_per_member(solver) -> float:
    """Bytes of the batch's per-member device arrays (states, forces, stages, gradients) per member."""
    total = 2 * solver.n * solver.n_members * 24  # the two states
    total += sum(a.capacity for a in (solver.forces, solver._k1, solver._k2))
    total += sum(t.gradient.capacity for t in solver.terms if getattr(t, "gradient", None) is not None)
    return total / solver.n_members


def run_batch_benchmark(device: str, sizes=(162, 642, 2562), batches=(1, 2, 4, 8, 16, 32, 64, 128, 256),
                        seconds: float = 1.0, integrator: str = "heun", pair_precision: str = "float64") -> list[dict]:
    """One row per (N, B): ``n``, ``members``, ``steps``, ``ms_per_step``, ``member_steps_per_s``,
    ``bead_steps_per_s`` (B N steps / s), ``pair_terms_per_s`` (B N^2 per mobility product, two per
    Heun step, one per Euler step / s), ``bytes_per_member``; the ``integrator`` and
    ``pair_precision`` of :func:`_batch`."""
    dev = wp.get_device(device)
    products = 2 if integrator == "heun" else 1
    rows = []
    for n in sizes:
        for members in batches:
            solver, a, b = _batch(n, members, dev, integrator, pair_precision)
            a = solver.advance(a, b, 4)
            other = b if a is not b else solver.new_state(a.member_positions())
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            a = solver.advance(a, other, 2)
            wp.synchronize_device(dev)
            probe = max(1e-6, (time.perf_counter() - t0) / 2)
            steps = max(2, 2 * int(seconds / probe / 2))
            other = b if a is not b else other
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            solver.advance(a, other, steps)
            wp.synchronize_device(dev)
            per = (time.perf_counter() - t0) / steps
            rows.append({"n": n, "members": members, "steps": steps, "ms_per_step": per * 1e3,
                         "member_steps_per_s": members / per, "bead_steps_per_s": members * n / per,
                         "pair_terms_per_s": products * members * n * n / per,
                         "bytes_per_member": _memory_per_member(solver), "device": str(dev)})
    return rows


def kernel_profile(device: str, n: int, members: int, steps: int = 20, integrator: str = "heun",
                   pair_precision: str = "float64") -> dict:
    """Where a batched step's time goes on CUDA: ``steps`` steps of :func:`_batch` (N = ``n``, B =
    ``members``) launched one kernel at a time under Warp's CUDA activity timer. Returns ``kernels``
    (rows ``name``, ``calls_per_step``, ``ms_per_step``: GPU time of that kernel per step, summed over
    its launches, ms, float), ``kernel_ms`` (their sum), ``graph_ms`` (the wall time of one step
    replayed from a CUDA graph, ms) and ``launches_ms`` (one step launched kernel by kernel, ms). The
    gap graph_ms - kernel_ms is idle time between kernels inside the graph."""
    dev = wp.get_device(device)
    if not dev.is_cuda:
        raise ValueError(f"kernel_profile needs a CUDA device, got device={device!r}")
    steps = max(2, 2 * (steps // 2))
    solver, a, b = _batch(n, members, dev, integrator, pair_precision)
    timed = {}
    for mode in ("graph", "launches"):
        a = solver.advance(a, b, 4, use_graph=(mode == "graph"))
        other = b if a is not b else solver.new_state(a.member_positions())
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        a = solver.advance(a, other, steps, use_graph=(mode == "graph"))
        wp.synchronize_device(dev)
        timed[mode] = (time.perf_counter() - t0) / steps * 1e3
        b = other if a is not other else b
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    other = b if a is not b else solver.new_state(a.member_positions())
    solver.advance(a, other, steps, use_graph=False)
    results = wp.timing_end()
    agg: dict[str, list] = {}
    for r in results:
        name = r.name.split("forward kernel ")[-1]
        e = agg.setdefault(name, [0, 0.0])
        e[0] += 1
        e[1] += r.elapsed
    rows = sorted(({"name": k, "calls_per_step": v[0] / steps, "ms_per_step": v[1] / steps} for k, v in agg.items()),
                  key=lambda r: -r["ms_per_step"])
    return {"n": n, "members": members, "kernels": rows, "kernel_ms": sum(r["ms_per_step"] for r in rows),
            "graph_ms": timed["graph"], "launches_ms": timed["launches"]}


def format_profile(prof: dict) -> str:
    """Markdown table of :func:`kernel_profile`."""
    lines = [f"Kernel profile, N = {prof['n']}, B = {prof['members']}: one step {prof['graph_ms']:.3f} ms from a "
             f"graph, {prof['launches_ms']:.3f} ms launched kernel by kernel; GPU time in kernels "
             f"{prof['kernel_ms']:.3f} ms.\n",
             "| kernel | launches / step | ms / step | share of the kernels |", "|---|---:|---:|---:|"]
    for r in prof["kernels"]:
        lines.append(f"| `{r['name']}` | {r['calls_per_step']:.1f} | {r['ms_per_step']:.4f} | "
                     f"{100 * r['ms_per_step'] / prof['kernel_ms']:.1f} % |")
    return "\n".join(lines) + "\n"


def saturation(rows: list[dict], n: int, gain: float = 1.1) -> int | None:
    """The smallest B of size ``n`` beyond which doubling B raises the bead-steps per second by less
    than ``gain`` (None if every doubling gains more)."""
    r = sorted((x for x in rows if x["n"] == n), key=lambda x: x["members"])
    for lo, hi in zip(r, r[1:]):
        if hi["bead_steps_per_s"] < gain * lo["bead_steps_per_s"]:
            return lo["members"]
    return None


def format_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_batch_benchmark` rows, with the saturation point per size."""
    lines = ["| N | B | ms / step | member-steps / s | bead-steps / s | pair terms / s | kB / member |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['members']} | {r['ms_per_step']:.3f} | {r['member_steps_per_s']:.4g} | "
                     f"{r['bead_steps_per_s']:.4g} | {r['pair_terms_per_s']:.3g} | {r['bytes_per_member'] / 1e3:.0f} |")
    sat = [f"N = {n}: B = {saturation(rows, n)}" for n in sorted({r["n"] for r in rows})]
    return "\n".join(lines) + "\n\nSaturation (doubling B gains < 10 %): " + ", ".join(sat) + "\n"


def main(argv=None) -> int:
    """Command line entry point; see the module docstring."""
    p = argparse.ArgumentParser(prog="python -m bead_model.bench_batch", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--sizes", default="162,642,2562")
    p.add_argument("--batches", default="1,2,4,8,16,32,64,128,256")
    p.add_argument("--seconds", type=float, default=1.0, help="timed wall time per row [s]")
    p.add_argument("--out", help="output markdown file (default out/bench/bead_batch_<device>.md)")
    p.add_argument("--profile", help="N,B: also the GPU time per kernel of one batch (CUDA only)")
    p.add_argument("--integrator", default="heun", choices=("heun", "euler"))
    p.add_argument("--pair-precision", default="float64", choices=PAIR_PRECISIONS)
    args = p.parse_args(argv)
    wp.init()
    sizes = [int(s) for s in args.sizes.split(",")]
    batches = [int(s) for s in args.batches.split(",")]
    rows = run_batch_benchmark(args.device, sizes, batches, args.seconds, args.integrator, args.pair_precision)
    dev = wp.get_device(args.device)
    head = (f"# Batched bead model throughput\n\nDevice: {dev.name if dev.is_cuda else 'CPU'} ({args.device}). "
            f"Warp {wp.config.version}. Capsule b = 1, G = kappa = 0.1, k_v = 3, a = 0.2, two walls (Blake) at "
            f"x = +-60, {args.integrator.capitalize()}, {args.pair_precision} pairs, Poiseuille u0 = 0.05. Command: "
            f"`python -m bead_model.bench_batch --device {args.device} --sizes {args.sizes} --batches {args.batches} "
            f"--integrator {args.integrator} --pair-precision {args.pair_precision}`.\n\n")
    text = head + format_table(rows)
    if args.profile:
        n, b = (int(v) for v in args.profile.split(","))
        text += "\n" + format_profile(kernel_profile(args.device, n, b, integrator=args.integrator,
                                                      pair_precision=args.pair_precision))
    write_report(text, args.out or os.path.join("out", "bench", f"bead_batch_{args.device.replace(':', '')}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
