"""Geometry helpers: volume/area of meshes, centre of mass, vertex-cloud Taylor deformation and
inclination angle."""
import math

import numpy as np
import pytest
import trimesh

from bead_model.particles import (
    build_ring,
    center_of_mass,
    gyration_tensor,
    inclination_angle,
    inertia_tensor,
    principal_axes,
    surface_area,
    vertex_taylor_deformation,
    volume,
)
from bead_model.particles.checks import random_rotation


def _sphere(sub=3, r=1.0):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int32)


def test_volume_and_area_of_boxes_and_spheres():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    x, t = np.asarray(box.vertices), np.asarray(box.faces)
    assert volume(x, t) == pytest.approx(6.0, rel=1e-14)
    assert surface_area(x, t) == pytest.approx(22.0, rel=1e-14)
    assert volume(x, t[:, ::-1]) == pytest.approx(-6.0, rel=1e-14)  # inward winding flips the sign
    # translation far away does not change the volume (centroid-based formula)
    assert volume(x + 1e4, t) == pytest.approx(6.0, rel=1e-9)
    # polyhedral sphere approaches 4/3 pi R^3 from below as it is refined
    errs = []
    for sub in (2, 3, 4):
        xs, ts = _sphere(sub, 2.0)
        v = volume(xs, ts)
        assert v < 4 / 3 * math.pi * 8
        errs.append(1 - v / (4 / 3 * math.pi * 8))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1) and errs[1] / errs[2] == pytest.approx(4.0, rel=0.1)


def test_center_of_mass_and_inertia_of_ring():
    m = build_ring(n_beads=16, bond_length=1.0)
    x = m.reference_positions + np.array([3.0, -2.0, 1.0])
    np.testing.assert_allclose(center_of_mass(x), [3.0, -2.0, 1.0], atol=1e-14)
    # planar regular polygon: isotropic in-plane gyration R^2/2, moment about the normal R^2
    np.testing.assert_allclose(gyration_tensor(x), np.diag([m.radius**2 / 2] * 2 + [0.0]), atol=1e-13)
    np.testing.assert_allclose(inertia_tensor(x)[2, 2], m.radius**2, rtol=1e-13)


@pytest.mark.parametrize("shape", ["capsule_vertices", "ring"])
def test_vertex_taylor_deformation_of_affinely_stretched_shapes(shape):
    # an affine stretch diag(L, B) of an isotropic cloud gives D = (L - B)/(L + B) exactly, at any
    # rotation in the flow plane; a stretch along the neutral axis z does not change D
    if shape == "ring":
        x0 = build_ring(n_beads=16, bond_length=1.0).reference_positions
    else:
        x0, _ = _sphere(3)
    assert vertex_taylor_deformation(x0) == pytest.approx(0.0, abs=1e-12)
    L, B = 1.3, 0.8
    for theta in (0.3, -0.6, 1.2):
        # major axis turned from +y towards +x by theta
        major = np.array([math.sin(theta), math.cos(theta), 0.0])
        minor = np.array([math.cos(theta), -math.sin(theta), 0.0])
        a = L * np.outer(major, major) + B * np.outer(minor, minor) + 1.7 * np.outer([0, 0, 1.0], [0, 0, 1.0])
        x = x0 @ a.T + np.array([10.0, 5.0, -3.0])
        assert vertex_taylor_deformation(x) == pytest.approx((L - B) / (L + B), rel=1e-12)
        assert inclination_angle(x) == pytest.approx(theta, abs=1e-12)


def test_inclination_in_shear_direction_is_positive():
    # a small simple shear x -> x + s x e_y (flow u_y = gammadot x) tilts the sphere towards +pi/4
    x0, _ = _sphere(2)
    x = x0.copy()
    x[:, 1] += 0.05 * x0[:, 0]
    assert inclination_angle(x) == pytest.approx(math.pi / 4, abs=0.02)
    assert inclination_angle(x) > 0


def test_principal_axes_rotate_with_the_shape():
    rng = np.random.default_rng(0)
    x0, _ = _sphere(3)
    x = x0 * np.array([2.0, 1.5, 1.0])
    q = random_rotation(rng)
    lengths, axes = principal_axes(x @ q.T)
    # vertex cloud of a unit icosphere: <x^2> = 1/3 in every direction
    np.testing.assert_allclose(lengths, np.array([2.0, 1.5, 1.0]) / math.sqrt(3), rtol=1e-12)
    np.testing.assert_allclose(np.abs(axes.T @ q), np.eye(3), atol=1e-10)
