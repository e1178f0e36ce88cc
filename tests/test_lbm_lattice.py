"""D3Q19 velocity set and equilibrium: the moment identities every LBM result rests on."""
import numpy as np
import pytest
import warp as wp

from lbib import fluid
from lbib import lattice as L


def test_velocity_set_moments_are_isotropic():
    """sum w = 1, sum w c = 0, sum w c_a c_b = c_s^2 delta_ab, odd moments vanish and
    sum w c_a c_b c_c c_d = c_s^4 (d_ab d_cd + d_ac d_bd + d_ad d_bc): the conditions for
    Navier-Stokes behaviour (Krueger et al. 2017, sec. 3.4)."""
    c = L.C.astype(np.float64)
    w = L.W
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(np.einsum("q,qa->a", w, c), 0.0, atol=1e-16)
    np.testing.assert_allclose(np.einsum("q,qa,qb->ab", w, c, c), L.CS2 * np.eye(3), atol=1e-16)
    np.testing.assert_allclose(np.einsum("q,qa,qb,qc->abc", w, c, c, c), 0.0, atol=1e-16)
    d = np.eye(3)
    iso = np.einsum("ab,cd->abcd", d, d) + np.einsum("ac,bd->abcd", d, d) + np.einsum("ad,bc->abcd", d, d)
    np.testing.assert_allclose(np.einsum("q,qa,qb,qc,qd->abcd", w, c, c, c, c), L.CS2**2 * iso, atol=1e-16)


def test_opposite_and_mirror_tables():
    """c[OPP[q]] = -c[q] (bounce-back partner), c[MIRROR_X[q]] = (-cx, cy, cz) (specular partner),
    both are involutions, the opposite of odd q is q + 1 (used by the TRT pair loop), and the 19
    velocities are distinct with 1 rest, 6 axis and 12 diagonal directions."""
    c = L.C
    np.testing.assert_array_equal(c[L.OPP_NP], -c)
    np.testing.assert_array_equal(c[L.MIRROR_X_NP], c * np.array([-1, 1, 1]))
    np.testing.assert_array_equal(L.OPP_NP[L.OPP_NP], np.arange(19))
    np.testing.assert_array_equal(L.MIRROR_X_NP[L.MIRROR_X_NP], np.arange(19))
    for q in range(1, 19, 2):
        assert L.OPP[q] == q + 1
    assert len({tuple(v) for v in c}) == 19
    np.testing.assert_array_equal(np.bincount((c**2).sum(axis=1)), [1, 6, 12])
    np.testing.assert_allclose(L.W, np.array([1 / 3, 1 / 18, 1 / 36])[(c**2).sum(axis=1)], rtol=1e-15)


def test_numpy_equilibrium_moments():
    """The equilibrium reproduces rho, rho u and Pi = rho c_s^2 I + rho u u exactly."""
    rng = np.random.default_rng(1)
    rho = 1.0 + 0.1 * rng.standard_normal(7)
    u = 0.05 * rng.standard_normal((7, 3))
    feq = L.equilibrium_np(rho, u)
    c = L.C.astype(np.float64)
    np.testing.assert_allclose(feq.sum(axis=0), rho, rtol=1e-14)
    np.testing.assert_allclose(np.einsum("qa,qn->na", c, feq), rho[:, None] * u, atol=1e-15)
    pi = np.einsum("qa,qb,qn->nab", c, c, feq)
    expect = rho[:, None, None] * (L.CS2 * np.eye(3) + np.einsum("na,nb->nab", u, u))
    np.testing.assert_allclose(pi, expect, atol=1e-15)


@wp.kernel(enable_backward=False)
def _eq_kernel(rho: wp.array(dtype=float), u: wp.array(dtype=wp.vec3), f: wp.array2d(dtype=float)):
    n = wp.tid()
    feq = L.equilibrium(rho[n] - 1.0, u[n])
    for q in range(wp.static(19)):
        f[q, n] = feq[q]


@wp.kernel(enable_backward=False)
def _eq_kernel64(rho: wp.array(dtype=wp.float64), u: wp.array(dtype=wp.vec3d), f: wp.array2d(dtype=wp.float64)):
    n = wp.tid()
    feq = L.equilibrium(rho[n] - wp.float64(1.0), u[n])
    for q in range(wp.static(19)):
        f[q, n] = feq[q]


