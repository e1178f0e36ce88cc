"""The coupled IBM-LBM step: physics checks at CI size (lattice units, dx = dt = 1).

- passive markers in a uniform flow move with the flow (every kernel, Euler and AB2);
- a capsule at rest in quiescent fluid stays at rest; a perturbed one relaxes back to its
  reference sphere without drifting (internal forces carry no net force) and keeps its volume;
- surface and interior F_g put the same momentum into the fluid (exactly n F_g after n steps);
  the counter force of a periodic box keeps the total momentum at zero;
- the interior marking of a sheared (deformed) capsule matches its enclosed volume;
- tank-treading capsule in linear shear: the shape's Taylor deformation D ~ (25/12) Ca R_h/R (the
  small-deformation law at the IBM capsule's effective Ca; see the test's docstring), linear in Ca,
  inclined near pi/4;
- sedimentation in a periodic box: Hasimoto's correction gives the same hydrodynamic radius at
  two box sizes;
- run(n) reproduces n single steps bit for bit (CUDA-graph replay on the GPU).
"""
import math

import numpy as np
import pytest
import warp as wp

from bead_model.particles import surface_area, vertex_taylor_deformation, volume
from bead_model.particles.shape import shape_inclination_angle, shape_taylor_deformation
from bead_model.particles.model import build_capsule, build_ring
from lbib.coupled import IBMSolver
from lbib.flows import shear_model, shear_profile
from lbib.fluid import FluidModel, FluidSolver


def _periodic(n, device, dtype=wp.float64):
    return FluidSolver(FluidModel(n, n, n, 1.0, walls="none", force_field=True, dtype=dtype,
                                  device=device, collision="trt"))


def _fluid_momentum(fs, state):
    # total momentum of the stored post-collision populations (stored as f - w, whose rest part
    # carries no momentum: summing the shifted values avoids the round-off of the rest weights)
    from lbib.lattice import C
    f = state.fluid.f.numpy().astype(np.float64)
    return np.einsum("qc,qa->a", f, C.astype(np.float64))


@pytest.mark.parametrize("delta,advection", [("trilinear", "euler"), ("roma", "euler"),
                                             ("peskin", "euler"), ("peskin", "ab2")])
def test_markers_move_with_uniform_flow(device, delta, advection):
    fs = _periodic(8, device)
    ring = build_ring(n_beads=3, bond_length=2.0, device=device)  # no terms: passive markers
    s = IBMSolver(fs, ring, delta=delta, advection=advection)
    x0 = ring.reference_positions + np.array([-3.7, 7.2, 0.3])  # next to the periodic seams
    a, b = s.state_pair(x0)
    u0 = np.array([0.01, 0.02, -0.015])
    fs.init_equilibrium(a.fluid, u=u0)
    out = s.run(a, b, 301)
    assert out is b and out.step == 301
    np.testing.assert_allclose(s.positions(out), x0 + 301 * u0, atol=1e-10)


def test_capsule_at_rest_and_relaxation(device):
    fs = _periodic(12, device)
    cap = build_capsule(162, 1.0, shear_modulus=0.05, volume_modulus=0.5, device=device)
    s = IBMSolver(fs, cap, delta="peskin")
    c = np.array([0.3, 6.1, 5.8])
    x0 = cap.reference_positions + c
    a, b = s.state_pair(x0)
    out = s.run(a, b, 1000)
    # the stress-free capsule in fluid at rest: nothing moves (no spurious force or current)
    assert np.max(np.abs(s.positions(out) - x0)) < 1e-12

    # perturbed (stretched along x, squeezed along y and z, volume kept): relaxes to the sphere and
    # keeps its volume; placed where mesh and lattice share their mirror planes, its centre may not
    # move (a stencil offset or an asymmetric spreading/interpolation pair would push it)
    c = np.array([0.0, 6.0, 6.0])
    stretch = np.array([1.08, 1 / math.sqrt(1.08), 1 / math.sqrt(1.08)])
    xp = cap.reference_positions * stretch + c
    a, b = s.state_pair(xp)
    V0 = volume(cap.reference_positions, cap.triangles_np)
    # the mesh itself returns to its reference (checked vertex by vertex below), so the vertex
    # cloud's D is the measure here; equal to the shape's for the affine start, it reads 1.9e-3 D0
    # after 600 steps (the shape's D 2.3e-3 D0)
    D0 = vertex_taylor_deformation(xp)
    out = s.run(a, b, 600)
    x = s.positions(out)
    assert D0 > 0.035 and vertex_taylor_deformation(x) < 2e-3 * D0
    np.testing.assert_allclose(x.mean(axis=0), c, atol=1e-11)
    assert abs(volume(x, cap.triangles_np) / V0 - 1) < 2e-3
    assert np.max(np.abs((x - c) - cap.reference_positions)) < 0.01


