"""Timing and self-check of the particle force terms on one device (for the GPU runs).

Usage: ``python -m bead_model.particles.benchmark [--device cuda:0] [--repeat 200]``.
For the paper's ring (N = 16) and capsules (N = 642, 2562) in float32 and float64 it prints the time
per ``ParticleModel.compute_forces`` call (plain launches, and replayed as a CUDA graph on CUDA), and
checks that the forces on a randomly deformed shape match the float64 CPU result and have no net force.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from .checks import forces_numpy
from .model import build_capsule, build_ring

PAPER_RING = dict(n_beads=16, bond_length=2.5, spring_k=0.175, bending=6.0, external_force=(0.0, -0.01, 0.0))
PAPER_CAPSULE = dict(edge_length=1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0,
                     external_force=(0.0, -0.01, 0.0))


def _cases():
    yield "ring N=16", lambda dtype, device: build_ring(**PAPER_RING, dtype=dtype, device=device)
    for n in (642, 2562):
        yield f"capsule N={n}", lambda dtype, device, n=n: build_capsule(n, **PAPER_CAPSULE, dtype=dtype,
                                                                         device=device)


def run(device: str = "cpu", repeat: int = 200) -> list[dict]:
    """Time ``compute_forces`` for each case and dtype on ``device``; returns one dict per row.

    Keys: case, dtype, us_per_call (plain launches), us_per_call_graph (CUDA graph replay, or None),
    max_rel_err_vs_cpu64 (max |F - F_ref| / max |F_ref| against float64 on the CPU),
    net_internal_force (|sum of forces - F_ext| / max |F|).
    """
    rows = []
    rng = np.random.default_rng(0)
    for name, make in _cases():
        ref_model = make(wp.float64, "cpu")
        x = ref_model.reference_positions + 0.1 * rng.standard_normal(ref_model.reference_positions.shape)
        f_ref = forces_numpy(ref_model, x)
        for dtype in (wp.float32, wp.float64):
            m = make(dtype, device)
            pos = m.positions_array(x)
            out = m.zeros_forces()
            m.compute_forces(pos, out)  # compile / warm up
            wp.synchronize_device(m.device)
            t0 = time.perf_counter()
            for _ in range(repeat):
                m.compute_forces(pos, out)
            wp.synchronize_device(m.device)
            plain = (time.perf_counter() - t0) / repeat * 1e6
            graph_us = None
            if m.device.is_cuda:
                with wp.ScopedCapture(device=m.device) as capture:
                    m.compute_forces(pos, out)
                wp.synchronize_device(m.device)
                t0 = time.perf_counter()
                for _ in range(repeat):
                    wp.capture_launch(capture.graph)
                wp.synchronize_device(m.device)
                graph_us = (time.perf_counter() - t0) / repeat * 1e6
            f = out.numpy().astype(np.float64)
            scale = np.abs(f_ref).max()
            fext = np.asarray(PAPER_RING["external_force"])
            rows.append(dict(case=name, dtype=dtype.__name__, us_per_call=plain, us_per_call_graph=graph_us,
                             max_rel_err_vs_cpu64=float(np.abs(f - f_ref).max() / scale),
                             net_internal_force=float(np.abs(f.sum(axis=0) - fext).max() / scale)))
    return rows


def main(argv=None) -> None:
    """Command-line entry: print one line per case and dtype."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--repeat", type=int, default=200)
    a = p.parse_args(argv)
    if a.repeat < 1:
        raise ValueError(f"repeat must be >= 1, got repeat={a.repeat}")
    for r in run(a.device, a.repeat):
        g = "     -    " if r["us_per_call_graph"] is None else f"{r['us_per_call_graph']:9.1f} "
        print(f"{a.device:8s} {r['case']:16s} {r['dtype']:8s} {r['us_per_call']:9.1f} us/call  graph {g}us  "
              f"rel.err vs cpu64 {r['max_rel_err_vs_cpu64']:.1e}  net internal force {r['net_internal_force']:.1e}")


if __name__ == "__main__":
    main()
