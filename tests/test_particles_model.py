"""ParticleModel and builders: exactly the declared terms are built and act; contract of the arrays."""
import itertools
from functools import partial

import numpy as np
import pytest
import warp as wp

from bead_model.particles import build_capsule, build_ring, volume
from bead_model.particles.checks import forces_numpy

CAPSULE_TERMS = [("shear_modulus", 0.1, "neo_hookean"), ("bending", 0.1, "dihedral_bending"),
                 ("volume_modulus", 3.0, "volume"), ("area_modulus", 0.5, "area"),
                 ("external_force", (0.0, -0.01, 0.0), "external_force")]
RING_TERMS = [("spring_k", 0.175, "ring_spring"), ("bending", 6.0, "ring_bending"),
              ("external_force", (0.0, -0.01, 0.0), "external_force")]


@pytest.mark.parametrize("builder,table,size", [(build_capsule, CAPSULE_TERMS, dict(n_vertices=42)),
                                                 (build_ring, RING_TERMS, dict(n_beads=8))])
def test_builders_carry_exactly_the_declared_terms(builder, table, size):
    for mask in itertools.product([False, True], repeat=len(table)):
        kwargs = {key: (value if on else None) for (key, value, _), on in zip(table, mask)}
        m = builder(**size, **kwargs)
        assert m.term_names == [name for (_, _, name), on in zip(table, mask) if on]
        for (key, value, _), on in zip(table, mask):
            assert m.parameters[key] == (value if on else None)


def test_undeclared_terms_do_not_act(device):
    m = build_capsule(162, 1.0, volume_modulus=3.0, device=device)
    # a volume-preserving affine stretch: no force without the membrane ...
    x = m.reference_positions * np.array([1.2, 1 / 1.2, 1.0])
    assert volume(x, m.triangles_np) == pytest.approx(volume(m.reference_positions, m.triangles_np), rel=1e-12)
    assert np.abs(forces_numpy(m, x)).max() < 1e-12
    # ... but a clear one with it
    m2 = build_capsule(162, 1.0, shear_modulus=0.1, volume_modulus=3.0, device=device)
    assert np.abs(forces_numpy(m2, x)).max() > 1e-2
    # only the external force: exactly F/N on every vertex of any shape
    m3 = build_capsule(162, 1.0, external_force=(0.0, -0.01, 0.0), device=device)
    f = forces_numpy(m3, 1.3 * x + 5.0)
    np.testing.assert_array_equal(f, np.tile(forces_numpy(m3, m3.reference_positions)[0], (162, 1)))
    assert f[0] == pytest.approx([0.0, -0.01 / 162, 0.0], rel=1e-14)
    # no term at all: zero force, zero energy
    m4 = build_ring(n_beads=8, bond_length=1.0, device=device)
    assert m4.terms == [] and np.all(forces_numpy(m4, 2.0 * m4.reference_positions) == 0.0)
    assert m4.energy(m4.reference_positions) == 0.0


def test_compute_forces_overwrites_and_checks_arrays(device):
    m = build_ring(n_beads=8, bond_length=1.0, spring_k=1.0, device=device)
    x = m.positions_array(1.1 * m.reference_positions)
    f = m.zeros_forces()
    m.compute_forces(x, f)
    first = f.numpy().copy()
    m.compute_forces(x, f)  # zeroes first, does not accumulate across calls
    np.testing.assert_array_equal(f.numpy(), first)
    assert x.dtype is wp.vec3d and x.device == wp.get_device(device)
    bad = wp.zeros(8, dtype=wp.vec3f, device=device)
    with pytest.raises(ValueError, match="vec3d"):
        m.compute_forces(x, bad)
    with pytest.raises(ValueError, match="shape"):
        m.compute_forces(x, wp.zeros(7, dtype=wp.vec3d, device=device))


def test_connectivity_exposed_for_ibm():
    c = build_capsule(162, 1.0, dtype=wp.float32)
    assert c.triangles_np.dtype == np.int32 and c.triangles_np.shape == (320, 3)
    assert c.triangles.dtype is wp.vec3i and c.bonds is None and c.vec_type is wp.vec3f
    assert volume(c.reference_positions, c.triangles_np) > 0  # outward winding
    r = build_ring(n_beads=16, bond_length=2.5)
    np.testing.assert_array_equal(r.bonds_np, np.stack([np.arange(16), (np.arange(16) + 1) % 16], axis=1))
    assert r.bonds.dtype is wp.vec2i and r.triangles is None