def test_surface_and_interior_force_same_momentum(device):
    Fg = np.array([0.0, -2e-4, 0.0])
    moms, centres = [], []
    for mode in ("surface", "interior"):
        fs = _periodic(12, device)
        ext = Fg if mode == "surface" else None
        cap = build_capsule(162, 1.0, shear_modulus=0.05, volume_modulus=0.5, external_force=ext,
                            device=device)
        s = IBMSolver(fs, cap, delta="peskin", counter_force=False,
                      interior_force=Fg if mode == "interior" else None)
        assert (s.marker is None) == (mode == "surface")
        a, b = s.state_pair(cap.reference_positions + np.array([0.0, 6.0, 6.0]))
        out = s.run(a, b, 40)
        moms.append(_fluid_momentum(fs, out))
        centres.append(s.center(out))
        np.testing.assert_allclose(moms[-1], 40 * Fg, atol=1e-13)
    np.testing.assert_allclose(moms[0], moms[1], atol=1e-13)
    # both variants push the capsule the same way (downwards, along F_g)
    assert centres[0][1] < 6.0 and centres[1][1] < 6.0
    # with the counter force of a periodic box the total momentum stays zero
    fs = _periodic(12, device)
    cap = build_capsule(162, 1.0, shear_modulus=0.05, volume_modulus=0.5, device=device)
    s = IBMSolver(fs, cap, interior_force=Fg)
    assert s.counter_force
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, 6.0, 6.0]))
    out = s.run(a, b, 40)
    np.testing.assert_allclose(_fluid_momentum(fs, out), 0.0, atol=1e-13)


def _shear_run(device, Ca, d=8, n=16, steps=600, gammadot=0.005):
    model = shear_model(d, gammadot, 1.0, ny=n, nz=n, force_field=True, collision="trt", device=device, dtype=wp.float64)
    fs = FluidSolver(model)
    R = build_capsule(162, 1.0).radius
    G = model.eta * gammadot * R / Ca
    cap = build_capsule(162, 1.0, shear_modulus=G, volume_modulus=1.0, device=device)
    # a zero interior force builds the marker, used below to check the inside test on the
    # deformed shape (it adds nothing to the fluid)
    s = IBMSolver(fs, cap, delta="peskin", interior_force=(0.0, 0.0, 0.0))
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, n / 2, n / 2]))
    u = np.zeros((2 * d, 3))
    u[:, 1] = shear_profile(model.x_coordinates(), gammadot)
    fs.init_equilibrium(a.fluid, u=u)
    out = s.run(a, b, steps)
    return s, out, cap


#: hydrodynamic radius over mesh radius of the N = 162 capsule (R = 3.32) with the Peskin kernel:
#: R_h = 4.048 in test_hasimoto_sedimentation (which checks this value); docs/accuracy.md: 1.21
RH_OVER_R = 1.22


