"""Steady flows of the paper frame against their analytic solutions (lattice units).

Geometry: walls at x = +-d (nx = 2 d), flow along y, ny = nz = 1 unless the test is about 3D
index arithmetic. Runs last long enough for the slowest hydrodynamic mode, decaying as
exp(-nu (pi / 2 d)^2 t), to fall below round-off.
"""
import math

import numpy as np
import pytest
import warp as wp

from lbib import flows
from lbib.fluid import FluidModel, FluidSolver


def decay_steps(d: float, nu: float, efolds: float = 36.0, width_factor: float = 2.0) -> int:
    """Steps for the slowest mode of a channel of width width_factor * d to decay by e^-efolds."""
    width = width_factor * d
    return int(efolds * width**2 / (math.pi**2 * nu)) + 100


def run(solver: FluidSolver, steps: int, u_init=None):
    a, b = solver.state_pair()
    solver.init_equilibrium(a, u=u_init)  # density rho0 of the model
    for _ in range(steps):
        solver.step(a, b)
        a, b = b, a
    return a


def profile_y(solver: FluidSolver, state) -> np.ndarray:
    return solver.fields(state)["u"][:, 0, 0, 1].astype(np.float64)


@pytest.mark.parametrize("tau,rho0", [(0.6, 1.0), (0.8, 1.0), (1.0, 1.0), (1.5, 1.0), (0.8, 0.7)])
def test_poiseuille_trt_magic_is_exact(device, tau, rho0):
    """TRT, Lambda = 3/16, halfway bounce-back: the steady profile is the parabola
    u0 (1 - x^2/d^2) with walls exactly at +-d, to round-off (float64), for every tau (and a
    reference density rho0 != 1 with g = 2 rho0 nu u0 / d^2); the cross-stream components vanish
    and the density stays rho0."""
    d, u0 = 4, 0.05
    model = flows.poiseuille_model(d, u0, tau, collision="trt", dtype=wp.float64, device=device, rho0=rho0)
    solver = FluidSolver(model)
    state = run(solver, decay_steps(d, model.nu))
    fields = solver.fields(state)
    exact = flows.poiseuille_profile(model.x_coordinates(), u0, d)
    np.testing.assert_allclose(fields["u"][:, 0, 0, 1], exact, rtol=0, atol=1e-12 * u0)
    np.testing.assert_allclose(fields["u"][:, 0, 0, [0, 2]], 0.0, atol=1e-15)
    np.testing.assert_allclose(fields["rho"], rho0, atol=1e-13)


def test_poiseuille_bgk_second_order(device):
    """BGK (tau = 0.8, Lambda = 0.09 != 3/16): the wall slips by an amount fixed in lattice units, so
    the relative L2 error of the steady profile falls as d^-2. Measured here (cpu, float64):
    d = 4, 8, 16 -> error 1.112e-02, 2.781e-03, 6.954e-04, fitted order p = 1.9999."""
    tau, u0 = 0.8, 0.05
    widths = [4, 8, 16]
    errors = []
    for d in widths:
        model = flows.poiseuille_model(d, u0, tau, collision="bgk", device=device, dtype=wp.float64)
        solver = FluidSolver(model)
        exact = flows.poiseuille_profile(model.x_coordinates(), u0, d)
        state = run(solver, decay_steps(d, model.nu, efolds=22.0), u_init=np.stack([0 * exact, exact, 0 * exact], -1))
        u = profile_y(solver, state)
        errors.append(np.linalg.norm(u - exact) / np.linalg.norm(exact))
    p = -np.polyfit(np.log(widths), np.log(errors), 1)[0]
    assert 1.8 < p < 2.2, (errors, p)
    assert errors[0] > 1e-3  # BGK is not exact at this tau (a test that could not fail otherwise)


def test_trt_with_bgk_magic_equals_bgk(device):
    """TRT with Lambda = (tau - 1/2)^2 has tau- = tau+, i.e. it is BGK: same steady state (including
    the forcing of the even and odd parts), to round-off."""
    d, u0, tau = 3, 0.04, 1.3
    out = []
    for coll, magic in (("bgk", None), ("trt", (tau - 0.5) ** 2)):
        model = flows.poiseuille_model(d, u0, tau, collision=coll, magic=magic, device=device, dtype=wp.float64)
        solver = FluidSolver(model)
        out.append(profile_y(solver, run(solver, 300)))
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-15)
    assert np.abs(out[0] - flows.poiseuille_profile(np.arange(-2.5, 3), u0, d)).max() > 1e-4


