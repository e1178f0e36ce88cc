"""The membrane-membrane repulsion (bead_model.particles.repulsion) and the particle group that
evaluates several particles on one array (bead_model.particles.group): forces are minus the
gradient of the energy, they obey Newton's third law, vanish beyond the cutoff and within one
particle, the group reproduces each member's own forces bitwise, and the explicit time-step bound
is below the measured limit of capsules pressed together."""
import numpy as np
import pytest
import warp as wp

from bead_model.batched.group import build_group
from bead_model.mobility import make_mobility
from bead_model.particles import build_capsule, build_ring
from bead_model.particles.group import ParticleGroup
from bead_model.particles.repulsion import MembraneRepulsion, contact_partners, repulsion_step_limit

wp.config.quiet = True


def _forces(term, x):
    xw = wp.array(x, dtype=wp.vec3d, device="cpu")
    f = wp.zeros(len(x), dtype=wp.vec3d, device="cpu")
    term.eval_forces(xw, f)
    return f.numpy().copy()


def _clouds(seed=3):
    """Two clouds of 30 and 20 points whose extents overlap by about the cutoff."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.0, 3.0, (30, 3))
    b = rng.uniform(0.0, 3.0, (20, 3)) + [2.4, 0.0, 0.0]
    return np.concatenate([a, b]), [0, 30, 50]


def test_forces_are_minus_the_energy_gradient():
    x, off = _clouds()
    rep = MembraneRepulsion(off, strength=0.7, range=0.9, dtype=wp.float64, device="cpu")
    assert len(rep.pairs(x)[0]) > 10  # the test sees many contacts
    f = _forces(rep, x)
    h = 1e-6
    fd = np.zeros_like(x)
    for i in range(len(x)):
        for c in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, c] += h
            xm[i, c] -= h
            fd[i, c] = -(rep.energy(xp) - rep.energy(xm)) / (2 * h)
    np.testing.assert_allclose(f, fd, rtol=0, atol=1e-7 * np.abs(f).max())


def test_newtons_third_law_total_force_and_torque_vanish():
    x, off = _clouds(5)
    rep = MembraneRepulsion(off, strength=2.0, range=1.0, dtype=wp.float64, device="cpu")
    f = _forces(rep, x)
    scale = np.abs(f).max()
    assert scale > 0.1
    assert np.abs(f.sum(axis=0)).max() < 1e-13 * scale * len(x)
    assert np.abs(np.cross(x, f).sum(axis=0)).max() < 1e-12 * scale * len(x)
    # each particle receives the opposite of the other's total
    np.testing.assert_allclose(f[:30].sum(axis=0), -f[30:].sum(axis=0), rtol=1e-12)


def test_zero_beyond_the_cutoff_and_at_it():
    x, off = _clouds()
    rep = MembraneRepulsion(off, strength=1.0, range=0.5, dtype=wp.float64, device="cpu")
    far = x.copy()
    far[30:] += [10.0, 0.0, 0.0]
    assert not np.any(_forces(rep, far)) and rep.energy(far) == 0.0
    # two vertices exactly r_c apart: no force (U is zero there, and so is its slope)
    pair = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    two = MembraneRepulsion([0, 1, 2], strength=1.0, range=0.5, dtype=wp.float64, device="cpu")
    assert not np.any(_forces(two, pair))
    closer = pair * 0.8
    np.testing.assert_allclose(_forces(two, closer), [[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]], rtol=1e-14)


def test_no_self_interaction_within_a_particle():
    x, _ = _clouds()
    one = MembraneRepulsion([0, len(x)], strength=1.0, range=1.0, dtype=wp.float64, device="cpu")
    assert not np.any(_forces(one, x)) and one.energy(x) == 0.0
    # split differently, only the pairs across the split interact
    two = MembraneRepulsion([0, 30, 50], strength=1.0, range=1.0, dtype=wp.float64, device="cpu")
    ij, r = two.pairs(x)
    assert np.all((ij[:, 0] < 30) & (ij[:, 1] >= 30))
    assert two.energy(x) == pytest.approx(0.5 * np.sum((1.0 - r) ** 2), rel=1e-14)


def test_a_group_evaluates_each_member_as_alone_bitwise():
    """A ring of 16 beads and a capsule of 42 vertices (different kinds and sizes) far apart: the
    group's forces are each member's own forces (the same kernels on views), bit for bit."""
    ring = build_ring(16, 2.5, spring_k=0.175, bending=6.0, external_force=(0.0, -0.1, 0.0))
    cap = build_capsule(42, 1.0, shear_modulus=0.1, bending=0.05, volume_modulus=1.0, area_modulus=0.3)
    rep = MembraneRepulsion([0, 16, 58], strength=1.0, range=0.5, dtype=wp.float64, device="cpu")
    group = ParticleGroup([ring, cap], [rep])
    rng = np.random.default_rng(1)
    x = group.placed([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]]) + 0.05 * rng.standard_normal((58, 3))
    xw = wp.array(x, dtype=wp.vec3d)
    f = wp.zeros(58, dtype=wp.vec3d)
    group.compute_forces(xw, f)
    for m, s in zip(group.members, group.slices()):
        own = wp.zeros(m.n_vertices, dtype=wp.vec3d)
        m.compute_forces(wp.array(x[s], dtype=wp.vec3d), own)
        assert np.array_equal(f.numpy()[s], own.numpy())
    assert group.energy(x) == pytest.approx(ring.energy(x[:16]) + cap.energy(x[16:]), rel=1e-14)


def test_the_step_bound_is_below_the_measured_limit_of_pressed_capsules():
    """Two 42-vertex capsules whose facing caps are pressed flat to a gap of 0.1 r_c: the largest
    eigenvalue of M K (dense RPY mobility, dense repulsion Hessian by central differences) gives
    the explicit limit 2 / lambda_max, which is above repulsion_step_limit."""
    n, rc, eps, a = 42, 1.0, 1.0, 0.2
    caps = [build_capsule(n, 1.0), build_capsule(n, 1.0)]
    R = caps[0].radius
    rep = MembraneRepulsion([0, n, 2 * n], eps, rc, wp.float64, "cpu")
    group = build_group(caps, [rep])
    x = group.placed([[0.0, 0.0, 0.0], [2 * R + 0.1 * rc, 0.0, 0.0]])
    x[:n, 0] = np.minimum(x[:n, 0], R)
    x[n:, 0] = np.maximum(x[n:, 0], R + 0.1 * rc)
    assert len(rep.pairs(x)[0]) >= 5
    mob = make_mobility("rpy", a, 1.0, [])
    m = 3 * 2 * n
    xw, fw, uw = (wp.zeros(2 * n, dtype=wp.vec3d) for _ in range(3))

    def force(y):
        xw.assign(y.reshape(-1, 3))
        group.compute_forces(xw, fw)
        return fw.numpy().reshape(-1).copy()  # numpy() of a CPU array is a view

    K, M, h = np.zeros((m, m)), np.zeros((m, m)), 1e-6
    for k in range(m):
        e = np.zeros(m)
        e[k] = h
        K[:, k] = -(force(x.reshape(-1) + e) - force(x.reshape(-1) - e)) / (2 * h)
        xw.assign(x)
        fw.assign((e / h).reshape(-1, 3))
        mob.velocities(xw, fw, uw)
        M[:, k] = uw.numpy().reshape(-1)
    lam = np.linalg.eigvals(M @ K).real.max()
    bound = repulsion_step_limit(eps, a, 1.0, contact_partners(caps[0].reference_positions, rc))
    assert 0 < bound < 2.0 / lam, (bound, 2.0 / lam)


def test_bad_offsets_and_sizes_are_refused():
    with pytest.raises(ValueError, match="offsets must be increasing"):
        MembraneRepulsion([0, 5, 5], 1.0, 1.0, wp.float64, "cpu")
    with pytest.raises(ValueError, match="strength"):
        MembraneRepulsion([0, 5, 9], 0.0, 1.0, wp.float64, "cpu")
    rep = MembraneRepulsion([0, 16, 40], 1.0, 1.0, wp.float64, "cpu")
    with pytest.raises(ValueError, match="built for 40 vertices"):
        ParticleGroup([build_ring(16, 2.5), build_capsule(42, 1.0)], [rep])