def test_taylor_deformation_in_shear(device):
    """Shape Taylor deformation of a tank-treading capsule in shear against small-deformation theory.

    Theory (Barthes-Biesel & Rallison 1981): D = (5/4) (2 + nu_s)/(1 + nu_s) Ca with
    Ca = eta gammadot R / G_s; the neo-Hookean membrane has nu_s = 1/2 (area modulus 3 G_s), hence
    D = (25/12) Ca. The often quoted "D = 25/4 Ca" uses Ca built with E_s = 3 G_s instead
    (Ramanujan & Pozrikidis 1998). D is the SHAPE's (enclosed-volume second moments,
    bead_model.particles.shape), not the vertex cloud's, which the tank-treading reads low.

    Resolution bias: at R = 3.32 the IBM capsule is hydrodynamically larger than its mesh,
    R_h/R = 1.22 (RH_OVER_R), and it deforms like a capsule of that radius, at Ca_eff = Ca R_h/R
    (docs/accuracy.md: D / (R_h/R) = 0.87-0.91 over R = 3.3-13.3 where D / ((25/12) Ca) falls from
    1.05 to 0.94). So the expected value is D / ((25/12) Ca) = R_h/R, not 1. Measured here (CPU,
    float64, 600 steps) D / ((25/12) Ca) = 1.233 and 1.228 at Ca = 0.0125 and 0.025, i.e.
    D / ((25/12) Ca_eff) = 1.011 and 1.007. The same run at d = 20 (R/d = 0.17) gives 0.966: the
    walls (R/d = 0.28 here) add 4-5 %. (docs/accuracy.md's 1.05 at R = 3.3, converged 0.90, is a
    capsule with bending kappa / (G_s R^2) = 0.023 at Ca = 0.05; that capsule in this setup at
    d = 16 gives 1.08. This one has no bending.)

    Accepted band D / ((25/12) Ca_eff) in [0.94, 1.06]: the walls' +5 % above and the -3 % of the
    unconfined capsule below, with a 1-2 % margin. It fails the vertex measure (0.855), D from the
    squared axes (2.0), D from the x-z or y-z plane (< 0.08), a factor 2 and a Ca built on E_s
    (factor 3).
    """
    Ds = {}
    for Ca in (0.0125, 0.025):
        s, out, cap = _shear_run(device, Ca, d=12, n=24)
        x = s.positions(out)
        Ds[Ca] = shape_taylor_deformation(x, cap.triangles_np)
        theta = shape_inclination_angle(x, cap.triangles_np)
        ratio = Ds[Ca] / ((25 / 12) * Ca * RH_OVER_R)
        assert 0.94 <= ratio <= 1.06, ratio
        assert abs(theta - math.pi / 4) < 0.1, theta  # along the extensional axis as Ca -> 0
        # inside test on the deformed capsule: node count vs enclosed volume (surface-sized band)
        s.marker.mark(out.positions)
        V, A = volume(x, cap.triangles_np), surface_area(x, cap.triangles_np)
        assert abs(s.marker.n_inside() - V) < 0.25 * A
    assert abs(Ds[0.025] / Ds[0.0125] - 2.0) < 0.06  # linear in Ca


def _terminal_velocity(device, n, F, steps=1000, window=200):
    fs = _periodic(n, device)
    cap = build_capsule(162, 1.0, shear_modulus=0.05, volume_modulus=0.5,
                        external_force=(0.0, -F, 0.0), device=device)
    s = IBMSolver(fs, cap, delta="peskin")
    # off the lattice's mirror planes, so that a spurious lateral drift could show
    a, b = s.state_pair(cap.reference_positions + np.array([0.25, n / 2, n / 2 + 0.13]))
    out = s.run(a, b, steps - window)
    c0 = s.center(out)
    out2 = s.run(out, b if out is a else a, window)
    v = (s.center(out2) - c0) / window
    return -v[1], v[0], cap.radius, fs.model.eta, _fluid_momentum(fs, out2)