@pytest.mark.parametrize("kwargs,bad", [
    (dict(n_vertices=600), "n_vertices"), (dict(n_vertices=True), "n_vertices"),
    (dict(edge_length=0.0), "edge_length"), (dict(shear_modulus=-0.1), "shear_modulus"),
    (dict(bending="0.1"), "bending"), (dict(volume_modulus=float("inf")), "volume_modulus"),
    (dict(area_modulus=0), "area_modulus"), (dict(external_force=(0, "a", 0)), "external_force"),
    (dict(dtype=float), "dtype"),
])
def test_capsule_bad_parameters_raise(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        build_capsule(**kwargs)


@pytest.mark.parametrize("kind", ["ring", "capsule"])
def test_reference_is_a_stable_equilibrium(kind):
    """A sheared and stretched particle relaxes back to its reference shape (x += dt F, overdamped):
    the energy decreases monotonically to its reference value and the Taylor deformation goes to 0
    (the shape's D: for the capsule from its enclosed volume, for the ring from its beads)."""
    from bead_model.particles import vertex_taylor_deformation
    from bead_model.particles.shape import shape_taylor_deformation

    rng = np.random.default_rng(21)
    if kind == "ring":
        m = build_ring(n_beads=16, bond_length=2.5, spring_k=0.175, bending=6.0)
        dt, steps = 0.1, 2500
        taylor_deformation = vertex_taylor_deformation
    else:
        m = build_capsule(162, 1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0)
        dt, steps = 0.2, 1500
        taylor_deformation = partial(shape_taylor_deformation, triangles=m.triangles_np)
    x = m.reference_positions * np.array([1.2, 1 / 1.2, 1.0]) + 0.1 * rng.standard_normal((m.n_vertices, 3))
    x[:, 1] += 0.2 * x[:, 0]
    d0, e_ref = taylor_deformation(x), m.energy(m.reference_positions)
    energies = []
    for _ in range(steps):
        x = x + dt * forces_numpy(m, x)
        energies.append(m.energy(x))
    assert d0 > 0.15 and taylor_deformation(x) < d0 / 30
    assert np.all(np.diff(energies) <= 1e-13)
    # the reference is the minimum: approached from above, never undershot
    assert -1e-12 < energies[-1] - e_ref < 2e-3 * (energies[0] - e_ref)
    # back to the reference radius (up to a rigid motion)
    r = np.linalg.norm(x - x.mean(axis=0), axis=1)
    assert r.mean() == pytest.approx(m.radius, rel=1e-3)


def test_recorded_launches_follow_arrays_and_their_contents(device):
    """Launches are recorded per (positions, forces) pair: alternating state arrays (as a solver
    does), refilling an array in place, and more pairs than the cache holds all give fresh forces."""
    m = build_capsule(42, 1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0, area_modulus=0.5,
                      external_force=(0.0, -0.01, 0.0), device=device)
    rng = np.random.default_rng(5)
    xs = [m.reference_positions + 0.05 * rng.standard_normal((42, 3)) for _ in range(6)]
    expected = [forces_numpy(build_capsule(42, 1.0, shear_modulus=0.1, bending=0.1, volume_modulus=3.0,
                                           area_modulus=0.5, external_force=(0.0, -0.01, 0.0)), x) for x in xs]
    arrays = [m.positions_array(x) for x in xs]
    outs = [m.zeros_forces(), m.zeros_forces()]
    for rep in range(2):
        for k, a in enumerate(arrays):
            out = outs[k % 2]
            m.compute_forces(a, out)
            np.testing.assert_allclose(out.numpy(), expected[k], rtol=1e-12, atol=1e-15)
    a = arrays[0]
    a.assign(m.positions_array(xs[3]))  # same array object, new contents
    m.compute_forces(a, outs[0])
    np.testing.assert_allclose(outs[0].numpy(), expected[3], rtol=1e-12, atol=1e-15)
    with pytest.raises(AttributeError, match="fixed at construction"):
        m.term("volume").modulus = 1.0


def test_benchmark_script_runs_and_checks(device):
    """The GPU timing script: float32 and float64 forces agree with CPU float64, no net internal force."""
    from bead_model.particles.benchmark import run

    rows = run(device, repeat=2)
    assert [r["case"] for r in rows] == ["ring N=16"] * 2 + ["capsule N=642"] * 2 + ["capsule N=2562"] * 2
    for r in rows:
        tol = 1e-5 if r["dtype"] == "float32" else 1e-12
        assert r["max_rel_err_vs_cpu64"] < tol and r["net_internal_force"] < tol, r
        assert r["us_per_call"] > 0
