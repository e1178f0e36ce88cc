"""GPU check of the bead solver (for the lead engineer; needs cuda:0).

    python scripts/gpu_bead_check.py [--no-pytest] [--quick]

1. Mobility kernels on cuda:0 against the numpy dense reference (Oseen, one wall, two walls;
   float64 and float32; N = 64 random beads and the N = 642 capsule mesh).
2. ``BeadSolver.advance`` with CUDA-graph pair replay against the plain step loop.
3. The bead tests (tests/test_mobility.py, tests/test_bead_*.py) with the cuda device fixture.
4. The step-time benchmark on cuda:0 and on cpu, written to out/bench/bead_cuda0.md and
   out/bench/bead_cpu.md (the same machine, so the two tables are comparable).
Exits non-zero if any check fails.
"""
import os
import subprocess
import sys

import numpy as np
import warp as wp

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from bead_model import bench  # noqa: E402
from bead_model.flows import PoiseuilleFlow  # noqa: E402
from bead_model.mobility import Blake, Oseen, channel_walls, lower_wall  # noqa: E402
from bead_model.particles import build_capsule, build_ring  # noqa: E402
from bead_model.solver import BeadSolver  # noqa: E402


def check_mobility(device) -> bool:
    ok = True
    rng = np.random.default_rng(0)
    configs = {"random64": np.column_stack([rng.uniform(-9, 9, 64), rng.uniform(-20, 20, (64, 2))]),
               "capsule642": build_capsule(642, 1.0).reference_positions + np.array([20.0, 0.0, 0.0])}
    for cname, p in configs.items():
        F = rng.normal(size=p.shape)
        for mob in [Oseen(0.3), Blake(0.3, 1.0, lower_wall(40.0)), Blake(0.3, 1.0, channel_walls(40.0))]:
            ref = (mob.dense(p) @ F.ravel()).reshape(-1, 3)
            for vec, tol in [(wp.vec3d, 1e-12), (wp.vec3f, 1e-4)]:
                x = wp.array(p, dtype=vec, device=device)
                f = wp.array(F, dtype=vec, device=device)
                u = wp.empty_like(x)
                mob.velocities(x, f, u)
                err = np.abs(u.numpy() - ref).max() / np.abs(ref).max()
                good = err < tol
                ok &= good
                print(f"mobility {cname:10s} {type(mob).__name__:5s} walls={len(mob.walls)} {vec.__name__}: "
                      f"max rel err {err:.2e} {'OK' if good else 'FAIL'}")
    return ok


def check_graph(device) -> bool:
    ring = build_ring(16, 2.5, spring_k=0.175, bending=6.0, external_force=(0.0, -0.01, 0.0), device=device)
    solver = BeadSolver(ring, Blake(0.5, 1.0, channel_walls(20.0)), PoiseuilleFlow(0.5, 20.0), "heun")
    a, b = solver.new_state(offset=(4.0, 0.0, 0.0)), solver.new_state(offset=(4.0, 0.0, 0.0))
    for _ in range(101):
        solver.step(a, b, 0.5)
        a, b = b, a
    c, d = solver.new_state(offset=(4.0, 0.0, 0.0)), solver.new_state(offset=(4.0, 0.0, 0.0))
    res = solver.advance(c, d, 101, 0.5, use_graph=True)
    err = np.abs(res.positions_numpy() - a.positions_numpy()).max()
    good = err < 1e-12 and res.step == 101
    print(f"graph replay vs step loop (101 Heun steps): max abs diff {err:.2e}, step {res.step} "
          f"{'OK' if good else 'FAIL'}")
    return good


def main() -> int:
    wp.init()
    if not wp.is_cuda_available():
        print("no CUDA device: nothing to check")
        return 1
    device = "cuda:0"
    ok = check_mobility(device)
    ok &= check_graph(device)
    if "--no-pytest" not in sys.argv:
        files = ["tests/test_mobility.py"] + sorted(
            os.path.join("tests", f) for f in os.listdir("tests") if f.startswith("test_bead_"))
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", *files])
        print(f"pytest {' '.join(files)}: rc = {rc}")
        ok &= rc == 0
    quick = "--quick" in sys.argv
    for dev in [device, "cpu"]:
        argv = ["--device", dev] + (["--quick"] if quick else [])
        bench.main(argv)
    print("ALL OK" if ok else "SOME CHECKS FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