def test_hasimoto_sedimentation(device):
    """Terminal velocity of a sphere in a simple cubic periodic array (Hasimoto 1959, in Zick &
    Homsy 1982 / Ladd 1994): U = F / (6 pi eta R_h) K(c), K = 1 - 1.7601 c^(1/3) + c - 1.5593 c^2,
    c = (4 pi / 3) R_h^3 / L^3. The IBM sphere's hydrodynamic radius R_h is not R (the kernel
    widens it), so R_h is solved from U at each box size: Hasimoto's law holds iff both give the
    same R_h. Measured (L = 16, 24, 32): 4.043, 4.048, 4.048 (R = 3.32): agreement 0.15 %, while
    the uncorrected Stokes law gives 11.8 and 7.5 at L = 16, 24. Tolerance 1 %; the neglected
    O(c^(8/3)) term is < 1 % of K at L = 16."""
    from validation.analysis.analytic import hasimoto_radius

    F = 1e-3
    radii = []
    for L in (16, 24):
        U, vx, R, eta, mom = _terminal_velocity(device, L, F)
        np.testing.assert_allclose(mom, 0.0, atol=1e-13)  # the counter force balances F_g
        # no lateral drift by symmetry; the lattice breaks it slightly (measured 1.2e-4 U here at a
        # quarter-spacing offset, 6e-4 U with the trilinear kernel)
        assert abs(vx) < 5e-4 * U, vx / U
        radii.append(hasimoto_radius(U, F, L, eta))
        stokes = F / (6 * math.pi * eta * U)
        assert stokes > 1.5 * radii[-1]  # the periodic images matter at these sizes
    assert abs(radii[0] / radii[1] - 1) < 0.01, radii
    assert R < radii[1] < R + 1.0, radii  # the IBM capsule is a bit larger than R
    assert abs(radii[1] / R / RH_OVER_R - 1) < 0.01, radii[1] / R  # as the shear test assumes


def test_run_equals_steps(device):
    fs = _periodic(10, device, dtype=wp.float32)
    cap = build_capsule(42, 1.0, shear_modulus=0.02, volume_modulus=0.2,
                        dtype=wp.float32, device=device)
    s = IBMSolver(fs, cap, delta="roma", interior_force=(0.0, -1e-4, 0.0), advection="ab2")
    x0 = cap.reference_positions * np.array([1.1, 0.95, 1.0]) + np.array([0.2, 4.9, 5.1])
    a, b = s.state_pair(x0)
    for _ in range(7):
        s.step(a, b)
        a, b = b, a
    ref = s.positions(a).copy()
    s2 = IBMSolver(fs, cap, delta="roma", interior_force=(0.0, -1e-4, 0.0), advection="ab2")
    c, d = s2.state_pair(x0)
    out = s2.run(c, d, 7)
    assert out.step == 7 and out is d
    if device == "cpu":
        np.testing.assert_array_equal(s2.positions(out), ref)
    else:  # float32 atomics on the GPU sum in no fixed order
        np.testing.assert_allclose(s2.positions(out), ref, atol=1e-7)
    s2.check(out)
    snap = s2.snapshot(out)
    assert snap["u"].shape == (10, 10, 10, 3) and snap["inside"].sum() == s2.marker.n_inside()
    # net force on the fluid: F_g (interior) - F_g (counter force) + internal membrane forces = 0,
    # to float32 round-off of the membrane forces (~1e-2 per vertex here)
    np.testing.assert_allclose(snap["force"].reshape(-1, 3).sum(axis=0), 0.0, atol=1e-7)


def test_bad_parameters(device):
    fs = _periodic(8, device)
    cap = build_capsule(42, 1.0, shear_modulus=0.02, external_force=(0, -1e-4, 0), device=device)
    with pytest.raises(ValueError, match="delta kernel"):
        IBMSolver(fs, cap, delta="gauss")
    with pytest.raises(ValueError, match="twice"):
        IBMSolver(fs, cap, interior_force=(0, -1e-4, 0))
    with pytest.raises(ValueError, match="advection"):
        IBMSolver(fs, cap, advection="rk4")
    with pytest.raises(ValueError, match="capsule"):
        IBMSolver(fs, build_ring(4, 1.0, device=device), interior_force=(0, 1, 0))
    s = IBMSolver(fs, cap)
    a, b = s.state_pair(cap.reference_positions + 4.0)
    with pytest.raises(ValueError, match="dt"):
        s.step(a, b, dt=0.5)
    with pytest.raises(ValueError, match="positions"):
        s.new_state(a.fluid, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="force field"):
        IBMSolver(FluidSolver(FluidModel(8, 8, 8, 1.0, walls="none", device=device, collision="trt", dtype=wp.float64)), cap) \
            .state_pair(cap.reference_positions)
