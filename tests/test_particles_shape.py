"""Shape (enclosed-volume) measures: exact polyhedral moments, convergence, invariance, and the
tank-treading bias of the vertex-gyration Taylor deformation.

Leading-order theory used below (sphere of radius R, unit normal n, Y = x y / R^2 = n_x n_y):

* normal displacement ``u = eps R B Y n``: the surface is ``r(n) = R (1 + eps B n_x n_y)``, and
  ``J_ij = int dOmega r^5 / 5 n_i n_j = (4 pi / 15) R^5 (delta_ij + eps B (e_x e_y + e_y e_x)_ij)``
  + O(eps^2) (using ``int n_x^2 n_y^2 dOmega = 4 pi / 15``). Its x-y eigenvalues are
  ``(4 pi / 15) R^5 (1 +- eps B)``, the semi-axes ``R (1 +- eps B / 2)`` along (e_x +- e_y)/sqrt(2):
  **D_shape = eps B / 2**, theta = +pi/4 (for B > 0).
* tangential displacement ``u = eps R A R grad_s Y = eps R A ((n_y, n_x, 0) - 2 n_x n_y n)``: the
  surface is unchanged to O(eps) (it moves off the sphere by |u|^2 / (2 R) = O(eps^2)), so
  **D_shape = O(eps^2)** (plus the O(eps h^2) change of the inscribed polyhedron with h the edge).
  In fact O(eps^3): the O(eps^2) normal offset R eps^2 A^2 (n_x^2 + n_y^2 - 4 Y^2) / 2 is symmetric
  under x <-> y and even in x, so it adds nothing to J_xy or J_xx - J_yy; J_xy is odd in eps (the
  mirror x -> -x maps the eps field onto the -eps one). Measured on 10242 vertices:
  D_shape / eps = 5.4e-4 + 2e-4 eps + 0.42 eps^2.
* vertex gyration ``S = <x x^T>`` over the vertices (an icosphere's vertex set is invariant under
  the icosahedral group, so it averages polynomials of degree <= 5 exactly like the sphere):
  ``S_xy = R^2 eps (2 B <n_x^2 n_y^2> + A <n_x^2 + n_y^2 - 4 n_x^2 n_y^2>) = R^2 eps (2B + 6A) / 15``
  with ``S_0 = R^2 / 3``, so **D_vertex = eps (B + 3 A) / 5**: B/5 for the normal part, 3A/5 for the
  tangential one. An affine map x -> (1 + eps E) x with E = (B/2)(e_x e_y + e_y e_x) is exactly
  the case A = B / 2, where both measures give eps B / 2.
"""
import math

import numpy as np
import pytest
import trimesh

from bead_model.particles.checks import random_rotation
from bead_model.particles.geometry import inclination_angle, vertex_taylor_deformation, volume
from bead_model.particles.mesh import icosphere_reference
from bead_model.particles.shape import (
    equivalent_ellipsoid,
    shape_flow_plane_axes,
    shape_inclination_angle,
    shape_taylor_deformation,
    volume_inertia_tensor,
)

MESHES = (642, 2562, 10242)


def _unit_sphere(n_vertices):
    x, t, r = icosphere_reference(n_vertices, 1.0)
    return x / r, t


def _tank_treading(n_vertices, eps, A, B):
    """Sphere of radius R (the 1.0-edge capsule) displaced by eps R (B Y n + A R grad_s Y)."""
    x, t, R = icosphere_reference(n_vertices, 1.0)
    n = x / np.linalg.norm(x, axis=1)[:, None]
    Y = n[:, 0] * n[:, 1]
    r_grad_Y = np.stack([n[:, 1], n[:, 0], np.zeros(len(n))], axis=1) - 2.0 * Y[:, None] * n
    return x + eps * R * (B * Y[:, None] * n + A * r_grad_Y), t


def test_exact_for_polyhedra_box_and_random_star_shape():
    # box: V = abc, J = V diag(a^2, b^2, c^2) / 12, centroid = box centre (exact to round-off)
    ext = np.array([1.0, 2.0, 3.0])
    box = trimesh.creation.box(extents=ext)
    x = np.asarray(box.vertices) + [0.3, -0.2, 5.0]
    V, c, J = volume_inertia_tensor(x, box.faces)
    assert V == pytest.approx(6.0, rel=1e-14)
    np.testing.assert_allclose(c, [0.3, -0.2, 5.0], atol=1e-14)
    np.testing.assert_allclose(J, np.diag(V * ext**2 / 12.0), atol=1e-13)
    # a non-convex, lumpy star-shaped polyhedron: compare with trimesh's mass properties
    # (trimesh gives the inertia I = tr(J) 1 - J about the centre of mass for unit density)
    xs, t = _unit_sphere(642)
    rng = np.random.default_rng(3)
    xs = xs * (1.0 + 0.3 * rng.random(len(xs)))[:, None] + [2.0, -1.0, 0.5]
    V, c, J = volume_inertia_tensor(xs, t)
    m = trimesh.Trimesh(xs, t, process=False)
    assert V == pytest.approx(m.volume, rel=1e-12)
    assert V == pytest.approx(volume(xs, t), rel=1e-12)
    np.testing.assert_allclose(c, m.center_mass, atol=1e-12)
    np.testing.assert_allclose(np.trace(J) * np.eye(3) - J, m.moment_inertia, atol=1e-12 * np.abs(J).max())


