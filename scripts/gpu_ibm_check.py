"""GPU check of the IBM coupling (lbib.coupled): the larger physics cases of tests/test_ibm_*.py.

Run from the repository root on a machine with a GPU (designed to finish in a few minutes on one
H100; nothing here needs more than ~1 GiB of GPU memory):

    python scripts/gpu_ibm_check.py                      # everything on cuda:0
    python scripts/gpu_ibm_check.py --no-pytest          # skip the pytest pass on cuda:0
    python scripts/gpu_ibm_check.py --vtk out/ibm_vtk    # also write a shear time series for ParaView
    python scripts/gpu_ibm_check.py --quick --device cpu # CI-sized smoke run of this script

Sections, each printed as a compact table:

1. pytest of tests/test_ibm_*.py, the cuda:0 cases (``-m gpu``).
2. CUDA graph: the coupled step replayed from a graph reproduces the plain launches and the CPU
   run (float64), and the time per coupled step with and without the graph. Then a capsule at
   rest in quiescent fluid for 50 000 steps (float64 and float32 fluid): it must not move.
3. Taylor deformation of a neo-Hookean capsule (N = 642, R = 6.64; and N = 2562, R = 13.3) in
   linear shear for several Ca = eta gammadot R / G, against the small-deformation result
   D = (25/12) Ca (Barthes-Biesel & Rallison 1981 with nu_s = 1/2; "25/4 Ca" is the same law with
   Ca built on E_s = 3 G), at two confinements R/d, with the inclination angle and the enclosed
   node count vs volume of the deformed capsule.
4. Sedimentation in a periodic box (Hasimoto 1959): the hydrodynamic radius R_h solved from the
   terminal velocity with K(c) = 1 - 1.7601 c^(1/3) + c - 1.5593 c^2 must be the same at every box
   size L; for each delta kernel.
5. Spurious lateral drift of a capsule sedimenting off the lattice's mirror planes (per kernel).
6. Sedimentation parallel to a wall (surface and interior F_g, stiff and soft capsule): lateral
   drift velocity; informative only (the paper: soft capsules drift away, rigid ones do not).

Exit status 1 if a check fails. Lattice units throughout (dx = dt = 1, tau = 1, eta = 1/6).
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np
import warp as wp
from scipy.optimize import brentq

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bead_model.particles import inclination_angle, surface_area, vertex_taylor_deformation, volume  # noqa: E402
from bead_model.particles.model import build_capsule  # noqa: E402
from lbib.coupled import IBMSolver  # noqa: E402
from lbib.flows import shear_model, shear_profile  # noqa: E402
from lbib.fluid import FluidModel, FluidSolver, kinematic_viscosity  # noqa: E402
from lbib.launch import LaunchConfig  # noqa: E402

TAU = 1.0
ETA = kinematic_viscosity(TAU)  # rho0 = 1
D_COEF = 25.0 / 12.0


def _hdr(title):
    print(f"\n=== {title} ===", flush=True)


# ------------------------------------------------------------------------------------------------
# shear
# ------------------------------------------------------------------------------------------------
def shear_case(device, n_vertices, d, n_yz, Ca, wall_speed=0.04, relax=6.0, delta="peskin",
               vtk_dir=None, dtype=wp.float64):
    """Capsule at the centre of a linear shear flow; returns a dict of measured values."""
    gammadot = wall_speed / d
    model = shear_model(d, gammadot, TAU, ny=n_yz, nz=n_yz, force_field=True, collision="trt", dtype=dtype,
                        device=device)
    fs = FluidSolver(model)
    R = build_capsule(n_vertices, 1.0).radius
    G = model.eta * gammadot * R / Ca
    cap = build_capsule(n_vertices, 1.0, shear_modulus=G, volume_modulus=1.0, device=device)
    s = IBMSolver(fs, cap, delta=delta, interior_force=(0.0, 0.0, 0.0))
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, n_yz / 2, n_yz / 2]))
    u = np.zeros((2 * d, 3))
    u[:, 1] = shear_profile(model.x_coordinates(), gammadot)
    fs.init_equilibrium(a.fluid, u=u)
    steps = int(relax / gammadot)
    chunk = max(2, (steps // 20) // 2 * 2)
    V0 = volume(cap.reference_positions, cap.triangles_np)
    t0 = time.time()
    Ds = []
    pvd = None
    if vtk_dir is not None:
        from validation.running.io.vtk import PVDCollection, write_membrane_vtp, write_vti
        os.makedirs(vtk_dir, exist_ok=True)
        pvd = PVDCollection(os.path.join(vtk_dir, "shear.pvd"))
    cur, other = a, b
    done = 0
    while done < steps:
        out = s.run(cur, other, chunk)
        if out is not cur:
            cur, other = other, cur
        done += chunk
        x = s.positions(cur)
        Ds.append(vertex_taylor_deformation(x))
        if pvd is not None:
            snap = s.snapshot(cur)
            fv = os.path.join(vtk_dir, f"fluid_{done:07d}.vti")
            mv = os.path.join(vtk_dir, f"membrane_{done:07d}.vtp")
            write_vti(fv, {"rho": snap["rho"], "u": snap["u"], "force": snap["force"],
                           "inside": snap["inside"]}, snap["origin"])
            write_membrane_vtp(mv, snap["positions"], cap.triangles_np,
                               {"velocity": snap["velocities"], "force": snap["forces"]})
            pvd.add(done, fv, part=0)
            pvd.add(done, mv, part=1)
    wall = time.time() - t0
    s.check(cur)
    x = s.positions(cur)
    tail = np.array(Ds[-5:])
    s.marker.mark(cur.positions)
    V, A = volume(x, cap.triangles_np), surface_area(x, cap.triangles_np)
    return dict(N=n_vertices, R=R, d=d, Ca=Ca, D=float(tail.mean()), D_drift=float(tail.max() - tail.min()),
                theta=inclination_angle(x), V_ratio=V / V0, inside_err=(s.marker.n_inside() - V) / A,
                steps=done, wall=wall, ncell=model.ncell)


def taylor_table(device, quick):
    _hdr("Taylor deformation in linear shear: D vs (25/12) Ca")
    if quick:
        cases = [(162, 8, 16, Ca) for Ca in (0.0125, 0.025)]
        relax = 3.0
    else:
        cases = [(642, 24, 48, Ca) for Ca in (0.00625, 0.0125, 0.025, 0.05, 0.1)]
        cases += [(642, 36, 64, Ca) for Ca in (0.0125, 0.05)]
        cases += [(2562, 48, 96, 0.025)]
        relax = 6.0
    print(f"{'N':>5} {'R':>6} {'d':>4} {'R/d':>5} {'Ca':>8} {'D':>8} {'D/Ca':>6} {'ratio':>6} "
          f"{'theta/pi':>8} {'V/V0':>8} {'(n-V)/A':>8} {'dD':>8} {'steps':>6} {'s':>6}")
    rows = []
    for N, d, nyz, Ca in cases:
        # wall speed 0.02: particle Reynolds number gammadot R^2 / nu <= 0.45 (D grows with Re)
        r = shear_case(device, N, d, nyz, Ca, relax=relax, wall_speed=0.04 if quick else 0.02)
        rows.append(r)
        print(f"{N:5d} {r['R']:6.2f} {d:4d} {r['R'] / d:5.2f} {Ca:8.5f} {r['D']:8.5f} {r['D'] / Ca:6.3f} "
              f"{r['D'] / Ca / D_COEF:6.3f} {r['theta'] / math.pi:8.4f} {r['V_ratio']:8.5f} "
              f"{r['inside_err']:8.4f} {r['D_drift']:8.1e} {r['steps']:6d} {r['wall']:6.1f}", flush=True)
    checks = []
    small = [r for r in rows if r["Ca"] <= 0.025]
    least = min(small, key=lambda r: r["R"] / r["d"])
    checks.append(("Taylor: D/(25/12 Ca), least confined, Ca <= 0.025 (|ratio - 1|)",
                   abs(least["D"] / least["Ca"] / D_COEF - 1.0), 0.15 if quick else 0.08))
    checks.append(("Taylor: inclination |theta - pi/4| at the smallest Ca",
                   abs(min(rows, key=lambda r: r["Ca"])["theta"] - math.pi / 4), 0.15))
    checks.append(("Taylor: |n_inside - V| / A (deformed capsule), worst",
                   max(abs(r["inside_err"]) for r in rows), 0.25))
    checks.append(("Taylor: |V/V0 - 1|, worst", max(abs(r["V_ratio"] - 1) for r in rows), 0.02))
    return checks


# ------------------------------------------------------------------------------------------------
# sedimentation, periodic box
# ------------------------------------------------------------------------------------------------
def _hasimoto_U(Rh, L, F):
    from validation.analysis.analytic import hasimoto_velocity

    return float(hasimoto_velocity(F, Rh, L, ETA))


def sediment_case(device, n_vertices, L, F, delta, efolds=12.0, dtype=wp.float64):
    model = FluidModel(L, L, L, TAU, walls="none", force_field=True, dtype=dtype, device=device, collision="trt")
    fs = FluidSolver(model)
    cap = build_capsule(n_vertices, 1.0, shear_modulus=0.1, volume_modulus=1.0,
                        external_force=(0.0, -F, 0.0), device=device)
    s = IBMSolver(fs, cap, delta=delta)
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, L / 2, L / 2]))
    # slowest periodic viscous mode decays like exp(-nu (2 pi / L)^2 t)
    steps = int(efolds * L**2 / (4 * math.pi**2 * model.nu)) // 2 * 2 + 400
    window = 400
    t0 = time.time()
    out = s.run(a, b, steps - window)
    y0 = s.center(out)[1]
    out = s.run(out, b if out is a else a, window)
    U = -(s.center(out)[1] - y0) / window
    wall = time.time() - t0
    Rh = brentq(lambda r: _hasimoto_U(r, L, F) - U, 0.3 * cap.radius, 3.0 * cap.radius)
    return dict(N=n_vertices, R=cap.radius, L=L, U=U, Rh=Rh, stokes=F / (6 * math.pi * ETA * U),
                steps=steps, wall=wall, delta=delta)


def hasimoto_table(device, quick):
    _hdr("Sedimentation in a periodic box: hydrodynamic radius from Hasimoto's K(c)")
    if quick:
        cases = {"peskin": (162, (16, 24))}
        F = 1e-3
    else:
        cases = {"peskin": (642, (32, 48, 64, 96)), "roma": (642, (32, 48, 64)),
                 "trilinear": (642, (32, 48, 64))}
        F = 2e-3
    print(f"{'delta':>9} {'N':>5} {'R':>6} {'L':>4} {'U':>11} {'R_h':>7} {'R_h/R':>6} {'R_Stokes':>8} "
          f"{'steps':>6} {'s':>6}")
    checks = []
    for delta, (N, sizes) in cases.items():
        rh = []
        for L in sizes:
            r = sediment_case(device, N, L, F, delta)
            rh.append(r["Rh"])
            print(f"{delta:>9} {N:5d} {r['R']:6.2f} {L:4d} {r['U']:11.4e} {r['Rh']:7.4f} "
                  f"{r['Rh'] / r['R']:6.3f} {r['stokes']:8.3f} {r['steps']:6d} {r['wall']:6.1f}", flush=True)
        spread = (max(rh) - min(rh)) / np.mean(rh)
        checks.append((f"Hasimoto {delta}: spread of R_h over L = {sizes}", spread, 0.01))
    return checks


# ------------------------------------------------------------------------------------------------
# spurious lateral drift of a sedimenting capsule off the lattice's mirror planes
# ------------------------------------------------------------------------------------------------
def lattice_drift_table(device, quick):
    _hdr("Spurious lateral drift of a sedimenting capsule vs its offset from the lattice planes")
    L, N, steps, F = (48, 642, 4000, 2e-3) if not quick else (16, 162, 800, 1e-3)
    print(f"{'delta':>9} {'offset':>6} {'U':>11} {'v_x':>11} {'v_x/U':>9}")
    checks = []
    for delta in ("trilinear", "roma", "peskin"):
        worst = 0.0
        for off in (0.0, 0.25):
            fs = FluidSolver(FluidModel(L, L, L, TAU, walls="none", force_field=True, device=device, collision="trt", dtype=wp.float64))
            cap = build_capsule(N, 1.0, shear_modulus=0.1, volume_modulus=1.0,
                                external_force=(0.0, -F, 0.0), device=device)
            s = IBMSolver(fs, cap, delta=delta)
            a, b = s.state_pair(cap.reference_positions + np.array([off, L / 2, L / 2 + 0.13]))
            out = s.run(a, b, steps // 2)
            c0 = s.center(out)
            out = s.run(out, b if out is a else a, steps // 2)
            v = (s.center(out) - c0) / (steps // 2)
            worst = max(worst, abs(v[0] / v[1]))
            print(f"{delta:>9} {off:6.2f} {v[1]:11.4e} {v[0]:11.3e} {v[0] / abs(v[1]):9.2e}", flush=True)
        checks.append((f"lattice drift {delta}: max |v_x / U|", worst, 1e-3))
    return checks


# ------------------------------------------------------------------------------------------------
# sedimentation next to a wall (paper, Fig. 4): soft capsules drift away from the wall
# ------------------------------------------------------------------------------------------------
def wall_case(device, G, mode, quick, F=4e-3):
    d, ny, nz, N = (32, 96, 64, 642) if not quick else (8, 16, 16, 42)
    model = FluidModel(2 * d, ny, nz, TAU, walls="two", force_field=True, device=device, collision="trt", dtype=wp.float64)
    fs = FluidSolver(model)
    Fg = (0.0, -F, 0.0)
    cap = build_capsule(N, 1.0, shear_modulus=G, volume_modulus=1.0,
                        external_force=Fg if mode == "surface" else None, device=device)
    # counter force: the weight is carried by the back-flow pressure gradient of a closed
    # container, not by the walls (no net flux driven along y)
    s = IBMSolver(fs, cap, interior_force=Fg if mode == "interior" else None, counter_force=True)
    x0 = -d + 1.5 * cap.radius
    a, b = s.state_pair(cap.reference_positions + np.array([x0, ny / 2, nz / 2]))
    steps = 20000 if not quick else 400
    half = steps // 2
    t0 = time.time()
    out = s.run(a, b, half)
    c1 = s.center(out)
    out = s.run(out, b if out is a else a, steps - half)
    c2 = s.center(out)
    return dict(G=G, mode=mode, h0=x0 + d, R=cap.radius, vx=(c2[0] - c1[0]) / (steps - half),
                vy=(c2[1] - c1[1]) / (steps - half), x=c2[0] + d, D=vertex_taylor_deformation(s.positions(out)),
                steps=steps, wall=time.time() - t0)


def wall_table(device, quick):
    _hdr("Sedimentation parallel to a wall (x = -d), counter force on: lateral drift (informative)")
    print(f"{'mode':>9} {'G':>7} {'h0/R':>5} {'h_end/R':>7} {'v_x':>11} {'v_y':>11} {'D':>7} {'steps':>6} {'s':>6}")
    rows = []
    for mode in ("surface", "interior"):
        for G in (0.2, 0.002):
            r = wall_case(device, G, mode, quick)
            rows.append(r)
            print(f"{mode:>9} {G:7.3f} {r['h0'] / r['R']:5.2f} {r['x'] / r['R']:7.3f} {r['vx']:11.3e} "
                  f"{r['vy']:11.3e} {r['D']:7.4f} {r['steps']:6d} {r['wall']:6.1f}", flush=True)
    for mode in ("surface", "interior"):
        stiff, soft = [r for r in rows if r["mode"] == mode]
        print(f"INFO  {mode}: soft drifts away from the wall faster than stiff: "
              f"{soft['vx'] > stiff['vx'] and soft['vx'] > 0} (v_x soft {soft['vx']:.3e}, stiff {stiff['vx']:.3e})")
    return []


# ------------------------------------------------------------------------------------------------
# capsule at rest in quiescent fluid, long run
# ------------------------------------------------------------------------------------------------
def quiescent_table(device, quick):
    _hdr("Capsule at rest in quiescent fluid (long run): drift of shape, centre and volume")
    L, N, steps = (48, 642, 50000) if not quick else (12, 162, 400)
    print(f"{'dtype':>8} {'N':>5} {'L':>4} {'steps':>6} {'max|x-x0|':>10} {'|V/V0-1|':>10} {'D':>9} {'s':>6}")
    checks = []
    for dtype in (wp.float64, wp.float32):
        fs = FluidSolver(FluidModel(L, L, L, TAU, walls="none", force_field=True, dtype=dtype, device=device, collision="trt"))
        cap = build_capsule(N, 1.0, shear_modulus=0.05, bending=0.01, volume_modulus=0.5, device=device)
        s = IBMSolver(fs, cap, delta="peskin", interior_force=(0.0, 0.0, 0.0))
        x0 = cap.reference_positions + np.array([0.3, L / 2 + 0.1, L / 2 - 0.2])
        a, b = s.state_pair(x0)
        t0 = time.time()
        out = s.run(a, b, steps)
        x = s.positions(out)
        V0 = volume(x0, cap.triangles_np)
        dx = float(np.abs(x - x0).max())
        dv = abs(volume(x, cap.triangles_np) / V0 - 1)
        name = "float64" if dtype == wp.float64 else "float32"
        print(f"{name:>8} {N:5d} {L:4d} {steps:6d} {dx:10.2e} {dv:10.2e} {vertex_taylor_deformation(x):9.2e} "
              f"{time.time() - t0:6.1f}", flush=True)
        checks.append((f"quiescent {name}: max vertex displacement", dx, 1e-9 if dtype == wp.float64 else 1e-4))
    return checks


# ------------------------------------------------------------------------------------------------
# CUDA graph consistency and timing
# ------------------------------------------------------------------------------------------------
def _graph_run(device, use_graph, steps, L=32, N=642, interior=True):
    fs = FluidSolver(FluidModel(L, L, L, TAU, walls="none", force_field=True, device=device, collision="trt", dtype=wp.float64))
    cap = build_capsule(N, 1.0, shear_modulus=0.05, volume_modulus=0.5, device=device)
    x0 = cap.reference_positions * np.array([1.1, 0.95, 1.0]) + np.array([0.3, L / 2 + 0.2, L / 2 - 0.1])
    s = IBMSolver(fs, cap, interior_force=(0.0, -1e-3, 0.0) if interior else None,
                  launch=LaunchConfig(use_graph=use_graph))
    a, b = s.state_pair(x0)
    out = s.run(a, b, steps)
    return s.positions(out)


def graph_table(device, quick):
    _hdr("Coupled step: CUDA graph replay vs plain launches vs CPU")
    checks = []
    steps = 40 if quick else 200
    xg = _graph_run(device, True, steps)
    xp = _graph_run(device, False, steps)
    checks.append(("graph vs plain launches: max |dx| (float64)", float(np.abs(xg - xp).max()), 1e-11))
    if not quick:
        xc = _graph_run("cpu", False, steps)
        checks.append(("cuda vs cpu: max |dx| (float64)", float(np.abs(xg - xc).max()), 1e-10))
    print(f"{'L':>4} {'N':>5} {'graph':>6} {'ms/step':>8} {'Mnode/s':>8}")
    for L, N in ((32, 642), (64, 642), (128, 2562)) if not quick else ((16, 162),):
        for use_graph in (False, True):
            fs = FluidSolver(FluidModel(L, L, L, TAU, walls="none", force_field=True, device=device, collision="trt", dtype=wp.float64))
            cap = build_capsule(N, 1.0, shear_modulus=0.05, volume_modulus=0.5,
                                external_force=(0.0, -1e-3, 0.0), device=device)
            s = IBMSolver(fs, cap, launch=LaunchConfig(use_graph=use_graph))
            a, b = s.state_pair(cap.reference_positions + L / 2)
            out = s.run(a, b, 20)
            wp.synchronize_device(device)
            n = 200 if not quick else 20
            t0 = time.time()
            s.run(out, b if out is a else a, n)
            wp.synchronize_device(device)
            ms = (time.time() - t0) / n * 1e3
            print(f"{L:4d} {N:5d} {str(use_graph):>6} {ms:8.3f} {L**3 / ms / 1e3:8.1f}", flush=True)
    return checks


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--quick", action="store_true", help="CI-sized cases (smoke test of the script)")
    p.add_argument("--no-pytest", action="store_true")
    p.add_argument("--no-wall", action="store_true", help="skip the sedimentation-next-to-a-wall table")
    p.add_argument("--vtk", default=None, help="write a shear time series (fluid + membrane) here")
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    t_start = time.time()
    device = args.device
    print(f"device: {wp.get_device(device)}  ({wp.get_device(device).name})")
    checks = []
    if not args.no_pytest and wp.get_device(device).is_cuda:
        _hdr("pytest -m gpu tests/test_ibm_*.py")
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "gpu", "tests/test_ibm_delta.py",
                            "tests/test_ibm_spread_interp.py", "tests/test_ibm_inside.py",
                            "tests/test_ibm_coupled.py"], capture_output=True, text=True)
        print("\n".join(r.stdout.strip().splitlines()[-15:]))
        checks.append(("pytest -m gpu exit status", float(r.returncode), 0.0))
    checks += graph_table(device, args.quick)
    checks += quiescent_table(device, args.quick)
    checks += taylor_table(device, args.quick)
    checks += hasimoto_table(device, args.quick)
    checks += lattice_drift_table(device, args.quick)
    if not args.no_wall:
        checks += wall_table(device, args.quick)
    if args.vtk:
        _hdr(f"VTK time series of a shear case -> {args.vtk}/shear.pvd")
        r = shear_case(device, 642 if not args.quick else 162, 16 if not args.quick else 8,
                       32 if not args.quick else 16, 0.05, relax=2.0, vtk_dir=args.vtk)
        print(f"written {r['steps']} steps; D = {r['D']:.4f}")
    _hdr("checks")
    ok = True
    for name, val, tol in checks:
        good = bool(val <= tol)
        ok &= good
        print(f"{'PASS' if good else 'FAIL'}  {name}: {val:.3e} (tol {tol:.1e})")
    print(f"\ntotal wall time {time.time() - t_start:.1f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
