"""Several capsules in one LBM scene ([[particles]]): one IBM coupling over all their vertices in
the shared fluid. Two capsules side by side sediment together (mirror symmetry) and faster than one
alone, swapping them permutes the outputs, the fluid's mass is conserved and the force spread onto
it is the sum of the particles' forces, the interior force marks the inside of both, and what does
not fit is refused before any step with its key named ``particles.<i>.<key>`` (or ``domain.<key>``)."""
import numpy as np
import pytest
from particles_fixtures import with_particles
import warp as wp

from bead_model.batched.group import build_group
from bead_model.particles import build_capsule, volume
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver
from lbib.launch import LaunchConfig
from validation.running.runner import run
from validation.running.scene import SceneError, scene_from_dict
from validation.running.sims import built_effects
from validation.running.solvers import assemble, estimate_memory

CAP = {"kind": "capsule", "n_vertices": 42, "edge_length": 1.0, "shear_modulus": 0.05, "bending": 0.01,
       "volume_modulus": 1.0}
L = 24
F_G = -2e-3


def _scene(centers=None, particles=None, steps=300, flow=None, walls="none", apply="surface", **extra):
    """An LBM scene (float64, L^3 nodes) of one capsule ([particle]) or several ([[particles]])."""
    domain = ({"walls": "none", "length_x": L, "length_y": L, "length_z": L} if walls == "none" else
              {"walls": "two", "d": L // 2, "length_y": L, "length_z": L})
    data = {"domain": domain, "solver": {"kind": "lbm", "precision": "float64"},
            "external_force": {"F_g": F_G, "apply": apply}, "run": {"steps": steps},
            "output": {"every": 50, "formats": ["hdf5"]}, "device": "cpu"}
    if flow is not None:
        data["flow"] = flow
    ps = particles if particles is not None else [{**CAP, "center": list(c)} for c in centers]
    return scene_from_dict(with_particles(data, ps) | extra)


def _velocity(traj) -> np.ndarray:
    """Mean velocity over the last two output intervals (past the start-up transient)."""
    return (traj.center_of_mass[-1] - traj.center_of_mass[-3]) / (traj.time[-1] - traj.time[-3])


def test_two_capsules_side_by_side_sediment_together_and_faster_than_one(tmp_path):
    """Capsules at x = -+s/2 in a periodic box under the same F_g e_y: the same velocity (the
    lattice is symmetric about x = 0), the x components opposite; close (s = 6, gap ~ 2.4 lattice
    units) each is carried by the other's flow and sinks faster than one alone in the same box.
    At s = L/2 they form a periodic array twice as dense as the single capsule's, which sinks
    slower (Hasimoto's correction -1.76 phi^(1/3) grows with the concentration): the interaction
    goes through the shared, periodic fluid."""
    u1 = _velocity(run(_scene([(0.0, 12.0, 12.0)]), out_dir=tmp_path / "one"))[1]
    assert u1 < 0
    for s, faster in ((6.0, True), (L / 2, False)):
        parts = run(_scene([(-s / 2, 12.0, 12.0), (s / 2, 12.0, 12.0)]), out_dir=tmp_path / f"two_{s:g}").particles
        ua, ub = _velocity(parts["particle_0"]), _velocity(parts["particle_1"])
        assert ua[1] == pytest.approx(ub[1], rel=1e-10)
        assert abs(ua[0] + ub[0]) < 1e-9 * abs(ua[1]) and abs(ua[0]) < 1e-3 * abs(ua[1])
        assert (ua[1] / u1 > 1.05) if faster else (ua[1] / u1 < 0.95), (s, ua[1] / u1)


def test_swapping_the_particles_permutes_the_outputs(tmp_path):
    """Two different capsules (shear moduli 0.05 and 0.2) in shear between walls under F_g: listed
    the other way round, particle_0's outputs are the other run's particle_1's and the reverse,
    to round-off (the order of the additions onto the shared force field changes)."""
    a = {**CAP, "center": [-3.0, 6.0, 12.0]}
    b = {**CAP, "shear_modulus": 0.2, "center": [3.0, 16.0, 12.0]}
    flow = {"kind": "shear", "gammadot": 0.002}
    ab = run(_scene(particles=[a, b], steps=200, flow=flow, walls="two"), out_dir=tmp_path / "ab").particles
    ba = run(_scene(particles=[b, a], steps=200, flow=flow, walls="two"), out_dir=tmp_path / "ba").particles
    moved = np.abs(ab["particle_0"].center_of_mass[-1] - ab["particle_0"].center_of_mass[0]).max()
    assert moved > 0.1
    for i, j in (("particle_0", "particle_1"), ("particle_1", "particle_0")):
        for name in ("center_of_mass", "taylor_deformation", "volume_ratio"):
            x, y = getattr(ab[i], name), getattr(ba[j], name)
            assert np.allclose(x, y, rtol=0, atol=1e-11 * max(1.0, np.abs(x).max())), (i, name)
    # the two capsules differ: the outputs are not merely equal for both
    assert np.abs(ab["particle_0"].taylor_deformation[-1] - ab["particle_1"].taylor_deformation[-1]) > 1e-4


def _coupled(interior: bool, centers, fused: bool = True, n_vertices: int = 42):
    """A periodic float64 L^3 fluid and an IBMSolver over a group of 42-vertex capsules at
    ``centers`` (F_g e_y on the surface of each, or on the enclosed fluid), no counter force; the
    fused step or the reference formulation."""
    model = FluidModel(L, L, L, tau=1.0, walls="none", force_field=True, dtype=wp.float64, device="cpu")
    fluid = FluidSolver(model)
    fext = None if interior else (0.0, F_G, 0.0)
    members = [build_capsule(n_vertices=n_vertices, edge_length=1.0, shear_modulus=0.05, bending=0.01, volume_modulus=1.0,
                             external_force=fext, dtype=wp.float64, device="cpu") for _ in centers]
    particle = members[0] if len(members) == 1 else build_group(members)
    x0 = particle.placed(centers) if len(members) > 1 else members[0].reference_positions + np.asarray(centers[0])
    ibm = IBMSolver(fluid, particle, interior_force=(0.0, F_G, 0.0) if interior else None, counter_force=False,
                    launch=LaunchConfig(fused=fused))
    a, b = ibm.state_pair(x0)
    fluid.init_equilibrium(a.fluid, rho=1.0)
    return ibm, a, b


def test_mass_is_conserved_and_the_spread_force_is_the_particles_total():
    """200 steps of two capsules under F_g each: the fluid's mass is unchanged to round-off; the
    force field of the last step sums to the vertex forces' sum (the delta kernels' weights sum to
    one in a periodic box), 2 F_g e_y up to the membranes' own (zero-sum) forces; each member's
    vertex forces are its own terms at its positions, bit for bit."""
    ibm, a, b = _coupled(False, [(-5.0, 12.0, 12.0), (5.0, 12.0, 12.0)])
    m0 = ibm.fluid.total_mass(a.fluid)
    cur = ibm.run(a, b, 200)
    assert ibm.fluid.total_mass(cur.fluid) == pytest.approx(m0, rel=1e-13)
    snap = ibm.snapshot(cur)
    # the recorded forces are those of the last step's input positions: recompute them there
    prev = b if cur is a else a
    forces = ibm.particle.zeros_forces()
    ibm.particle.compute_forces(prev.positions, forces)
    f = forces.numpy()
    assert np.array_equal(f, snap["forces"])
    field = snap["force"].reshape(-1, 3).sum(axis=0)
    assert np.allclose(field, f.sum(axis=0), rtol=0, atol=1e-14)
    assert np.allclose(f.sum(axis=0), [0.0, 2 * F_G, 0.0], rtol=0, atol=1e-12)
    x = prev.positions.numpy()
    for m, sl in zip(ibm.particle.members, ibm.particle.slices()):
        own = m.zeros_forces()
        m.compute_forces(wp.array(x[sl], dtype=wp.vec3d, device="cpu"), own)
        assert np.array_equal(own.numpy(), f[sl])


@pytest.mark.parametrize("fused", [True, False])
def test_the_interior_force_marks_the_inside_of_both(fused):
    """The interior variant over two capsules: the nodes marked inside are exactly those inside
    either alone (the parity of the ray crossings over all triangles of disjoint closed surfaces),
    about the sum of their volumes, and the force on them totals 2 F_g (F_g each)."""
    centers = [(-5.5, 12.0, 12.3), (5.5, 12.4, 12.0)]
    pair, a, b = _coupled(True, centers, fused, n_vertices=162)
    cur = pair.run(a, b, 1)
    mask = pair.snapshot(cur)["inside"].reshape(-1) > 0
    singles = []
    for c in centers:
        one, sa, sb = _coupled(True, [c], fused, n_vertices=162)
        singles.append(one.snapshot(one.run(sa, sb, 1))["inside"].reshape(-1) > 0)
    assert np.array_equal(mask, singles[0] | singles[1]) and not np.any(singles[0] & singles[1])
    n = pair.marker.n_inside()
    assert n == mask.sum() == singles[0].sum() + singles[1].sum()
    v = sum(volume(m.reference_positions, m.triangles_np) for m in pair.particle.members)
    assert 0.95 * v < n < 1.05 * v
    total = pair.snapshot(cur)["force"].reshape(-1, 3).sum(axis=0)
    assert total[1] == pytest.approx(2 * F_G, rel=1e-9)


def test_an_lbm_scene_of_two_particles_builds_its_parts_and_effects():
    """The assembled simulation reports each particle as a part with its observables, the effects
    read off the group, and a memory estimate covering both meshes."""
    scene = _scene([(-5.0, 12.0, 12.0), (5.0, 12.0, 12.0)], steps=2)
    sim = assemble(scene, "cpu")
    assert [p.name for p in sim.particle_parts()] == ["particle_0", "particle_1"]
    assert {"particle_0/center_of_mass", "particle_1/volume_ratio", "mass"} <= set(sim.observables())
    assert "particle:capsule" in built_effects(sim) and "external_force:surface" in built_effects(sim)
    ok, cause = sim.check()
    assert ok, cause
    assert set(sim.last_watch) == {"fluid", "particle_0", "particle_1"}
    one = estimate_memory(_scene([(0.0, 12.0, 12.0)], steps=2), "cpu")
    two = estimate_memory(scene, "cpu")
    assert two.peak("device") > one.peak("device")


# --- refused before any step, the key named -------------------------------------------------
def _problems(scene_kwargs) -> list:
    with pytest.raises(SceneError) as exc:
        _scene(**scene_kwargs)
    return exc.value.problems


def _has(problems, key, *words):
    return any(k == key and all(w in r for w in words) for k, _, r in problems)


def test_a_particle_touching_a_wall_is_refused_by_its_index():
    p = _problems({"centers": [(-4.0, 12.0, 12.0), (9.5, 12.0, 12.0)], "walls": "two"})
    assert _has(p, "particles.1.center", "IBM support reaches past the wall"), p
    assert not any(k.startswith("particles.0") for k, _, _ in p), p


def test_a_particle_outside_the_periodic_box_is_refused_by_its_index():
    p = _problems({"centers": [(0.0, 12.0, 30.0), (0.0, 5.0, 12.0)]})
    assert _has(p, "particles.0.center", "outside the periodic box", "along z"), p


def test_particles_near_each_other_through_the_periodic_boundary_are_accepted():
    """Centres at y = 2 and 22 (near each other through the periodic boundary, 20 apart in the
    coordinates): each particle has an IBM box of its own, so nothing need span less than the lattice
    but each particle with its support; the scene builds, steps, and the watchdog finds each in
    its box."""
    sim = assemble(_scene([(0.0, 2.0, 12.0), (0.0, 22.0, 12.0)], steps=2), "cpu")
    assert sim.ibm._fused.boxes == 2 and sim.ibm._fused.box == (15, 15, 15)
    sim.advance(4)
    ok, cause = sim.check()
    assert ok, cause
    assert sim.last_watch["fluid"]["box_excess"] < 0


def test_a_particle_wider_than_the_periodic_box_is_refused():
    """What several particles still need: each, with its IBM support, shorter than the lattice
    along every periodic axis (a 642-vertex capsule of edge 1.6, R = 10.6, in 24 nodes)."""
    p = _problems({"particles": [{**CAP, "center": [-8.0, 12.0, 12.0]},
                                 {**CAP, "n_vertices": 642, "edge_length": 1.6, "center": [5.0, 12.0, 12.0]}]})
    assert _has(p, "domain.length_y", "shorter than the particle diameter plus the IBM support"), p


def test_an_lbm_ring_among_particles_is_refused_by_its_index():
    ring = {"kind": "ring", "n_beads": 20, "bond_length": 1.0, "spring_k": 1.0, "center": [5.0, 12.0, 12.0]}
    p = _problems({"particles": [{**CAP, "center": [-5.0, 12.0, 12.0]}, ring]})
    assert _has(p, "particles.1.kind", "takes a capsule"), p
