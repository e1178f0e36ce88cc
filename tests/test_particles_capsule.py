"""Capsule: icosphere reference, neo-Hookean FEM, dihedral bending, volume/area terms vs energy and theory."""
import math

import numpy as np
import pytest
import warp as wp

from bead_model.particles import (
    DihedralBending,
    surface_area,
    NeoHookeanMembrane,
    build_capsule,
    capsule_radius,
    dihedral_angles,
    edge_hinges,
    icosphere_reference,
    volume,
)
from bead_model.particles.checks import forces_numpy, gradient_check, net_force_and_torque, random_rotation

ALL = dict(shear_modulus=0.1, bending=0.1, volume_modulus=3.0, area_modulus=0.5)
INTERNAL = ["neo_hookean", "dihedral_bending", "volume", "area"]


def _deformed(model, rng, amp=0.1):
    return model.reference_positions + amp * rng.standard_normal(model.reference_positions.shape)


@pytest.mark.parametrize("n", [162, 642, 2562])
def test_icosphere_reference_geometry(n):
    x, t, r = icosphere_reference(n, 1.0)
    assert x.shape == (n, 3) and t.shape == (2 * (n - 2), 3) and t.dtype == np.int32
    assert r == pytest.approx(math.sqrt((n - 2) * math.sqrt(3) / (8 * math.pi)), rel=1e-14)
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), r, rtol=1e-12)
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-12)
    hinges = edge_hinges(t)  # raises unless every edge has two oppositely oriented triangles
    assert n - len(hinges) + len(t) == 2  # Euler characteristic of a sphere
    edges = np.linalg.norm(x[hinges[:, 0]] - x[hinges[:, 1]], axis=1)
    assert edges.mean() == pytest.approx(1.0, rel=0.01)
    # outward: positive signed volume and every face normal points away from the centre
    assert volume(x, t) > 0.95 * 4 / 3 * math.pi * r**3
    normals = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    assert np.all(np.sum(normals * x[t].mean(axis=1), axis=1) > 0)


def test_paper_capsule_radius():
    assert capsule_radius(642, 1.0) == pytest.approx(6.641, abs=1e-3)  # paper: R = 6.6
    m = build_capsule(642, 1.0)
    assert m.radius == pytest.approx(6.641, abs=1e-3) and m.n_vertices == 642 and m.kind == "capsule"
    assert m.triangles.dtype is wp.vec3i and m.triangles.shape == (1280,)


def test_reference_shape_is_force_free(device):
    m = build_capsule(162, 1.0, **ALL, device=device)
    f = forces_numpy(m, m.reference_positions)
    assert np.abs(f).max() < 1e-13
    # and a uniform dilation is not (neo-Hookean, volume and area all resist it)
    assert np.abs(forces_numpy(m, 1.05 * m.reference_positions)).max() > 1e-2


def test_dihedral_angles_signed_by_convexity():
    m = build_capsule(162, 1.0, bending=1.0)
    theta0 = m.term("dihedral_bending").theta0_np
    assert np.all(theta0 > 0)  # sphere: convex everywhere
    # mean angle ~ the angle subtended by neighbouring face centres, b / (sqrt(3) R)
    assert theta0.mean() == pytest.approx(1.0 / (math.sqrt(3) * m.radius), rel=0.05)
    # push one vertex inside, past its neighbours' plane: its hinges become concave (theta < 0)
    x = m.reference_positions.copy()
    x[0] *= 0.7
    theta = dihedral_angles(x, m.term("dihedral_bending").hinges_np)
    h = m.term("dihedral_bending").hinges_np
    spokes = (h[:, 0] == 0) | (h[:, 1] == 0)
    assert np.all(theta[spokes] < 0)
    # a flat hinge has theta = 0 and the angle is exact near pi (atan2)
    sq = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0]], float)
    assert dihedral_angles(sq, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(0.0, abs=1e-15)
    folded = sq.copy()
    folded[3] = [0.5, 1.0, 1e-9]  # second triangle folded nearly onto the first
    assert abs(dihedral_angles(folded, np.array([[0, 1, 2, 3]]))[0]) == pytest.approx(math.pi, abs=1e-8)


@pytest.mark.parametrize("name", INTERNAL + ["external_force"])
def test_force_is_minus_energy_gradient(device, name):
    rng = np.random.default_rng(11)
    m = build_capsule(162, 1.0, **ALL, external_force=(0.0, -0.01, 0.02), device=device)
    x = _deformed(m, rng, amp=0.15)
    errs = gradient_check(m.term(name), x, rng)
    if name == "external_force":  # linear energy: exact up to round-off
        assert errs.max() < 1e-10
        return
    assert errs[-1] < 1e-4
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 3.0) & (ratios < 5.5)), (errs, ratios)


