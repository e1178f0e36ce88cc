"""Step-time benchmark of the bead solver: ring N = 16 and capsule N = 642 (the paper's sizes),
unbounded (Oseen) and two walls (Blake, superposed), explicit Euler and Heun, Poiseuille flow.

``python -m bead_model.bench [--device cpu|cuda:0] [--quick] [--out FILE]`` prints a markdown
table and writes it to ``out/bench/bead_<device>.md`` (``cuda:0`` -> ``bead_cuda0.md``).

Timing: ``warmup`` steps (compilation, allocation), then ``steps`` steps between two device
synchronisations; the reported time per step is the wall time divided by ``steps``.
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import dataclass

import warp as wp

from .flows import PoiseuilleFlow
from .mobility import Blake, Oseen, channel_walls
from .particles import build_capsule, build_ring
from .solver import BeadSolver

__all__ = ["BenchCase", "DEFAULT_CASES", "QUICK_CASES", "run_bead_benchmark", "format_table", "main"]


@dataclass(frozen=True)
class BenchCase:
    """One benchmark configuration.

    Attributes:
        particle: ``"ring"`` (N = 16, b = 2.5) or ``"capsule"`` (N = 642 or 162).
        n: number of beads.
        walls: ``"none"`` (Oseen) or ``"two"`` (Blake, walls at x = +-d).
        integrator: ``"euler"`` or ``"heun"``.
        steps: timed steps.
    """

    particle: str
    n: int
    walls: str
    integrator: str
    steps: int


def _cases(n_capsule: int, steps_ring: int, steps_capsule: int) -> list[BenchCase]:
    out = []
    for particle, n, steps in [("ring", 16, steps_ring), ("capsule", n_capsule, steps_capsule)]:
        for walls in ["none", "two"]:
            for integ in ["euler", "heun"]:
                out.append(BenchCase(particle, n, walls, integ, steps))
    return out


#: The default cases: ring N = 16 and capsule N = 642, unbounded and two walls, Euler and Heun.
DEFAULT_CASES = _cases(642, 400, 20)
#: Small sizes for a smoke run (capsule N = 162).
QUICK_CASES = _cases(162, 50, 10)

D = 60.0  # paper: channel half width, u0 = 0.5, F_g = -0.01, eta = 1


def _build(case: BenchCase, device):
    fg = (0.0, -0.01, 0.0)
    if case.particle == "ring":
        particle = build_ring(16, 2.5, spring_k=0.175, bending=6.0, external_force=fg, device=device)
        a = 0.5
    elif case.particle == "capsule":
        edge = 1.0 if case.n == 642 else 2.0  # R = 6.64 either way
        particle = build_capsule(case.n, edge, shear_modulus=0.1, bending=0.1, volume_modulus=3.0,
                                 external_force=fg, device=device)
        # a below 2/3 of the mesh-cell radius keeps the Oseen matrix positive (tests/test_bead_capsule.py)
        a = 0.3 * edge
    else:
        raise ValueError(f"particle must be 'ring' or 'capsule', got {case.particle!r}")
    if case.walls == "none":
        mobility = Oseen(a)
    elif case.walls == "two":
        mobility = Blake(a, 1.0, channel_walls(D))
    else:
        raise ValueError(f"walls must be 'none' or 'two', got {case.walls!r}")
    return BeadSolver(particle, mobility, PoiseuilleFlow(0.5, D), case.integrator, device=device)


def run_bead_benchmark(device: str = "cpu", cases: list[BenchCase] | None = None, warmup: int = 3,
                       dt: float = 0.01) -> list[dict]:
    """Time ``BeadSolver.step`` for every case on ``device``.

    Returns one dict per case: ``particle``, ``n``, ``walls``, ``integrator``, ``steps``,
    ``device``, ``mode`` (``"launches"``; on CUDA also ``"graph"``: pairs of steps replayed from a
    CUDA graph, :meth:`BeadSolver.advance`), ``us_per_step`` (microseconds of wall time per step, float),
    ``steps_per_s``, ``pair_evals_per_s`` (N^2 x velocity evaluations per step / time).
    """
    dev = wp.get_device(device)
    cases = DEFAULT_CASES if cases is None else cases
    modes = ["launches", "graph"] if dev.is_cuda else ["launches"]
    rows = []
    for case in cases:
        solver = _build(case, dev)
        for mode in modes:
            a = solver.new_state(offset=(10.0, 0.0, 0.0))
            b = solver.new_state(offset=(10.0, 0.0, 0.0))
            steps = _even(case.steps)
            # warm-up: module loading, scratch allocation and (graph mode) the capture itself
            a = solver.advance(a, b, _even(max(warmup, 4)), dt, use_graph=(mode == "graph"))
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            solver.advance(a, b, steps, dt, use_graph=(mode == "graph"))
            wp.synchronize_device(dev)
            per = (time.perf_counter() - t0) / steps
            rows.append({
                "particle": case.particle, "n": case.n, "walls": case.walls, "integrator": case.integrator,
                "steps": steps, "device": str(dev), "mode": mode, "us_per_step": per * 1e6,
                "steps_per_s": 1.0 / per, "pair_evals_per_s": case.n**2 * solver.integrator.n_evals / per,
            })
    return rows


def _even(n: int) -> int:
    return n + (n % 2)


def format_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_bead_benchmark` rows."""
    lines = ["| particle | N | walls | integrator | device | mode | us / step | steps / s | pair evals / s |",
             "|---|---:|---|---|---|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['particle']} | {r['n']} | {r['walls']} | {r['integrator']} | {r['device']} | {r['mode']} | "
                     f"{r['us_per_step']:.1f} | {r['steps_per_s']:.1f} | {r['pair_evals_per_s']:.3g} |")
    return "\n".join(lines)


def _device_description(device) -> str:
    dev = wp.get_device(device)
    if dev.is_cuda:
        return f"{dev.name} ({dev.alias})"
    return f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} logical cores (Warp CPU kernels run serially)"


def write_report(text: str, out: str) -> None:
    """Print a benchmark's Markdown ``text`` and write it to the path ``out`` (folders made): what
    every benchmark script of the package does with its table."""
    print(text)
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out, "w") as fh:
        fh.write(text)


def main(argv=None) -> int:
    """Command line entry point; see the module docstring."""
    p = argparse.ArgumentParser(prog="python -m bead_model.bench", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--quick", action="store_true", help="capsule N = 162 and fewer steps")
    p.add_argument("--out", help="output markdown file (default out/bench/bead_<device>.md)")
    args = p.parse_args(argv)
    wp.init()
    rows = run_bead_benchmark(args.device, QUICK_CASES if args.quick else DEFAULT_CASES)
    table = format_table(rows)
    head = (f"# Bead solver step time ({'quick' if args.quick else 'full'} cases)\n\n"
            f"Device: {_device_description(args.device)}. Warp {wp.config.version}. Poiseuille flow "
            f"u0 = 0.5, d = 60, F_g = -0.01; ring k = 0.175, kappa = 6, a = 0.5; capsule G = 0.1, "
            f"kappa = 0.1, k_v = 3, a = 0.3 b. Command: `python -m bead_model.bench --device "
            f"{args.device}{' --quick' if args.quick else ''}`.\n\n")
    write_report(head + table + "\n", args.out or os.path.join("out", "bench", f"bead_{args.device.replace(':', '')}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
