"""Force spreading and velocity interpolation on synthetic lattice fields.

Checks: total spread force equals total vertex force (every kernel, periodic seams, walls, f32/f64);
spreading agrees node by node with a brute-force numpy sum; linear velocity fields are interpolated
exactly by all three kernels in the bulk and constants exactly next to walls; spreading and
interpolation are adjoint (the power F.U given to the markers equals f.u on the lattice).
"""
import numpy as np
import pytest
import warp as wp

from lbib.ibm import (LatticeGeometry, add_uniform_force, advect_vertices, axis_stencil_numpy,
                      interpolate_velocity, spread_forces)

NAMES = ["trilinear", "roma", "peskin"]


def _points(geom, n, rng, near_walls=True):
    # points everywhere: across the periodic seams (unwrapped, outside [0, n)) and next to walls
    x0 = geom.origin[0] - 0.5
    p = np.empty((n, 3))
    p[:, 0] = rng.uniform(x0, x0 + geom.nx, n)
    p[:, 1] = rng.uniform(-geom.ny, 2 * geom.ny, n)
    p[:, 2] = rng.uniform(-1.5, geom.nz + 1.5, n)
    if near_walls and geom.x_bounded:
        p[: n // 4, 0] = x0 + rng.uniform(0, 1.2, n // 4)
        p[n // 4: n // 2, 0] = x0 + geom.nx - rng.uniform(0, 1.2, n // 2 - n // 4)
    return p


def _brute_spread(geom, name, pos, F):
    out = np.zeros((geom.nx, geom.ny, geom.nz, 3))
    org = np.array(geom.origin)
    for p, f in zip(pos, F):
        s = p - org
        ix, wx = axis_stencil_numpy(name, s[0], geom.nx, bool(geom.x_bounded))
        iy, wy = axis_stencil_numpy(name, s[1], geom.ny, False)
        iz, wz = axis_stencil_numpy(name, s[2], geom.nz, False)
        w = wx[:, None, None] * wy[None, :, None] * wz[None, None, :]
        np.add.at(out, (ix[:, None, None], iy[None, :, None], iz[None, None, :]), w[..., None] * f)
    return out.reshape(-1, 3)


@pytest.mark.parametrize("walls", ["two", "one", "none"])
@pytest.mark.parametrize("name", NAMES)
def test_spread_total_and_brute_force(device, name, walls):
    rng = np.random.default_rng(1)
    geom = LatticeGeometry(8, 6, 7, walls)
    pos = _points(geom, 40, rng)
    F = rng.normal(size=(40, 3))
    P = wp.array(pos, dtype=wp.vec3d, device=device)
    for fdt, ftol in ((wp.vec3d, 1e-12), (wp.vec3f, 2e-5)):
        Fa = wp.array(F, dtype=fdt, device=device)
        out = wp.zeros(geom.ncell, dtype=fdt, device=device)
        spread_forces(geom, name, P, Fa, out)
        got = out.numpy().astype(np.float64)
        np.testing.assert_allclose(got.sum(axis=0), F.sum(axis=0), atol=ftol * 40)
        np.testing.assert_allclose(got, _brute_spread(geom, name, pos, F), atol=ftol)
        # spreading accumulates: a second call doubles the field
        spread_forces(geom, name, P, Fa, out)
        np.testing.assert_allclose(out.numpy().sum(axis=0), 2 * F.sum(axis=0), atol=2 * ftol * 40)


@pytest.mark.parametrize("name", NAMES)
def test_linear_field_interpolated_exactly(device, name):
    # u = A x + b on a wall-bounded lattice, sampled away from walls and periodic seams
    rng = np.random.default_rng(2)
    geom = LatticeGeometry(12, 12, 12, "two")
    org = np.array(geom.origin)
    grid = np.stack(np.meshgrid(*[org[a] + np.arange(12) for a in range(3)], indexing="ij"), -1)
    A = rng.normal(size=(3, 3))
    b = rng.normal(size=3)
    u = grid.reshape(-1, 3) @ A.T + b
    pos = rng.uniform(org + 2.5, org + 8.5, size=(50, 3))
    out = wp.zeros(50, dtype=wp.vec3d, device=device)
    for udt, tol in ((wp.vec3d, 1e-12), (wp.vec3f, 1e-5)):
        interpolate_velocity(geom, name, wp.array(pos, dtype=wp.vec3d, device=device),
                             wp.array(u, dtype=udt, device=device), out)
        np.testing.assert_allclose(out.numpy(), pos @ A.T + b, atol=tol * 10)


@pytest.mark.parametrize("walls", ["two", "none"])
@pytest.mark.parametrize("name", NAMES)
def test_constant_exact_and_adjoint(device, name, walls):
    rng = np.random.default_rng(3)
    geom = LatticeGeometry(8, 6, 7, walls)
    pos = _points(geom, 30, rng)
    P = wp.array(pos, dtype=wp.vec3d, device=device)
    out = wp.zeros(30, dtype=wp.vec3d, device=device)
    c = np.array([0.3, -0.7, 0.11])
    interpolate_velocity(geom, name, P, wp.array(np.tile(c, (geom.ncell, 1)), dtype=wp.vec3d,
                                                 device=device), out)
    np.testing.assert_allclose(out.numpy(), np.tile(c, (30, 1)), atol=1e-14)
    # adjointness: sum_v F_v . U(X_v) == sum_c f_c . u_c for the spread f and any field u
    u = rng.normal(size=(geom.ncell, 3))
    F = rng.normal(size=(30, 3))
    interpolate_velocity(geom, name, P, wp.array(u, dtype=wp.vec3d, device=device), out)
    f = wp.zeros(geom.ncell, dtype=wp.vec3d, device=device)
    spread_forces(geom, name, P, wp.array(F, dtype=wp.vec3d, device=device), f)
    assert abs(np.sum(F * out.numpy()) - np.sum(f.numpy() * u)) < 1e-11


def test_periodic_images_are_equivalent(device):
    # a vertex and its periodic image (shifted by the box) spread identically
    geom = LatticeGeometry(6, 5, 4, "none")
    p = np.array([[0.2, 1.3, 2.7]])
    F = wp.array(np.array([[1.0, 2.0, 3.0]]), dtype=wp.vec3d, device=device)
    a = wp.zeros(geom.ncell, dtype=wp.vec3d, device=device)
    b = wp.zeros(geom.ncell, dtype=wp.vec3d, device=device)
    spread_forces(geom, "peskin", wp.array(p, dtype=wp.vec3d, device=device), F, a)
    spread_forces(geom, "peskin", wp.array(p + [[6.0, -10.0, 8.0]], dtype=wp.vec3d, device=device),
                  F, b)
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-14)


def test_uniform_force_and_advection(device):
    f = wp.zeros(10, dtype=wp.vec3f, device=device)
    add_uniform_force((1.0, -2.0, 0.5), f)
    np.testing.assert_allclose(f.numpy(), np.tile([1.0, -2.0, 0.5], (10, 1)))
    x = wp.array(np.zeros((3, 3)), dtype=wp.vec3d, device=device)
    v = wp.array(np.ones((3, 3)), dtype=wp.vec3d, device=device)
    v0 = wp.array(3 * np.ones((3, 3)), dtype=wp.vec3d, device=device)
    advect_vertices(x, v, x, 0.5)
    np.testing.assert_allclose(x.numpy(), 0.5)
    advect_vertices(x, v, x, 1.0, vel_prev=v0)  # 1.5 * 1 - 0.5 * 3 = 0
    np.testing.assert_allclose(x.numpy(), 0.5)


def test_bad_sizes_raise(device):
    geom = LatticeGeometry(4, 4, 4, "two")
    P = wp.zeros(3, dtype=wp.vec3d, device=device)
    with pytest.raises(ValueError, match="out has"):
        spread_forces(geom, "peskin", P, wp.zeros(3, dtype=wp.vec3d, device=device),
                      wp.zeros(10, dtype=wp.vec3d, device=device))
    with pytest.raises(ValueError, match="delta kernel"):
        spread_forces(geom, "gauss", P, wp.zeros(3, dtype=wp.vec3d, device=device),
                      wp.zeros(64, dtype=wp.vec3d, device=device))
    with pytest.raises(ValueError, match="walls"):
        LatticeGeometry(4, 4, 4, "three")