@pytest.mark.parametrize("name", INTERNAL)
def test_internal_forces_have_no_net_force_or_torque(device, name):
    rng = np.random.default_rng(12)
    m = build_capsule(162, 1.0, **ALL, device=device)
    x = _deformed(m, rng, amp=0.2) + np.array([25.0, -40.0, 7.0])
    f = forces_numpy(m.term(name), x)
    net, torque = net_force_and_torque(x, f)
    scale = np.abs(f).sum()
    assert np.abs(f).max() > 1e-3
    assert np.abs(net).max() < 1e-12 * scale
    assert np.abs(torque).max() < 1e-12 * scale * m.radius


def test_energy_invariant_and_forces_covariant_under_rigid_motion(device):
    rng = np.random.default_rng(13)
    m = build_capsule(162, 1.0, **ALL, device=device)
    x = _deformed(m, rng)
    for _ in range(2):
        q = random_rotation(rng)
        y = x @ q.T + rng.uniform(-30, 30, 3)
        for t in m.terms:
            assert t.energy(y) == pytest.approx(t.energy(x), rel=1e-10, abs=1e-13), t.name
        np.testing.assert_allclose(forces_numpy(m, y), forces_numpy(m, x) @ q.T, atol=1e-12)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (30.0, -20.0, 10.0)])
def test_float32_matches_float64(device, offset):
    rng = np.random.default_rng(14)
    m64 = build_capsule(162, 1.0, **ALL, device=device)
    m32 = build_capsule(162, 1.0, **ALL, dtype=wp.float32, device=device)
    x = _deformed(m64, rng) + np.asarray(offset)
    for t64, t32 in zip(m64.terms, m32.terms):
        f64 = forces_numpy(t64, x)
        f32 = forces_numpy(t32, x)
        err = np.abs(f32 - f64).max() / np.abs(f64).max()
        # far from the origin the float32 ulp (2e-6 at |x| ~ 30) limits the edge vectors
        assert err < (1e-5 if offset[0] == 0.0 else 2e-5), (t64.name, err)


