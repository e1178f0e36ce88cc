"""Invalid fluid parameters are refused at construction, before any step, naming key and value."""
import math

import numpy as np
import pytest
import warp as wp

from lbib import flows
from lbib.fluid import MAX_LATTICE_SPEED, FluidModel, FluidSolver, kinematic_viscosity


@pytest.mark.parametrize(
    "kwargs,key",
    [
        (dict(tau=0.5), "tau"),
        (dict(tau=0.3), "tau"),
        (dict(tau=math.nan), "tau"),
        (dict(collision="mrt"), "collision"),
        (dict(magic=0.0), "magic"),
        (dict(magic=-1.0), "magic"),
        (dict(walls="three"), "walls"),
        (dict(nx=7), "nx"),
        (dict(nx=0, walls="none"), "nx"),
        (dict(ny=0), "ny"),
        (dict(nz=2.5), "nz"),
        (dict(wall_velocity=(0.0, 0.11)), "wall_velocity"),
        (dict(wall_velocity=(0.01,)), "wall_velocity"),
        (dict(walls="one", wall_velocity=(0.0, 0.01)), "wall_velocity"),
        (dict(walls="none", wall_velocity=(0.01, 0.0)), "wall_velocity"),
        (dict(body_force=(0.0, 2e-3, 0.0)), "body_force"),  # steady speed 2e-3 * 16 / (2 * 0.4 / 3) = 0.12
        (dict(body_force=(0.0, math.inf, 0.0)), "body_force"),
        (dict(dtype=wp.int32), "dtype"),
        (dict(force_field="yes"), "force_field"),
    ],
)
def test_invalid_model_parameters_are_refused(kwargs, key):
    """Each bad value raises ValueError whose message names the parameter."""
    base = dict(nx=8, ny=1, nz=1, tau=0.9, collision="trt", walls="two")
    base.update(kwargs)
    with pytest.raises(ValueError, match=key):
        FluidModel(**base)


def test_speed_limit_is_the_scene_validator_constant():
    """The limit on lattice speeds is MAX_LATTICE_SPEED = 0.1 (Mach 0.17); the steady Poiseuille
    speed implied by the body force is checked against it (just below passes, just above fails)."""
    assert MAX_LATTICE_SPEED == 0.1
    nu = (0.9 - 0.5) / 3
    g_limit = 2 * nu * MAX_LATTICE_SPEED / 16  # u0 = g d^2 / (2 nu) with d = 4
    FluidModel(8, 1, 1, 0.9, body_force=(0.0, 0.999 * g_limit, 0.0), collision="trt", dtype=wp.float64)
    with pytest.raises(ValueError, match="body_force"):
        FluidModel(8, 1, 1, 0.9, body_force=(0.0, 0.0, 1.001 * g_limit), collision="trt", dtype=wp.float64)
    with pytest.raises(ValueError, match="u0"):
        flows.poiseuille_model(4, 0.2, 0.9, collision="trt", dtype=wp.float64)
    with pytest.raises(ValueError, match="gammadot"):
        flows.shear_wall_velocities(0.03, 4)
    with pytest.raises(ValueError, match="tau"):
        flows.poiseuille_model(4, 0.01, 0.5, collision="trt", dtype=wp.float64)


def test_step_and_state_arguments_are_checked():
    """dt must be 1; a step into its own input is refused (pull scheme needs two lattices); a
    foreign force field and bad initial fields are refused."""
    model = FluidModel(4, 1, 1, 0.8, collision="trt", dtype=wp.float64)
    solver = FluidSolver(model)
    a, b = solver.state_pair()
    with pytest.raises(ValueError, match="dt"):
        solver.step(a, b, dt=0.5)
    with pytest.raises(ValueError, match="state_out"):
        solver.step(a, a)
    with pytest.raises(ValueError, match="force"):
        model.state(force=wp.zeros(4, dtype=wp.vec3d))
    with pytest.raises(ValueError, match="u"):
        solver.init_equilibrium(a, u=np.full(3, 0.2))
    with pytest.raises(ValueError, match="rho"):
        solver.init_equilibrium(a, rho=-1.0)
    with pytest.raises(ValueError, match="u must have shape"):
        solver.init_equilibrium(a, u=np.zeros((3, 3)))
    assert not np.any(a.f.numpy()) and a.step == 0  # nothing ran


def test_model_geometry():
    """Node positions follow the contract: walls at x = +-d half a spacing outside the end nodes,
    y and z boxes [0, n), flat index c = (i ny + j) nz + k."""
    m = FluidModel(6, 2, 3, 0.8, collision="trt", dtype=wp.float64)
    assert m.d == 3.0 and m.ncell == 36
    np.testing.assert_allclose(m.x_coordinates(), [-2.5, -1.5, -0.5, 0.5, 1.5, 2.5])
    pos = m.node_positions()
    assert pos.shape == (6, 2, 3, 3)
    np.testing.assert_allclose(pos.reshape(-1, 3)[(4 * 2 + 1) * 3 + 2], [1.5, 1.5, 2.5])
    m = FluidModel(5, 1, 1, 0.8, walls="none", collision="trt", dtype=wp.float64)
    np.testing.assert_allclose(m.x_coordinates(), [-2.0, -1.0, 0.0, 1.0, 2.0])
    assert FluidModel(4, 1, 1, 0.8, collision="bgk", dtype=wp.float64).magic is None
    assert FluidModel(4, 1, 1, 0.8, collision="trt", dtype=wp.float64).magic == pytest.approx(3 / 16)


def test_model_is_immutable():
    """Recorded launches carry the model's values, so changing one afterwards is refused."""
    m = FluidModel(4, 1, 1, 0.8, collision="trt", dtype=wp.float64)
    with pytest.raises(AttributeError, match="immutable"):
        m.body_force = (0.0, 1e-5, 0.0)
    with pytest.raises(AttributeError, match="immutable"):
        m.tau = 0.9


@pytest.mark.parametrize("tau", [0.5 + 1e-9, 0.6, 0.8, 1.0, 1.7])
def test_kinematic_viscosity_is_the_models_nu(tau):
    """nu = (tau - 1/2)/3 in lattice units, the one formula of the project: the value bit for bit,
    and the model's nu and eta = rho0 nu."""
    nu = kinematic_viscosity(tau)
    assert nu == (tau - 0.5) / 3.0 and nu > 0
    m = FluidModel(8, 1, 1, tau, rho0=1.25, collision="trt", dtype=wp.float64)
    assert m.nu == nu and m.eta == 1.25 * nu


@pytest.mark.parametrize("tau", [0.5, 0.2, math.inf, math.nan, "1.0", True])
def test_kinematic_viscosity_refuses_a_tau_without_positive_viscosity(tau):
    with pytest.raises(ValueError, match="tau="):
        kinematic_viscosity(tau)