@pytest.mark.parametrize("collision,tau,rho0", [("trt", 0.7, 1.0), ("bgk", 1.2, 1.0), ("trt", 0.9, 2.5)])
def test_couette_linear_to_roundoff(device, collision, tau, rho0):
    """Walls moving at -+gammadot d: the steady profile is gammadot x to round-off (float64) for
    BGK and TRT (no curvature, so no tau-dependent wall slip), also at a reference density
    rho0 != 1, and each wall feels the viscous stress eta gammadot = rho0 nu gammadot per unit area
    (momentum exchange), equal and opposite."""
    d, gd = 4, 0.01
    model = flows.shear_model(d, gd, tau, ny=2, nz=1, collision=collision, device=device, rho0=rho0, dtype=wp.float64)
    solver = FluidSolver(model)
    state = run(solver, decay_steps(d, model.nu))
    u = solver.fields(state)["u"]
    exact = np.broadcast_to(flows.shear_profile(model.x_coordinates(), gd)[:, None, None], u[..., 1].shape)
    np.testing.assert_allclose(u[..., 1], exact, rtol=0, atol=1e-14)
    forces = solver.wall_forces(state)
    area = model.ny * model.nz
    # the fluid drags the lower wall (moving at -gd d) along +y, the upper one along -y
    assert forces["lo"][1] == pytest.approx(model.eta * gd * area, rel=1e-11)
    assert forces["hi"][1] == pytest.approx(-model.eta * gd * area, rel=1e-11)
    np.testing.assert_allclose(forces["lo"][0], -rho0 * area / 3.0, rtol=1e-12)  # rest pressure c_s^2 rho0


@pytest.mark.parametrize("collision", ["trt", "bgk"])
def test_momentum_balance_body_force_equals_wall_shear(device, collision):
    """Steady Poiseuille: the total body force g * (number of nodes) equals the y-force the fluid
    exerts on both walls (momentum exchange at the bounce-back links), to round-off, for BGK too
    although its profile slips; the x-forces (pressure) cancel. With TRT the wall stress also
    equals eta du/dx at x = +-d from a parabola fitted to the profile."""
    d, u0, tau = 4, 0.03, 1.1
    model = flows.poiseuille_model(d, u0, tau, ny=1, nz=2, collision=collision, device=device, dtype=wp.float64)
    solver = FluidSolver(model)
    state = run(solver, decay_steps(d, model.nu))
    forces = solver.wall_forces(state)
    total_body = model.body_force[1] * model.ncell
    assert forces["lo"][1] + forces["hi"][1] == pytest.approx(total_body, rel=1e-12)
    assert forces["lo"][1] == pytest.approx(forces["hi"][1], rel=1e-12)
    assert forces["lo"][0] + forces["hi"][0] == pytest.approx(0.0, abs=1e-13)
    if collision == "trt":
        x = model.x_coordinates()
        coef = np.polyfit(x, profile_y(solver, state), 2)
        slope = np.polyval(np.polyder(coef), [-d, d])
        area = model.ny * model.nz
        # the fluid pushes each wall along +y with eta |du/dx|
        np.testing.assert_allclose([forces["lo"][1], forces["hi"][1]], model.eta * np.abs(slope) * area, rtol=1e-10)


def test_mass_conserved_to_roundoff(device):
    """Total mass is invariant under every ingredient at once (moving walls, specular wall, body
    force, a random force field, random initial density), to float64 round-off."""
    for walls, uw in (("two", (0.02, -0.03)), ("one", (0.03, 0.0)), ("none", (0.0, 0.0))):
        model = FluidModel(6, 3, 4, 0.73, collision="trt", walls=walls, wall_velocity=uw,
                           body_force=(1e-5, 2e-5, -1e-5), force_field=True, device=device, dtype=wp.float64)
        solver = FluidSolver(model)
        a, b = solver.state_pair()
        rng = np.random.default_rng(3)
        a.force.assign(1e-4 * rng.standard_normal((model.ncell, 3)))
        solver.init_equilibrium(a, rho=1.0 + 0.01 * rng.standard_normal((6, 3, 4)), u=0.02 * rng.standard_normal((6, 3, 4, 3)))
        m0 = solver.total_mass(a)
        for _ in range(200):
            solver.step(a, b)
            a, b = b, a
        assert abs(solver.total_mass(a) - m0) < 1e-12 * m0, (walls, solver.total_mass(a) - m0)
        assert abs(m0 - model.ncell) > 1e-3  # the density really was perturbed


