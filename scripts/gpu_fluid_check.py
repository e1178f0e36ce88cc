"""GPU check of the lbib fluid: the physics checks of tests/test_lbm_*.py on cuda:0, then the benchmark.

Run from the repository root on a machine with a GPU:

    python scripts/gpu_fluid_check.py                 # checks + benchmark 64^3, 128^3, 256^3
    python scripts/gpu_fluid_check.py --no-pytest     # skip the pytest pass on cuda:0
    python scripts/gpu_fluid_check.py --sizes 256     # benchmark sizes
    python scripts/gpu_fluid_check.py --bench-out $OUT/fluid_gpu.md   # through the device tool

It prints one compact table of checks (measured value, tolerance, PASS/FAIL), the pytest summary of
the cuda:0-parametrised fluid tests, and the benchmark table (also written to
docs/bench/fluid_<gpu name>.md), ending with the issue's target: float32 and float64 at 256^3 reaching
at least 90 % of the roofline of the measured copy bandwidth. Exit status 1 if any check fails.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys

import numpy as np
import warp as wp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from lbib import bench, flows  # noqa: E402
from lbib.fluid import FluidModel, FluidSolver  # noqa: E402
from lbib.lattice import W  # noqa: E402


def _run(solver, steps, u_init=None):
    a, b = solver.state_pair()
    if u_init is not None:
        solver.init_equilibrium(a, u=u_init)
    for _ in range(steps):
        solver.step(a, b)
        a, b = b, a
    return a


def _steps(d, nu, efolds=36.0, width=2.0):
    return int(efolds * (width * d) ** 2 / (math.pi**2 * nu)) + 100


def checks(device: str) -> list[tuple[str, float, float]]:
    """(name, measured, tolerance) rows; a check passes when measured <= tolerance."""
    rows = []
    d, u0 = 4, 0.05
    for tau in (0.6, 0.8, 1.0, 1.5):
        m = flows.poiseuille_model(d, u0, tau, dtype=wp.float64, device=device)
        s = FluidSolver(m)
        u = s.fields(_run(s, _steps(d, m.nu)))["u"][:, 0, 0, 1]
        err = np.abs(u - flows.poiseuille_profile(m.x_coordinates(), u0, d)).max() / u0
        rows.append((f"Poiseuille TRT 3/16 float64 tau={tau}: max rel. error", err, 1e-12))
    m = flows.poiseuille_model(d, u0, 0.8, dtype=wp.float32, device=device)
    s = FluidSolver(m)
    u = s.fields(_run(s, _steps(d, m.nu, 20.0)))["u"][:, 0, 0, 1]
    rows.append(("Poiseuille TRT float32 tau=0.8: max rel. error", float(np.abs(u - flows.poiseuille_profile(m.x_coordinates(), u0, d)).max() / u0), 1e-5))

    errs = []
    widths = [4, 8, 16]
    for dd in widths:
        m = flows.poiseuille_model(dd, u0, 0.8, collision="bgk", device=device)
        s = FluidSolver(m)
        ex = flows.poiseuille_profile(m.x_coordinates(), u0, dd)
        st = _run(s, _steps(dd, m.nu, 22.0), u_init=np.stack([0 * ex, ex, 0 * ex], -1))
        u = s.fields(st)["u"][:, 0, 0, 1]
        errs.append(np.linalg.norm(u - ex) / np.linalg.norm(ex))
    p = -np.polyfit(np.log(widths), np.log(errs), 1)[0]
    rows.append((f"BGK Poiseuille order (errors {', '.join(f'{e:.3e}' for e in errs)}): |p - 2|", abs(p - 2.0), 0.2))

    m = flows.shear_model(4, 0.01, 0.7, ny=2, device=device)
    s = FluidSolver(m)
    st = _run(s, _steps(4, m.nu))
    u = s.fields(st)["u"][..., 1]
    rows.append(("Couette TRT float64: max abs. error", float(np.abs(u - flows.shear_profile(m.x_coordinates(), 0.01)[:, None, None]).max()), 1e-14))

    m = flows.poiseuille_model(4, 0.03, 1.1, nz=2, collision="bgk", device=device)
    s = FluidSolver(m)
    st = _run(s, _steps(4, m.nu))
    fw = s.wall_forces(st)
    tot = m.body_force[1] * m.ncell
    rows.append(("momentum balance BGK: |F_walls - F_body| / F_body", abs(fw["lo"][1] + fw["hi"][1] - tot) / tot, 1e-12))

    m = FluidModel(6, 3, 4, 0.73, walls="two", wall_velocity=(0.02, -0.03), body_force=(1e-5, 2e-5, -1e-5), force_field=True, device=device)
    s = FluidSolver(m)
    a, b = s.state_pair()
    rng = np.random.default_rng(3)
    a.force.assign(1e-4 * rng.standard_normal((m.ncell, 3)))
    s.init_equilibrium(a, rho=1.0 + 0.01 * rng.standard_normal((6, 3, 4)))
    m0 = s.total_mass(a)
    for _ in range(200):
        s.step(a, b)
        a, b = b, a
    rows.append(("mass drift after 200 steps (relative)", abs(s.total_mass(a) - m0) / m0, 1e-12))

    # the same random 3D step on cuda and on cpu, for each wall kind (index arithmetic on the GPU)
    worst = 0.0
    for walls, uw in (("two", (0.03, -0.02)), ("one", (0.02, 0.0)), ("none", (0.0, 0.0))):
        res = []
        for dev in (device, "cpu"):
            m = FluidModel(6, 5, 7, 0.7, walls=walls, wall_velocity=uw, body_force=(1e-5, -2e-5, 3e-5), force_field=True, device=dev)
            s = FluidSolver(m)
            a, b = s.state_pair()
            r = np.random.default_rng(11)
            a.f.assign((W[:, None] * 0.2 * r.uniform(-1, 1, (19, m.ncell))))
            a.force.assign(1e-3 * r.standard_normal((m.ncell, 3)))
            for _ in range(5):
                s.step(a, b)
                a, b = b, a
            res.append(a.f.numpy())
        worst = max(worst, float(np.abs(res[0] - res[1]).max()))
    rows.append(("cuda vs cpu, 5 random 3D steps, 3 wall kinds: max |df|", worst, 1e-15))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--no-pytest", action="store_true")
    ap.add_argument("--no-bench", action="store_true")
    ap.add_argument("--bench-out", default=None,
                    help="benchmark markdown (default docs/bench/fluid_<gpu>.md; on the device tool use $OUT/...)")
    args = ap.parse_args(argv)
    wp.init()
    dev = wp.get_device(args.device)
    print(f"device: {args.device} = {bench.device_name(dev)}; Warp {wp.__version__}")
    ok = True

    rows = checks(args.device)
    width = max(len(r[0]) for r in rows)
    print("\n| check | measured | tolerance | result |\n|---|---:|---:|---|")
    for name, val, tol in rows:
        passed = bool(val <= tol)
        ok &= passed
        print(f"| {name:<{width}} | {val:.3e} | {tol:.0e} | {'PASS' if passed else 'FAIL'} |")

    if not args.no_pytest:
        tests = sorted(os.path.join("tests", f) for f in os.listdir("tests") if f.startswith("test_lbm_"))
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-k", "cuda", *tests], capture_output=True, text=True)
        tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-500:]
        print(f"\npytest {' '.join(tests)} -k cuda: {tail}")
        ok &= proc.returncode == 0
        if proc.returncode != 0:
            print(proc.stdout[-4000:])

    if not args.no_bench:
        out = args.bench_out or os.path.join("docs", "bench", f"fluid_{bench._slug(bench.device_name(dev))}.md")
        # the default launch and the variants (block 128/512, grid-stride) at each size, no coupled step
        bench.main(["--device", args.device, "--sizes", *map(str, args.sizes), "--shapes", "120x100x100",
                    "--variants", "--no-coupled", "--out", out])
        copy_bw = bench.measure_copy_bandwidth(dev)
        rows = bench.run_fluid_benchmark(args.device, [256], ["float32", "float64"], copy_bandwidth=copy_bw)
        for r in rows:
            print(f"target {r['precision']} 256^3 >= 90 % of its copy-bandwidth roofline: "
                  f"{100 * r['roofline_fraction']:.1f} % -> {'MET' if r['roofline_fraction'] >= 0.9 else 'NOT MET'}")
    print("ALL CHECKS PASS" if ok else "SOME CHECKS FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
