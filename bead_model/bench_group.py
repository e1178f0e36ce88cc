"""Step time of the bead model against the number of particles k in one
:class:`bead_model.particles.ParticleGroup`: k capsules of N vertices each (the paper's capsule,
G = kappa = 0.1, k_v = 3, edge b = 1), two walls (Blake, a = 0.2) at x = +-60, Heun, Poiseuille
u0 = 0.05, with the membrane repulsion between them, placed on a lattice inside the channel.

``python -m bead_model.bench_group [--device cuda:0|cpu] [--size 642] [--counts 1,2,5,10]
[--seconds 1.0] [--out FILE]`` prints a markdown table and writes it (default
``out/bench/bead_group_<device>.md``).

The mobility product couples every one of the k N beads with every other, so its cost grows as
(k N)^2: the step time t(k) grows as k^p with p -> 2 once the device is busy (p < 2 while launch
overhead or idle cores dominate). The table gives t per step, per particle-step, the local exponent
between consecutive counts, and p of the least-squares fit of log t against log k.

Timing: a warm-up advance (module loading, graph capture), then enough steps for about
``seconds`` of wall time between two device synchronisations; on CUDA the steps are replayed as
pairs from a CUDA graph (:meth:`bead_model.solver.BeadSolver.advance`).
"""
from __future__ import annotations

import argparse
import itertools
import math
import os
import time

import numpy as np
import warp as wp

from .batched.group import build_group
from .bench import write_report
from .flows import PoiseuilleFlow
from .mobility import Blake, channel_walls
from .particles import MembraneRepulsion, build_capsule, capsule_radius, member_offsets
from .solver import BeadSolver

__all__ = ["lattice_centers", "run_group_benchmark", "growth_exponent", "format_table", "main"]

D = 60.0  # walls at x = +-D [length]
DT = 0.1  # [time], below the membranes' and the repulsion's explicit limits
REPULSION = {"strength": 0.2, "range": 0.75}  # eps [force/length], r_c [length] (> b / sqrt(3))
GAP = 2.0  # [length] between the bounding spheres of lattice neighbours (> r_c)