def test_single_wall_free_slip_is_half_poiseuille(device):
    """walls="one": no-slip at x = -d, specular at x = +d. Under a uniform force the steady profile
    is u_max (x + d)(3 d - x) / (4 d^2), half of a Poiseuille flow of width 4 d; with TRT 3/16 to
    round-off. The specular wall takes no y-force, so the no-slip wall balances the whole body force."""
    d, umax, tau = 3, 0.06, 0.9
    nu = (tau - 0.5) / 3
    g = flows.free_slip_body_force(umax, d, nu)
    model = FluidModel(2 * d, 1, 1, tau, walls="one", body_force=(0.0, g, 0.0), device=device, collision="trt", dtype=wp.float64)
    solver = FluidSolver(model)
    state = run(solver, decay_steps(d, nu, width_factor=4.0))
    u = profile_y(solver, state)
    np.testing.assert_allclose(u, flows.free_slip_poiseuille_profile(model.x_coordinates(), umax, d), rtol=0, atol=1e-12 * umax)
    forces = solver.wall_forces(state)
    assert forces["hi"][1] == 0.0
    assert forces["lo"][1] == pytest.approx(g * model.ncell, rel=1e-12)


def test_uniform_force_field_equals_body_force(device):
    """A force field equal to g at every node gives the same populations as the uniform body force g
    (both go through the same Guo term), with TRT and walls, to round-off."""
    d, u0, tau = 3, 0.04, 0.8
    g = flows.poiseuille_body_force(u0, d, (tau - 0.5) / 3)
    m_body = FluidModel(2 * d, 2, 1, tau, body_force=(0.0, g, 0.0), device=device, collision="trt", dtype=wp.float64)
    m_field = FluidModel(2 * d, 2, 1, tau, force_field=True, device=device, collision="trt", dtype=wp.float64)
    results = []
    for model in (m_body, m_field):
        solver = FluidSolver(model)
        a, b = solver.state_pair()
        if model.force_field:
            a.force.fill_(model.vec3(0.0, g, 0.0))
        for _ in range(150):
            solver.step(a, b)
            a, b = b, a
        results.append((solver.populations(a), solver.fields(a)["u"]))
    np.testing.assert_allclose(results[1][0], results[0][0], rtol=0, atol=1e-16)
    np.testing.assert_allclose(results[1][1], results[0][1], rtol=0, atol=1e-16)
    assert results[0][1][:, :, :, 1].max() > 0.5 * u0  # the flow really developed


def test_poiseuille_float32(device):
    """float32 with TRT 3/16: the parabola to float32 accuracy (relative 1e-5 of u0), thanks to the
    populations being stored shifted by their weights."""
    d, u0, tau = 4, 0.05, 0.8
    model = flows.poiseuille_model(d, u0, tau, collision="trt", dtype=wp.float32, device=device)
    solver = FluidSolver(model)
    state = run(solver, decay_steps(d, model.nu, efolds=20.0))
    u = solver.fields(state)["u"]
    assert u.dtype == np.float32
    err = np.abs(u[:, 0, 0, 1] - flows.poiseuille_profile(model.x_coordinates(), u0, d)).max()
    assert err < 1e-5 * u0, err


def test_3d_box_equals_1d(device):
    """The same channel in a 1 x 1 and in a 3 x 5 (y, z) cross-section, driven along y and z at
    once: every column of the 3D box equals the 1D profile to round-off, and both components are
    the exact parabola (tests the y/z index arithmetic and wraps of the fused kernel)."""
    d, tau = 3, 0.95
    nu = (tau - 0.5) / 3
    gy, gz = flows.poiseuille_body_force(0.04, d, nu), flows.poiseuille_body_force(-0.02, d, nu)
    res = []
    for ny, nz in ((1, 1), (3, 5)):
        model = FluidModel(2 * d, ny, nz, tau, body_force=(0.0, gy, gz), device=device, collision="trt", dtype=wp.float64)
        solver = FluidSolver(model)
        res.append(solver.fields(run(solver, decay_steps(d, nu)))["u"])
    u1, u3 = res
    np.testing.assert_allclose(u3, np.broadcast_to(u1, u3.shape), rtol=0, atol=1e-15)
    x = np.arange(-d + 0.5, d)
    np.testing.assert_allclose(u1[:, 0, 0, 1], flows.poiseuille_profile(x, 0.04, d), atol=1e-13)
    np.testing.assert_allclose(u1[:, 0, 0, 2], flows.poiseuille_profile(x, -0.02, d), atol=1e-13)


