"""Collision operators node by node: conservation laws and the relaxation of the stress."""
from typing import Any

import numpy as np
import pytest
import warp as wp

from lbib.collision import BGK, TRT, get_collision
from lbib.lattice import C, W, density_shift, equilibrium_np, momentum


def _make_kernel(op, forced: bool):
    collide = op.collide_forced if forced else op.collide

    def apply_collision(f: wp.array2d(dtype=Any), F: wp.array(dtype=Any), om_p: Any, om_m: Any, out: wp.array2d(dtype=Any)):
        n = wp.tid()
        fl = wp.vector(length=19, dtype=f.dtype)
        for q in range(wp.static(19)):
            fl[q] = f[q, n]
        drho = density_shift(fl)
        rho = type(om_p)(1.0) + drho
        if wp.static(forced):
            u = (momentum(fl) + type(om_p)(0.5) * F[n]) / rho
            post = wp.static(collide)(fl, drho, u, F[n], om_p, om_m)
        else:
            u = momentum(fl) / rho
            post = wp.static(collide)(fl, drho, u, om_p, om_m)
        for q in range(wp.static(19)):
            out[q, n] = post[q]

    return wp.kernel(apply_collision, enable_backward=False, module="unique")


@pytest.mark.parametrize("name", ["bgk", "trt"])
@pytest.mark.parametrize("forced", [True, False])
def test_collision_conserves_mass_adds_force_relaxes_stress(device, name, forced):
    """For random pre-collision populations f (rho, u from f with the half-force correction):
    sum f* = sum f (mass), sum c f* = sum c f + F (Guo: momentum gains exactly the force), and the
    second moment relaxes as Pi* = Pi - om+ (Pi - Pi_eq) + (1 - om+/2)(u F + F u) with
    Pi_eq = rho c_s^2 I + rho u u (the even part of the forcing carries the u F term), float64."""
    op = get_collision(name)
    om_p, om_m = op.relaxation_rates(0.83, 0.1)
    rng = np.random.default_rng(7)
    n = 64
    f = W[:, None] * (1.0 + 0.3 * rng.uniform(-1, 1, (19, n)))
    F = 1e-3 * rng.standard_normal((n, 3)) if forced else np.zeros((n, 3))
    kern = _make_kernel(op, forced)
    fa = wp.array(f - W[:, None], dtype=wp.float64, device=device)
    Fa = wp.array(F, dtype=wp.vec3d, device=device)
    out = wp.zeros_like(fa)
    wp.launch(kern, dim=n, inputs=[fa, Fa, wp.float64(om_p), wp.float64(om_m), out], device=device)
    post = out.numpy() + W[:, None]
    c = C.astype(np.float64)
    rho = f.sum(axis=0)
    mom = c.T @ f
    u = (mom.T + 0.5 * F) / rho[:, None]
    np.testing.assert_allclose(post.sum(axis=0), rho, rtol=1e-15)
    np.testing.assert_allclose((c.T @ post).T, mom.T + F, rtol=0, atol=2e-16)
    pi = np.einsum("qa,qb,qn->nab", c, c, f)
    pi_post = np.einsum("qa,qb,qn->nab", c, c, post)
    pi_eq = rho[:, None, None] * (np.eye(3) / 3.0 + np.einsum("na,nb->nab", u, u))
    uF = np.einsum("na,nb->nab", u, F)
    expect = pi - om_p * (pi - pi_eq) + (1.0 - 0.5 * om_p) * (uF + uF.transpose(0, 2, 1))
    np.testing.assert_allclose(pi_post, expect, rtol=0, atol=1e-15)
    if name == "trt":
        # the odd third moments relax with om- (differs from om+ here, so this tells TRT from BGK)
        feq = equilibrium_np(rho, u)
        m3 = np.einsum("qa,qb,qn->nab", c, c * c, f - feq)
        m3_post = np.einsum("qa,qb,qn->nab", c, c * c, post - feq)
        S = W[:, None] * (3.0 * (c @ F.T - (u * F).sum(1)) + 9.0 * (c @ u.T) * (c @ F.T))
        m3_src = np.einsum("qa,qb,qn->nab", c, c * c, S)
        np.testing.assert_allclose(m3_post, (1 - om_m) * m3 + (1 - 0.5 * om_m) * m3_src, rtol=0, atol=1e-15)


def test_relaxation_rates():
    """BGK: om+ = om- = 1/tau. TRT: om+ = 1/tau, and (1/om+ - 1/2)(1/om- - 1/2) = Lambda."""
    assert BGK.relaxation_rates(0.8) == (1 / 0.8, 1 / 0.8)
    for tau, lam in ((0.6, 3 / 16), (1.5, 3 / 16), (0.9, 1 / 12)):
        op, om = TRT.relaxation_rates(tau, lam)
        assert op == pytest.approx(1 / tau, rel=1e-15)
        assert (1 / op - 0.5) * (1 / om - 0.5) == pytest.approx(lam, rel=1e-14)
    assert TRT.relaxation_rates(1.0) == TRT.relaxation_rates(1.0, 3 / 16)
    with pytest.raises(ValueError, match="tau"):
        TRT.relaxation_rates(0.5)
    with pytest.raises(ValueError, match="collision"):
        get_collision("lbgk")