def test_sphere_and_ellipsoid_converge_at_second_order():
    """Unit sphere and the ellipsoid (1.5, 1.0, 0.7): V, J and the equivalent semi-axes.

    Measured relative errors of J_xx / (V a^2 / 5) (the same for all three axes by symmetry):
    -5.74e-3 (642), -1.44e-3 (2562), -3.61e-4 (10242): ratio 3.99 per subdivision, i.e. O(h^2)
    with the edge h halving; V / (4/3 pi abc) - 1: -8.6e-3, -2.2e-3, -5.4e-4 (same order).
    """
    a = np.array([1.5, 1.0, 0.7])
    errs_sphere, errs_ell, errs_vol = [], [], []
    for n in MESHES:
        x, t = _unit_sphere(n)
        V, c, J = volume_inertia_tensor(x, t)
        np.testing.assert_allclose(c, 0.0, atol=1e-14)
        # icosahedral symmetry: J is isotropic to round-off on the polyhedron itself
        assert np.abs(J - J[0, 0] * np.eye(3)).max() < 1e-14
        errs_sphere.append(abs(J[0, 0] / (4 * math.pi / 15) - 1.0))
        V, c, J = volume_inertia_tensor(x * a, t)
        rel = np.diag(J) / (V * a**2 / 5.0) - 1.0
        assert np.ptp(rel) < 1e-13 and np.abs(J - np.diag(np.diag(J))).max() < 1e-14
        errs_ell.append(abs(rel[0]))
        errs_vol.append(abs(V / (4.0 / 3.0 * math.pi * a.prod()) - 1.0))
        semi, axes = equivalent_ellipsoid(x * a, t)
        np.testing.assert_allclose(semi / a, semi[0] / a[0], rtol=1e-13)  # one common factor
        assert abs(semi[0] / a[0] - 1.0) < 3e-3
        np.testing.assert_allclose(np.abs(axes), np.eye(3), atol=1e-12)
    for errs in (errs_sphere, errs_ell, errs_vol):
        order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))  # per halving of h
        assert np.all((order > 1.9) & (order < 2.1)), (errs, order)
    assert errs_ell[-1] < 4e-4 and errs_sphere[-1] < 1e-3


def test_translation_invariance_and_rotation_covariance():
    x, t = _unit_sphere(642)
    a = np.array([1.4, 1.0, 0.8])
    rng = np.random.default_rng(7)
    x = x * a * (1.0 + 0.05 * rng.random(len(x)))[:, None] * 6.6
    V0, c0, J0 = volume_inertia_tensor(x, t)
    off = np.array([1.0e4, -2.0e4, 3.0e4])
    V1, c1, J1 = volume_inertia_tensor(x + off, t)
    assert V1 == pytest.approx(V0, rel=1e-10)
    np.testing.assert_allclose(c1 - off, c0, atol=1e-9)
    np.testing.assert_allclose(J1, J0, atol=1e-10 * np.abs(J0).max())
    for seed in range(3):
        Q = random_rotation(np.random.default_rng(seed))
        V2, c2, J2 = volume_inertia_tensor(x @ Q.T, t)
        assert V2 == pytest.approx(V0, rel=1e-12)
        np.testing.assert_allclose(c2, Q @ c0, atol=1e-12)
        np.testing.assert_allclose(J2, Q @ J0 @ Q.T, atol=1e-12 * np.abs(J0).max())
        s0, _ = equivalent_ellipsoid(x, t)
        s2, _ = equivalent_ellipsoid(x @ Q.T, t)
        np.testing.assert_allclose(s2, s0, rtol=1e-12)


def test_taylor_deformation_and_angle_exact_for_affine_ellipsoid():
    x, t = _unit_sphere(642)
    a, b, c = 8.0, 5.0, 6.0
    for phi in (0.0, 0.3, -1.1, 1.5):
        # major axis turned by phi from +y towards +x
        major = np.array([math.sin(phi), math.cos(phi), 0.0])
        minor = np.array([math.cos(phi), -math.sin(phi), 0.0])
        M = a * np.outer(major, major) + b * np.outer(minor, minor) + c * np.outer([0, 0, 1], [0, 0, 1])
        xe = x @ M.T + [30.0, 2.0, -1.0]
        D = shape_taylor_deformation(xe, t)
        assert D == pytest.approx((a - b) / (a + b), abs=1e-13)
        L, B, theta = shape_flow_plane_axes(xe, t)
        assert L / B == pytest.approx(a / b, rel=1e-13)
        assert L / a == pytest.approx(1.0, abs=3e-3)  # the polyhedron's overall O(h^2) factor
        assert shape_inclination_angle(xe, t) == pytest.approx(phi, abs=1e-12)
        assert shape_inclination_angle(xe, t) == pytest.approx(inclination_angle(xe), abs=1e-12)
        assert vertex_taylor_deformation(xe) == pytest.approx(D, abs=1e-13)  # both exact for an affine image
    # sign convention: theta in (-pi/2, pi/2], pi/2 itself for a major axis along x
    assert shape_inclination_angle(x * [2.0, 1.0, 1.0], t) == pytest.approx(math.pi / 2, abs=1e-12)
    assert shape_taylor_deformation(x, t) < 1e-14


