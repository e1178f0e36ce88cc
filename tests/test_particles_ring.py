"""Ring polymer: reference geometry, springs and logarithmic bending against energy and analytic forces."""
import math

import numpy as np
import pytest
import warp as wp

from bead_model.particles import build_ring, ring_radius
from bead_model.particles.checks import forces_numpy, gradient_check, net_force_and_torque, random_rotation

PAPER = dict(n_beads=16, bond_length=2.5, spring_k=0.175, bending=6.0)


def _deformed(model, rng, amp=0.3):
    return model.reference_positions + amp * rng.standard_normal(model.reference_positions.shape)


def test_reference_radius_from_chord():
    # chord of the regular 16-gon equals b; the paper's 6.36 is the perimeter estimate N b / (2 pi)
    m = build_ring(**PAPER)
    x = m.reference_positions
    chords = np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1)
    np.testing.assert_allclose(chords, 2.5, rtol=1e-14)
    assert m.radius == pytest.approx(6.4073, abs=1e-4)
    assert 16 * 2.5 / (2 * math.pi) == pytest.approx(6.366, abs=1e-3)
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), m.radius, rtol=1e-14)
    np.testing.assert_allclose(x[:, 2], 0.0)  # in the flow plane
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-14)


def test_reference_is_force_free(device):
    m = build_ring(**PAPER, device=device)
    f = forces_numpy(m, m.reference_positions)
    assert np.abs(f).max() < 1e-12  # typical force scale k b = 0.44


def test_bending_alone_is_scale_invariant_on_regular_polygon(device):
    # bending depends on angles only: a regular polygon of ANY radius is a bending equilibrium,
    # while the bending force of a non-regular polygon is not zero
    m = build_ring(n_beads=12, bond_length=1.0, bending=2.0, device=device)
    for s in (0.5, 1.0, 3.0):
        f = forces_numpy(m, s * m.reference_positions)
        assert np.abs(f).max() < 1e-12
    x = m.reference_positions.copy()
    x[0] *= 1.1
    assert np.abs(forces_numpy(m, x)).max() > 1e-2


def test_spring_force_on_dilated_polygon_is_analytic(device):
    # regular polygon of chord s*b: each bead feels 2 k (s b - b) sin(pi/N), pointing to the centre
    n, b, k, s = 10, 2.0, 0.7, 1.3
    m = build_ring(n_beads=n, bond_length=b, spring_k=k, device=device)
    x = s * m.reference_positions
    f = forces_numpy(m, x)
    radial = -x / np.linalg.norm(x, axis=1, keepdims=True)
    expected = 2 * k * (s * b - b) * math.sin(math.pi / n)
    np.testing.assert_allclose(f, expected * radial, rtol=1e-12, atol=1e-13)


def test_bending_small_angle_limit(device):
    # V_b ~ N kappa/8 beta^2 - N kappa/2 ln 2 for a regular polygon with exterior angle beta = 2 pi/N
    n, kappa = 200, 3.0
    m = build_ring(n_beads=n, bond_length=1.0, bending=kappa, device=device)
    beta = 2 * math.pi / n
    expected = -n * kappa / 2 * math.log(1 + math.cos(beta))
    assert m.energy(m.reference_positions) == pytest.approx(expected, rel=1e-12)
    assert m.energy(m.reference_positions) + n * kappa / 2 * math.log(2) == pytest.approx(
        n * kappa / 8 * beta**2, rel=1e-3)


@pytest.mark.parametrize("name", ["ring_spring", "ring_bending", "external_force"])
def test_force_is_minus_energy_gradient(device, name):
    rng = np.random.default_rng(1)
    m = build_ring(**PAPER, external_force=(0.3, -1.0, 0.2), device=device)
    x = _deformed(m, rng)
    errs = gradient_check(m.term(name), x, rng)
    if name == "external_force":  # linear energy: central differences are exact up to round-off
        assert errs.max() < 1e-10
        return
    assert errs[-1] < 1e-4
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 3.0) & (ratios < 5.5)), (errs, ratios)


def test_internal_forces_have_no_net_force_or_torque(device):
    rng = np.random.default_rng(2)
    m = build_ring(**PAPER, device=device)
    x = _deformed(m, rng, amp=0.5) + np.array([30.0, -4.0, 2.0])
    f = forces_numpy(m, x)
    net, torque = net_force_and_torque(x, f)
    scale = np.abs(f).max()
    assert scale > 1e-2
    assert np.abs(net).max() < 1e-12 * scale * len(x) * 10
    assert np.abs(torque).max() < 1e-11 * scale * len(x) * m.radius


def test_energy_invariant_and_forces_covariant_under_rigid_motion(device):
    rng = np.random.default_rng(3)
    m = build_ring(**PAPER, device=device)
    x = _deformed(m, rng)
    q = random_rotation(rng)
    t = rng.uniform(-20, 20, 3)
    y = x @ q.T + t
    assert m.energy(y) == pytest.approx(m.energy(x), rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(forces_numpy(m, y), forces_numpy(m, x) @ q.T, atol=1e-12)


def test_float32_matches_float64(device):
    rng = np.random.default_rng(4)
    m64 = build_ring(**PAPER, external_force=(0, -0.01, 0), device=device)
    m32 = build_ring(**PAPER, external_force=(0, -0.01, 0), dtype=wp.float32, device=device)
    x = _deformed(m64, rng)
    f64 = forces_numpy(m64, x)
    f32 = forces_numpy(m32, x)
    assert np.abs(f32 - f64).max() < 1e-5 * np.abs(f64).max()


def test_uniform_force_splits_total_force():
    m = build_ring(n_beads=8, bond_length=1.0, external_force=(0.0, -0.01, 0.0))
    f = forces_numpy(m, m.reference_positions)
    np.testing.assert_allclose(f, np.tile([0.0, -0.01 / 8, 0.0], (8, 1)), rtol=1e-14)
    np.testing.assert_allclose(f.sum(axis=0), [0.0, -0.01, 0.0], rtol=1e-14)


@pytest.mark.parametrize("kwargs,bad", [
    (dict(n_beads=2), "n_beads"), (dict(n_beads=4.0), "n_beads"), (dict(bond_length=-1.0), "bond_length"),
    (dict(spring_k=0.0), "spring_k"), (dict(bending=float("nan")), "bending"),
    (dict(external_force=(1.0, 2.0)), "external_force"), (dict(dtype=np.float64), "dtype"),
])
def test_bad_parameters_raise(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        build_ring(**kwargs)


def test_hexagon_circumradius_equals_side():
    assert ring_radius(6, 1.0) == pytest.approx(1.0, rel=1e-14)