def test_warp_equilibrium_matches_reference(device):
    """The Warp (shifted) equilibrium equals the numpy reference minus the weights, in float64 to
    round-off (so no weight passes through a float32 literal) and in float32 to float32 accuracy."""
    rng = np.random.default_rng(2)
    n = 11
    rho = 1.0 + 0.05 * rng.standard_normal(n)
    u = 0.08 * rng.uniform(-1, 1, (n, 3))
    ref = L.equilibrium_np(rho, u) - L.W[:, None]
    for kern, fdt, vdt, tol in ((_eq_kernel64, wp.float64, wp.vec3d, 1e-16), (_eq_kernel, wp.float32, wp.vec3, 3e-8)):
        npdt = np.float64 if fdt == wp.float64 else np.float32
        r = wp.array(rho.astype(npdt), dtype=fdt, device=device)
        v = wp.array(u.astype(npdt), dtype=vdt, device=device)
        f = wp.zeros((19, n), dtype=fdt, device=device)
        wp.launch(kern, dim=n, inputs=[r, v, f], device=device)
        np.testing.assert_allclose(f.numpy().astype(np.float64), ref, rtol=0, atol=tol)


@wp.kernel
def _quotient_kernel(n: wp.array(dtype=wp.int32), d: int, inv_d: wp.float64, q: wp.array(dtype=wp.int32)):
    t = wp.tid()
    q[t] = fluid.exact_quotient(n[t], inv_d)


def test_exact_quotient_equals_integer_division(device):
    """The stream-collide kernel splits a node index c into (i, j, k) by float64 products
    (fluid.exact_quotient): it must equal // for every int32 index, checked on the values where a
    product is closest to an integer (multiples of d and one below them, up to 2^31 - 1) for small,
    lattice-sized, power-of-two and huge divisors; a factor a hair below 1/d (where a plain 1/d may
    round to) fails."""
    rng = np.random.default_rng(5)
    top = 2**31 - 1
    for d in (1, 2, 3, 7, 100, 104, 255, 256, 1000, 4097, 65537, 2**20 + 1, 46341, top):
        k = np.unique(np.concatenate([np.arange(0, 40), rng.integers(0, top // d + 1, 400), [top // d]]))
        n = np.concatenate([k * d, k * d - 1, k * d + 1, [0, top]])
        n = np.unique(n[(n >= 0) & (n <= top)]).astype(np.int32)
        a = wp.array(n, dtype=wp.int32, device=device)
        q = wp.zeros_like(a)
        wp.launch(_quotient_kernel, dim=len(n), inputs=[a, d, fluid.division_factor(d), q], device=device)
        np.testing.assert_array_equal(q.numpy(), n.astype(np.int64) // d, err_msg=f"d={d}")
    # the margin matters: with a factor just below 1/d the largest multiples of 3 come out one low
    d = 3
    n = (np.arange(top // d - 2000, top // d + 1) * d).astype(np.int32)
    a = wp.array(n, dtype=wp.int32, device=device)
    q = wp.zeros_like(a)
    wp.launch(_quotient_kernel, dim=len(n), inputs=[a, d, 1.0 / d * (1.0 - 2.0**-52), q], device=device)
    assert (q.numpy() != n // d).any()
    with pytest.raises(ValueError, match="d=0"):
        fluid.division_factor(0)


@wp.kernel
def _mod_kernel(v: wp.array(dtype=wp.int32), n: int, inv_n: wp.float64, r: wp.array(dtype=wp.int32)):
    t = wp.tid()
    r[t] = fluid.floor_mod(v[t], n, inv_n)


def test_floor_mod_equals_python_modulo(device):
    """fluid.floor_mod (the particle region's origin on a periodic axis, from an unwrapped bounding
    box that may be far out, or negative, after a long drift) equals Python's v % n for every int32
    v, checked at the multiples of n, one either side, 0 and the int32 extremes."""
    rng = np.random.default_rng(6)
    lo, hi = -(2**31), 2**31 - 1
    for n in (1, 2, 3, 7, 100, 104, 255, 256, 1000, 4097, 65537, 2**20 + 1):
        k = np.unique(np.concatenate([np.arange(-40, 40), rng.integers(lo // n, hi // n + 1, 400), [lo // n, hi // n]]))
        v = np.concatenate([k * n, k * n - 1, k * n + 1, [0, lo, hi]])
        v = np.unique(v[(v >= lo) & (v <= hi)]).astype(np.int32)
        a = wp.array(v, dtype=wp.int32, device=device)
        r = wp.zeros_like(a)
        wp.launch(_mod_kernel, dim=len(v), inputs=[a, n, fluid.division_factor(n), r], device=device)
        np.testing.assert_array_equal(r.numpy(), v.astype(np.int64) % n, err_msg=f"n={n}")