def test_quiescent_and_hydrostatic(device):
    """A fluid at rest stays exactly at rest; a wall-normal body force g_x builds the hydrostatic
    balance c_s^2 d(rho)/dx = g_x with no flow (velocity at round-off)."""
    model = FluidModel(6, 1, 2, 0.8, device=device, collision="trt", dtype=wp.float64)
    solver = FluidSolver(model)
    state = run(solver, 50)
    assert not np.any(state.f.numpy())
    gx = 1e-5
    model = FluidModel(8, 1, 1, 0.8, body_force=(gx, 0.0, 0.0), device=device, collision="trt", dtype=wp.float64)
    solver = FluidSolver(model)
    fields = solver.fields(run(solver, 4000))
    rho = fields["rho"][:, 0, 0]
    np.testing.assert_allclose(np.diff(rho) / 3.0, gx, rtol=1e-6)
    np.testing.assert_allclose(fields["u"], 0.0, atol=1e-15)


def test_step_macroscopic_and_init(device):
    """step(macroscopic=True) writes the same rho, u as macroscopic() of the new state; an
    equilibrium initialisation returns its own rho and u through macroscopic() (with a force field)."""
    model = FluidModel(4, 3, 2, 0.7, wall_velocity=(0.01, 0.0), body_force=(0.0, 1e-5, 0.0), force_field=True, device=device, collision="trt", dtype=wp.float64)
    solver = FluidSolver(model)
    a, b = solver.state_pair()
    rng = np.random.default_rng(9)
    a.force.assign(1e-4 * rng.standard_normal((model.ncell, 3)))
    rho0 = 1.0 + 0.01 * rng.standard_normal((4, 3, 2))
    u0 = 0.03 * rng.standard_normal((4, 3, 2, 3))
    solver.init_equilibrium(a, rho=rho0, u=u0)
    f0 = solver.fields(a)
    np.testing.assert_allclose(f0["rho"], rho0, rtol=1e-15)
    np.testing.assert_allclose(f0["u"], u0, atol=1e-16)
    solver.step(a, b, macroscopic=True)
    rho_step, u_step = b.rho.numpy().copy(), b.u.numpy().copy()
    solver.macroscopic(b)
    np.testing.assert_allclose(b.rho.numpy(), rho_step, rtol=1e-15)
    np.testing.assert_allclose(b.u.numpy(), u_step, atol=1e-17)
    assert np.abs(u_step.reshape(u0.shape) - u0).max() > 1e-4  # the step changed the flow
    assert b.step == 1


@pytest.mark.parametrize("collision", ["bgk", "trt"])
def test_shear_wave_decay_gives_viscosity(device, collision):
    """A shear wave u_y = A sin(k x) in a periodic box decays as exp(-nu k^2 t) with
    nu = (tau - 1/2)/3: the measured rate converges to nu k^2 at second order in k (lattice
    dispersion). Measured (cpu, tau = 0.8, t = 1/(2 nu k^2)): relative rate error BGK 2.50e-2 (L = 16),
    6.20e-3 (L = 32); TRT 1.49e-2, 3.68e-3."""
    tau, amp0 = 0.8, 1e-4
    errors = []
    for L in (16, 32):
        model = FluidModel(L, 1, 1, tau, collision=collision, walls="none", device=device, dtype=wp.float64)
        solver = FluidSolver(model)
        a, b = solver.state_pair()
        x = model.x_coordinates()
        k = 2 * np.pi / L
        u = np.zeros((L, 3))
        u[:, 1] = amp0 * np.sin(k * x)
        solver.init_equilibrium(a, u=u)
        steps = int(0.5 / (model.nu * k * k))
        for _ in range(steps):
            solver.step(a, b)
            a, b = b, a
        amp = 2.0 * np.mean(solver.fields(a)["u"][:, 0, 0, 1] * np.sin(k * x))
        errors.append(-np.log(amp / amp0) / steps / (model.nu * k * k) - 1.0)
    assert abs(errors[1]) < 0.01, errors
    p = np.log2(errors[0] / errors[1])
    assert 1.8 < p < 2.2, (errors, p)
