"""Integrators on a linear ODE with a known solution: a bead in a harmonic trap with Stokes drag,
x(t) = x0 exp(-k t / (6 pi eta a)); Euler converges at first order, Heun at second."""
import math

import numpy as np
import pytest
import warp as wp

from bead_model.integrators import Euler, Heun, make_integrator
from bead_model.mobility import Oseen


@wp.kernel
def _trap_force(x: wp.array(dtype=wp.vec3d), k: float, f: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    f[i] = x[i] * wp.float64(-k)


def _trap_error(integrator, dt, device, t_end=2.0):
    """Max relative error of Stokes-drag relaxation in a trap of stiffness k, integrated to t_end."""
    k, a, eta = 1.7, 0.5, 1.0
    mob = Oseen(a, eta)
    x0 = np.array([[1.0, -2.0, 0.5]])
    xa = wp.array(x0, dtype=wp.vec3d, device=device)
    xb = wp.zeros_like(xa)
    f = wp.zeros_like(xa)

    def velocity(x, out):
        wp.launch(_trap_force, dim=1, inputs=[x, k], outputs=[f], device=device)
        mob.velocities(x, f, out)

    n = int(round(t_end / dt))
    for _ in range(n):
        integrator.step(velocity, xa, xb, dt)
        xa, xb = xb, xa
    exact = x0 * math.exp(-k * n * dt / (6 * math.pi * eta * a))
    return np.abs(xa.numpy() - exact).max() / np.abs(exact).max()


@pytest.mark.parametrize("cls, order", [(Euler, 1), (Heun, 2)])
def test_convergence_order(device, cls, order):
    """Halving dt divides the error by 2^order (within 10 %)."""
    e1 = _trap_error(cls(), 0.2, device)
    e2 = _trap_error(cls(), 0.1, device)
    np.testing.assert_allclose(e1 / e2, 2.0**order, rtol=0.1)
    assert e2 < (5e-2 if order == 1 else 5e-3)


def test_make_integrator():
    assert isinstance(make_integrator("Heun"), Heun)
    assert isinstance(make_integrator("rk2"), Heun)
    assert isinstance(make_integrator("euler"), Euler)
    with pytest.raises(ValueError, match="integrator"):
        make_integrator("rk45")
    with pytest.raises(ValueError, match="dt"):
        Euler().step(lambda x, o: None, wp.zeros(1, dtype=wp.vec3d), wp.zeros(1, dtype=wp.vec3d), -1.0)