def lattice_centers(count: int, radius: float, d: float = D, gap: float = GAP) -> np.ndarray:
    """``(count, 3)`` float64 centres [length] of ``count`` spheres of ``radius`` on a cubic lattice
    of spacing 2 radius + gap, inside the channel |x| <= d - radius - gap, the ``count`` lattice
    points nearest the origin (ties in lattice order): no two spheres come closer than ``gap``."""
    spacing = 2.0 * radius + gap
    nx = int((d - radius - gap) // spacing)
    if nx < 0:
        raise ValueError(f"a sphere of radius {radius} does not fit between walls at x = +-{d}")
    m = int(math.ceil(count ** (1.0 / 2.0))) + 1  # enough points along y and z for any channel width
    points = np.array(list(itertools.product(range(-nx, nx + 1), range(-m, m + 1), range(-m, m + 1))),
                      dtype=np.float64) * spacing
    order = np.argsort(np.linalg.norm(points, axis=1), kind="stable")
    return points[order[:count]]


def _group(n: int, count: int, device):
    """The solver and two states of ``count`` capsules of ``n`` vertices (module docstring)."""
    members = [build_capsule(n, 1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0,
                             dtype=wp.float64, device=device) for _ in range(count)]
    group = build_group(members, [MembraneRepulsion(member_offsets(members), dtype=wp.float64, device=device,
                                                    **REPULSION)])
    solver = BeadSolver(group, Blake(0.2, 1.0, channel_walls(D)), PoiseuilleFlow(0.05, D), "heun", device=device)
    x0 = group.placed(lattice_centers(count, capsule_radius(n, 1.0)))
    return solver, solver.new_state(x0), solver.new_state(x0)


def run_group_benchmark(device: str, size: int = 642, counts=(1, 2, 5, 10), seconds: float = 1.0) -> list[dict]:
    """One row per particle count k: ``n`` (N), ``particles`` (k), ``beads`` (k N), ``steps``,
    ``ms_per_step``, ``ms_per_particle_step`` (ms_per_step / k), ``bead_steps_per_s`` (k N steps / s),
    ``device``. Times are wall-clock ms (float)."""
    dev = wp.get_device(device)
    rows = []
    for count in counts:
        solver, a, b = _group(size, count, dev)
        solver.advance(a, b, 4, DT)  # even counts end in ``a``
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        solver.advance(a, b, 2, DT)
        wp.synchronize_device(dev)
        probe = max(1e-6, (time.perf_counter() - t0) / 2)
        steps = max(2, 2 * int(seconds / probe / 2))
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        solver.advance(a, b, steps, DT)
        wp.synchronize_device(dev)
        per = (time.perf_counter() - t0) / steps
        rows.append({"n": size, "particles": count, "beads": count * size, "steps": steps,
                     "ms_per_step": per * 1e3, "ms_per_particle_step": per * 1e3 / count,
                     "bead_steps_per_s": count * size / per, "device": str(dev)})
    return rows


def growth_exponent(rows: list[dict]) -> float | None:
    """p of the least-squares fit log t = p log k + c over ``rows`` (t: ms_per_step); None for
    fewer than two distinct counts."""
    k = np.array([r["particles"] for r in rows], dtype=np.float64)
    if len(set(k)) < 2:
        return None
    t = np.array([r["ms_per_step"] for r in rows], dtype=np.float64)
    return float(np.polyfit(np.log(k), np.log(t), 1)[0])


def format_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_group_benchmark` rows (in order of k), with the local exponent
    between consecutive counts and the fitted growth exponent."""
    rows = sorted(rows, key=lambda r: r["particles"])
    lines = ["| N | k | beads k N | ms / step | ms / particle-step | bead-steps / s | local exponent |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for prev, r in zip([None, *rows], rows):
        local = (f"{math.log(r['ms_per_step'] / prev['ms_per_step']) / math.log(r['particles'] / prev['particles']):.2f}"
                 if prev is not None and r["particles"] != prev["particles"] else "")
        lines.append(f"| {r['n']} | {r['particles']} | {r['beads']} | {r['ms_per_step']:.3f} | "
                     f"{r['ms_per_particle_step']:.3f} | {r['bead_steps_per_s']:.4g} | {local} |")
    p = growth_exponent(rows)
    fit = "n/a (one count)" if p is None else f"{p:.2f}"
    return "\n".join(lines) + f"\n\nGrowth exponent p of t ~ k^p (fit of log t against log k): {fit}\n"


def main(argv=None) -> int:
    """Command line entry point; see the module docstring."""
    p = argparse.ArgumentParser(prog="python -m bead_model.bench_group", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--size", type=int, default=642, help="vertices N of each capsule")
    p.add_argument("--counts", default="1,2,5,10", help="particle counts k, comma-separated")
    p.add_argument("--seconds", type=float, default=1.0, help="timed wall time per row [s]")
    p.add_argument("--out", help="output markdown file (default out/bench/bead_group_<device>.md)")
    args = p.parse_args(argv)
    wp.init()
    counts = [int(s) for s in args.counts.split(",")]
    rows = run_group_benchmark(args.device, args.size, counts, args.seconds)
    dev = wp.get_device(args.device)
    head = (f"# Bead model step time against the number of particles\n\nDevice: "
            f"{dev.name if dev.is_cuda else 'CPU'} ({args.device}). Warp {wp.config.version}. k capsules of "
            f"N = {args.size}, b = 1, G = kappa = 0.1, k_v = 3, a = 0.2, in one ParticleGroup with the repulsion "
            f"(eps = {REPULSION['strength']}, r_c = {REPULSION['range']}), on a lattice inside two walls (Blake) at "
            f"x = +-{D:g}, Heun, dt = {DT}, Poiseuille u0 = 0.05. Command: `python -m bead_model.bench_group "
            f"--device {args.device} --size {args.size} --counts {args.counts}`.\n\n")
    text = head + format_table(rows)
    write_report(text, args.out or os.path.join("out", "bench", f"bead_group_{args.device.replace(':', '')}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