def _square_patch(nx, ny, rng):
    """Flat (nx x ny)-node unit grid in the x-y plane, interior nodes jittered, CCW triangles."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    X = np.stack([i.ravel(), j.ravel(), np.zeros(nx * ny)], axis=1).astype(float)
    interior = (i.ravel() > 0) & (i.ravel() < nx - 1) & (j.ravel() > 0) & (j.ravel() < ny - 1)
    X[interior, :2] += rng.uniform(-0.2, 0.2, (interior.sum(), 2))
    idx = lambda a, b: a * ny + b  # noqa: E731
    tris = []
    for a in range(nx - 1):
        for b in range(ny - 1):
            p, q, r, s = idx(a, b), idx(a + 1, b), idx(a, b + 1), idx(a + 1, b + 1)
            tris += [(p, q, s), (p, s, r)] if (a + b) % 2 == 0 else [(p, q, r), (q, s, r)]
    return X, np.array(tris, dtype=np.int32)


@pytest.mark.parametrize("mode", ["uniaxial", "equibiaxial"])
def test_neo_hookean_patch_tension_is_analytic(device, mode):
    """Homogeneous stretch (l1 along x, l2 along y) of a flat patch (Lx = nx-1, Ly = ny-1).

    Linear elements reproduce a homogeneous stress exactly, so interior nodes are force free and
    the x-forces on the nodes of the right edge sum to -T1 * (l2 Ly), the y-forces on the top edge
    to -T2 * (l1 Lx), with T1 = G/(l1 l2) (l1^2 - 1/(l1 l2)^2) the 2D neo-Hookean Cauchy tension.
    Uniaxial tension (T2 = 0) needs l2 = l1^(-1/2), giving T1 = G (l1^(3/2) - l1^(-3/2)); equibiaxial
    l1 = l2 = l gives T = G (1 - l^-6). The patch is also turned and shifted in 3D (frame independence).
    """
    rng = np.random.default_rng(15)
    G, nx, ny = 0.37, 7, 6
    X, tris = _square_patch(nx, ny, rng)
    term = NeoHookeanMembrane(X, tris, G, wp.float64, device)
    q = random_rotation(rng)
    shift = np.array([3.0, -1.0, 2.0])
    right = np.isclose(X[:, 0], nx - 1)
    top = np.isclose(X[:, 1], ny - 1)
    boundary = right | top | np.isclose(X[:, 0], 0) | np.isclose(X[:, 1], 0)
    for l1 in (0.8, 1.1, 1.5, 2.0):
        l2 = l1**-0.5 if mode == "uniaxial" else l1
        x = X * np.array([l1, l2, 1.0])
        f = forces_numpy(term, x @ q.T + shift) @ q  # back to the patch frame
        T1 = G / (l1 * l2) * (l1**2 - 1 / (l1 * l2) ** 2)
        T2 = G / (l1 * l2) * (l2**2 - 1 / (l1 * l2) ** 2)
        if mode == "uniaxial":
            assert T1 == pytest.approx(G * (l1**1.5 - l1**-1.5), rel=1e-12) and abs(T2) < 1e-14
        else:
            assert T1 == pytest.approx(G * (1 - l1**-6), rel=1e-12)
        assert -f[right, 0].sum() == pytest.approx(T1 * l2 * (ny - 1), rel=1e-10)
        assert -f[top, 1].sum() == pytest.approx(T2 * l1 * (nx - 1), rel=1e-10, abs=1e-12)
        assert np.abs(f[~boundary]).max() < 1e-12
        assert np.abs(f[:, 2]).max() < 1e-12  # no out-of-plane force on a flat patch


def _triangular_lattice(nx, ny, spacing):
    """Equilateral triangular lattice in the x-y plane (one edge family along y), CCW triangles."""
    h = spacing * math.sqrt(3) / 2
    X = np.array([(i * h, (j + 0.5 * (i % 2)) * spacing, 0.0) for i in range(nx) for j in range(ny)])
    idx = lambda a, b: a * ny + b  # noqa: E731
    tris = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            tris += [(a, c, b), (b, c, d)] if i % 2 == 0 else [(c, d, a), (a, d, b)]
    return X, np.array(tris, dtype=np.int32)


def test_dihedral_bending_of_cylinder_matches_helfrich():
    """A flat equilateral patch bent into a cylinder of radius R around an axis along one edge family.

    Triangles between two neighbouring generatrices are coplanar, so only the axis-parallel hinges
    (1/3 of them) bend, by the angle between the chord planes, theta = (sqrt(3)/2) l / R. Small angles:
    energy per area sqrt(3) kappa / (4 R^2) = k_c / (2 R^2), i.e. Helfrich k_c = sqrt(3)/2 kappa.
    Bulk hinges only (edge midpoint in a window away from the boundary); each carries the reference area
    (sqrt(3)/4 l^2) / 1.5 = l^2 / (2 sqrt(3)).
    """
    kappa, l, R = 0.8, 1.0, 25.0
    X, tris = _triangular_lattice(30, 30, l)
    term = DihedralBending(X, tris, kappa, wp.float64, "cpu", allow_boundary=True)
    assert np.abs(term.theta0_np).max() < 1e-14
    x = np.stack([R * np.sin(X[:, 0] / R), X[:, 1], R * np.cos(X[:, 0] / R) - R], axis=1)
    theta = dihedral_angles(x, term.hinges_np)
    mid = 0.5 * (X[term.hinges_np[:, 0]] + X[term.hinges_np[:, 1]])
    # a window of whole lattice periods (20 columns + 20 gaps along x, 20 spacings along y) holds
    # exactly one axis-parallel hinge for every two oblique ones
    h = math.sqrt(3) / 2 * l
    bulk = (mid[:, 0] > 2.75 * h) & (mid[:, 0] < 22.75 * h) & (mid[:, 1] > 3.1) & (mid[:, 1] < 23.1)
    energy_density = np.mean(kappa * (1 - np.cos(theta[bulk]))) / (l**2 / (2 * math.sqrt(3)))
    assert energy_density == pytest.approx(math.sqrt(3) * kappa / (4 * R**2), rel=0.01)
    d = X[term.hinges_np[:, 1]] - X[term.hinges_np[:, 0]]
    parallel = np.isclose(d[:, 0], 0.0)
    np.testing.assert_allclose(theta[bulk & parallel], math.sqrt(3) / 2 * l / R, rtol=1e-3)
    np.testing.assert_allclose(theta[bulk & ~parallel], 0.0, atol=1e-12)
    assert np.all(theta[bulk] >= 0)  # convex, outward normals along +z at x = 0
    assert term.energy(x) > 0


@pytest.mark.parametrize("factor", [1.1, 0.9])
def test_volume_relaxes_to_reference_under_overdamped_motion(device, factor):
    rng = np.random.default_rng(16)
    m = build_capsule(162, 1.0, volume_modulus=3.0, device=device)
    term = m.term("volume")
    x = factor * m.reference_positions + 0.05 * rng.standard_normal((162, 3))
    v_start = volume(x, m.triangles_np)
    assert abs(v_start / term.v0 - 1) > 0.2
    # dV/dt = -(k_v/V0) |grad V|^2 (V - V0): relaxation time ~ V0 N / (k_v A^2) ~ 0.4 here
    dt, energies = 0.05, []
    for _ in range(150):
        x = x + dt * forces_numpy(m, x)
        energies.append(m.energy(x))
    assert abs(volume(x, m.triangles_np) / term.v0 - 1) < 1e-8
    assert np.all(np.diff(energies) <= 1e-15)
    # the device-side volume from the last force evaluation agrees with the host formula
    assert term.scratch.numpy()[0] == pytest.approx(volume(x - dt * forces_numpy(m, x), m.triangles_np), rel=1e-6)


def test_area_term_restores_area(device):
    m = build_capsule(162, 1.0, area_modulus=10.0, device=device)
    x = 1.08 * m.reference_positions
    a0 = m.term("area").a0
    # relaxation rate (k_a/A0) |grad A|^2 ~ 3 here
    for _ in range(150):
        x = x + 0.05 * forces_numpy(m, x)
    assert abs(surface_area(x, m.triangles_np) / a0 - 1) < 1e-8
