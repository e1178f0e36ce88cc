"""Imposed flows: the Warp kernels add the analytic profile; numpy evaluate matches the formula."""
import numpy as np
import pytest
import warp as wp

from bead_model.flows import PoiseuilleFlow, ShearFlow


def _added(flow, p, device):
    x = wp.array(p, dtype=wp.vec3d, device=device)
    v0 = np.full(p.shape, 0.25)
    v = wp.array(v0, dtype=wp.vec3d, device=device)
    flow.add_velocities(x, v)
    return v.numpy() - v0


def test_poiseuille_profile(device):
    """u0 (1 - x^2/d^2) e_y: no-slip at x = +-d, u0 on the centre line, even in x, independent of
    y and z, and the kernel adds exactly evaluate(r)."""
    flow = PoiseuilleFlow(u0=-0.5, d=60.0)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-60, 60, 50), rng.normal(size=(50, 2)) * 100])
    p[:3, 0] = [-60.0, 60.0, 0.0]
    du = _added(flow, p, device)
    np.testing.assert_allclose(du, flow.evaluate(p), rtol=0, atol=1e-15)
    np.testing.assert_allclose(du[:, 1], -0.5 * (1 - p[:, 0] ** 2 / 3600.0), rtol=1e-14, atol=1e-16)
    assert np.all(du[:, [0, 2]] == 0.0)
    np.testing.assert_allclose(du[:2, 1], 0.0, atol=1e-16)
    np.testing.assert_allclose(du[2, 1], -0.5)
    q = p * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(flow.evaluate(q), flow.evaluate(p))
    # local shear rate = d u_y / dx by central difference
    for x in [-30.0, 10.0]:
        fd = (flow.evaluate([x + 1e-4, 0, 0])[1] - flow.evaluate([x - 1e-4, 0, 0])[1]) / 2e-4
        np.testing.assert_allclose(flow.shear_rate(x), fd, rtol=1e-8)


def test_shear_profile(device):
    """gammadot x e_y: zero at x = 0, odd in x, slope gammadot."""
    flow = ShearFlow(gammadot=0.03)
    p = np.array([[0.0, 5.0, 1.0], [2.0, -3.0, 4.0], [-2.0, 7.0, 0.0]])
    du = _added(flow, p, device)
    np.testing.assert_allclose(du, [[0, 0, 0], [0, 0.06, 0], [0, -0.06, 0]], atol=1e-16)
    np.testing.assert_allclose(du, flow.evaluate(p), atol=1e-16)
    assert flow.shear_rate(123.0) == 0.03


def test_bad_flow_parameters():
    with pytest.raises(ValueError, match="d must be positive"):
        PoiseuilleFlow(0.5, -1.0)
    with pytest.raises(ValueError, match="u0"):
        PoiseuilleFlow(float("nan"), 1.0)
    with pytest.raises(ValueError, match="gammadot"):
        ShearFlow("fast")