def test_tangential_displacement_leaves_shape_D_unchanged_but_biases_vertex_D():
    """Tank-treading-like slide eps R A R grad_s Y (A = 1): D_vertex = 3 eps / 5, D_shape ~ 0.

    Measured D_shape / eps at eps = 0.01: 8.6e-3 (642), 2.2e-3 (2562), 5.8e-4 (10242), i.e. the
    O(eps h^2) change of the inscribed polyhedron (x 1/4 per subdivision), against
    D_vertex / eps = 0.59999 on every mesh. At 10242 D_shape / eps = 5.83e-4, 7.12e-4, 1.223e-3 at
    eps = 0.01, 0.02, 0.04: the continuum part of D_shape / eps grows like eps^2 (D_shape - c1 eps
    = 0.42 eps^3, see the module docstring), well inside the O(eps^2) asked of it.
    """
    ds_at_001 = []
    for n in MESHES:
        for eps in (0.01, 0.02, 0.04):
            x, t = _tank_treading(n, eps, A=1.0, B=0.0)
            d_shape, d_vertex = shape_taylor_deformation(x, t), vertex_taylor_deformation(x)
            assert d_vertex / eps == pytest.approx(3.0 / 5.0, abs=1e-3 * (eps / 0.04))
            assert d_shape / eps < 0.01
            assert d_shape < 0.016 * d_vertex
            if eps == 0.01:
                ds_at_001.append(d_shape / eps)
    r = np.array(ds_at_001[:-1]) / np.array(ds_at_001[1:])
    assert np.all((r > 3.5) & (r < 4.5)), ds_at_001  # discretisation part is O(h^2)
    # continuum part on the finest mesh: d(eps) = D_shape / eps - c1 grows like eps^2, so
    # (d(0.04) - d(0.01)) / (d(0.02) - d(0.01)) = (16 - 1) / (4 - 1) = 5 (3 if it grew like eps)
    d = {}
    for eps in (0.01, 0.02, 0.04):
        x, t = _tank_treading(10242, eps, 1.0, 0.0)
        d[eps] = shape_taylor_deformation(x, t) / eps
    assert (d[0.04] - d[0.01]) / (d[0.02] - d[0.01]) == pytest.approx(5.0, abs=0.3)
    assert 0.3 < (d[0.04] - d[0.01]) / (0.04**2 - 0.01**2) < 0.6  # the eps^3 coefficient, 0.42


def test_normal_displacement_gives_D_eps_B_over_2_and_vertex_D_B_over_5():
    """Normal bump eps R B Y n (B = 1): D_shape = eps B / 2 + O(eps^2, eps h^2), D_vertex = eps B / 5.

    Measured D_shape / (eps B / 2) at eps = 0.01: 0.9914 (642), 0.9978 (2562), 0.99943 (10242);
    theta = pi/4 for both measures.
    """
    errs = []
    for n in MESHES:
        for eps in (0.01, 0.02):
            x, t = _tank_treading(n, eps, A=0.0, B=1.0)
            ratio = shape_taylor_deformation(x, t) / (eps / 2.0)
            assert abs(ratio - 1.0) < 0.012
            assert vertex_taylor_deformation(x) / eps == pytest.approx(1.0 / 5.0, abs=1e-4)
            assert shape_inclination_angle(x, t) == pytest.approx(math.pi / 4, abs=1e-5)
            if eps == 0.01:
                errs.append(abs(ratio - 1.0))
    r = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((r > 3.5) & (r < 4.5)), errs
    # the affine map (A = B / 2): both measures exact, D = eps B / 2
    x, t = _tank_treading(642, 0.02, A=0.5, B=1.0)
    assert shape_taylor_deformation(x, t) == pytest.approx(0.01, abs=1e-13)
    assert vertex_taylor_deformation(x) == pytest.approx(0.01, abs=1e-13)


def test_inputs_validated_and_array_like_accepted():
    x, t = _unit_sphere(162)

    class Holder:  # anything with .numpy(), like a Warp array
        def __init__(self, a):
            self.a = a

        def numpy(self):
            return self.a

    V, c, J = volume_inertia_tensor(Holder(x.astype(np.float32)), Holder(t))
    assert V == pytest.approx(volume_inertia_tensor(x, t)[0], rel=1e-6)
    with pytest.raises(ValueError, match="outward"):
        volume_inertia_tensor(x, t[:, ::-1])
    with pytest.raises(ValueError, match="positions"):
        volume_inertia_tensor(x[:, :2], t)
    with pytest.raises(ValueError, match="triangles"):
        volume_inertia_tensor(x, t + len(x))
