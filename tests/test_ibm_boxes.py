"""One IBM box per particle in the fused coupled step (lbib.ibm.fused, the fluid's IBM launches of
lbib.fluid): two capsules of a ParticleGroup, each with its own box, against the reference
formulation (LaunchConfig(fused=False): the dense force field, no box); the overlapped step (bulk
and region launches, a node in two regions updated once by the lower-index region) against the
serial one; the momentum budget; the per-particle box checks; the box memory."""
import numpy as np
import pytest
import warp as wp

from bead_model.batched.group import build_group
from bead_model.particles import build_capsule
from bead_model.particles.repulsion import MembraneRepulsion
from bead_model.watch import reduce_watch, watch_init
from lbib.box import BBOX_SIZE, box_size
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver
from lbib.ibm.fused import OVERFLOW_BOX, OVERFLOW_MOTION, FusedStep
from lbib.lattice import CX, CY, CZ
from lbib.launch import LaunchConfig
from lbib.watchdog import FLUID_COLUMNS, eval_fluid_watch, ibm_watch_arrays
from region_fixtures import solver_region_mask

F_G = (0.0, -2e-3, 4e-4)
LONG = (16, 36, 16)  # long along y: two boxes of 15 nodes fit side by side
SHORT = (24, 20, 22)  # any two boxes of 15 nodes overlap
# name: (lattice, walls, interior force, centres in the paper frame)
CASES = {
    "far_periodic_surface": (LONG, "none", False, [(0.3, 8.2, 7.6), (-0.4, 26.1, 8.3)]),
    "far_walls_interior": (LONG, "two", True, [(0.6, 8.4, 7.9), (-0.7, 26.3, 8.2)]),
    "close_periodic_surface": (SHORT, "none", False, [(-3.0, 10.0, 11.0), (3.0, 10.6, 11.4)]),
    # across the y seam: unwrapped positions, so that the reference's one marking box over the
    # lattice holds both (the fused step's boxes would hold them at y = 18.8 as well)
    "close_walls_interior_seam": (SHORT, "two", True, [(-2.5, 1.0, 11.0), (2.6, -1.2, 11.5)]),
}
STEPS = 30


def _solver(case, fused=True, overlap=False, counter=None, steps_u=True, bulk_early_exit=None, device="cpu",
            use_graph=False, varied=False, interactions=None):
    """The case's float64 lattice (a y velocity varying along x, so that the capsules move and
    deform) and an IBMSolver over two 42-vertex capsules (F_g on the surface of each or on the
    enclosed nodes), with the fused step (``overlap`` or serial; ``bulk_early_exit`` None: the
    device's form of the bulk launch) or the reference formulation. ``varied``: the second capsule
    has other moduli (G, kappa, k_v, k_a, the Skalak law's C) and twice the surface force, both an
    area constraint and the Skalak law; ``interactions``: a function of the members giving the
    group's interactions."""
    shape, walls, interior, centres = CASES[case]
    model = FluidModel(*shape, 0.9, collision="bgk", walls=walls, force_field=True, dtype=wp.float64, device=device)
    fluid = FluidSolver(model)
    if varied:
        members = [build_capsule(42, 1.0, shear_modulus=0.02 * (1 + k), bending=0.01 * (1 + 2 * k),
                                 volume_modulus=0.2 * (1 + k), area_modulus=0.1 * (1 + 3 * k),
                                 external_force=None if interior else tuple((1 + k) * np.asarray(F_G)),
                                 membrane_law="skalak", skalak_C=1.0 + k, dtype=wp.float64, device=device)
                   for k in range(len(centres))]
    else:
        members = [build_capsule(42, 1.0, shear_modulus=0.02, bending=0.01, volume_modulus=0.2,
                                 external_force=None if interior else F_G, dtype=wp.float64, device=device)
                   for _ in centres]
    group = build_group(members, interactions(members) if interactions is not None else ())
    ibm = IBMSolver(fluid, group, delta="peskin", interior_force=F_G if interior else None, counter_force=counter,
                    launch=LaunchConfig(fused=fused, overlap=overlap if fused else False, use_graph=use_graph,
                                        bulk_early_exit=bulk_early_exit))
    a, b = ibm.state_pair(group.placed(centres))
    u = np.zeros((shape[0], 3))
    if steps_u:
        u[:, 1] = 0.01 * np.cos(np.linspace(0.0, 2.0, shape[0]))
    fluid.init_equilibrium(a.fluid, u=u)
    return ibm, a, b


def _state(ibm, s) -> list:
    return [s.positions.numpy(), s.velocities.numpy(), s.fluid.f.numpy(), s.fluid.force.numpy()]


def _box_ranges(ibm, state) -> list:
    """Per particle, the set of lattice nodes (i, j, k) of its box for ``state``'s bounding boxes."""
    g, box = ibm.geometry, ibm._fused.box
    n = (g.nx, g.ny, g.nz)
    bb = ibm._fused.bbox(state).numpy().reshape(-1, BBOX_SIZE)[:len(ibm.members)]  # not the union
    out = []
    for cmin in bb[:, :3]:
        axes = []
        for a in range(3):
            lo = cmin[a] - 2 if box[a] < n[a] else (0 if a == 0 and g.x_bounded else cmin[a])
            axes.append(np.arange(lo, lo + box[a]) % n[a])
        out.append({(i, j, k) for i in axes[0] for j in axes[1] for k in axes[2]})
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_per_particle_boxes_give_the_reference_trajectory(case):
    """30 steps of two capsules, each in its own box: positions, velocities, populations and the
    force field of the last step equal the reference formulation's to round-off, bit for bit where
    the boxes are disjoint (no node gets the force of both, so every sum is the reference's); the
    overlapped step (bulk and region launches) gives the serial step's state bit for bit, also where
    the boxes, and so the regions, overlap (each node updated once, the forces of both boxes summed).
    The interior force marks as many nodes as the reference's one marking over the lattice."""
    fused, a, b = _solver(case)
    fused._fused.refresh(a)  # the state's bounding boxes (run does it again)
    boxes = _box_ranges(fused, a)
    shared = boxes[0] & boxes[1]
    assert fused._fused.boxes == 2 and fused._fused.box == (15, 15, 15)
    assert (len(shared) == 0) == case.startswith("far")
    out = fused.run(a, b, STEPS)
    fused.check(out)
    got = _state(fused, out)
    ref, ra, rb = _solver(case, fused=False)
    want = _state(ref, ref.run(ra, rb, STEPS))
    moved = np.abs(got[0] - fused.particle.placed(CASES[case][3])).max()
    assert moved > 0.05  # the capsules moved and deformed: the comparison is not of a state at rest
    for x, y in zip(got, want):
        if case.startswith("far"):
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-13 * max(1.0, np.abs(y).max()))
    if fused.marker is not None:
        assert fused.marker.n_inside() == ref.marker.n_inside() > 0
        np.testing.assert_array_equal(fused.marker.inside_mask(), ref.marker.inside_mask())
    over, oa, ob = _solver(case, overlap=True)
    for x, y in zip(_state(over, over.run(oa, ob, STEPS)), got):
        np.testing.assert_array_equal(x, y)


@pytest.mark.gpu
@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("case", ["far_walls_interior", "close_periodic_surface"])
def test_overlapped_group_step_on_cuda_equals_the_serial_step(case):
    """On CUDA the group's own force terms run on the side stream beside the bulk launch (the bulk
    reads none of them): replayed from graphs, the overlapped step gives the serial step's state
    to round-off (both sum with atomics in no fixed order)."""
    over, oa, ob = _solver(case, overlap=True, device="cuda:0", use_graph=True)
    got = _state(over, over.run(oa, ob, STEPS))
    ser, sa, sb = _solver(case, overlap=False, device="cuda:0")
    want = _state(ser, ser.run(sa, sb, STEPS))
    assert np.abs(got[0] - over.particle.placed(CASES[case][3])).max() > 0.05
    for x, y in zip(got, want):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(y).max()))


@pytest.mark.parametrize("early", [True, False])
@pytest.mark.parametrize("case", ["close_walls_interior_seam", "close_periodic_surface", "far_periodic_surface"])
def test_bulk_and_region_launches_cover_the_regions_once(case, early):
    """Two capsules, close together (regions overlapping, across the y seam) or far apart: the bulk
    launch, with its union pre-test and either form of the region test, leaves exactly the union of
    the two regions (numpy's masks; the nodes outside both are its), and the region launch writes
    every node of both."""
    ibm, a, b = _solver(case, overlap=True, bulk_early_exit=early)
    st = ibm._fused
    st.refresh(a)
    k1, k2, region, _, bulk = st.plan(a, b, True)
    boxes = _box_ranges(ibm, a)
    assert bool(boxes[0] & boxes[1]) == case.startswith("close")
    b.fluid.f.fill_(float("nan"))
    bulk.launch()
    g = ibm.geometry
    untouched = np.isnan(b.fluid.f.numpy()).all(axis=0).reshape(g.nx, g.ny, g.nz)
    bb = a.bbox.numpy()
    want = solver_region_mask(ibm, bb, 0) | solver_region_mask(ibm, bb, 1)
    assert 0 < want.sum() < want.size
    assert np.array_equal(untouched, want)
    for launch in (k1, k2, region):
        launch.launch()
    assert np.isfinite(b.fluid.f.numpy()).all()


@pytest.mark.parametrize("case", ["close_periodic_surface", "far_periodic_surface"])
def test_momentum_budget_of_the_coupled_step(case):
    """A periodic box: the populations' momentum sum_x sum_q c_q f_q changes each step by the total
    force on the fluid, the vertex forces spread (2 F_g, the membranes' own forces summing to zero)
    plus the counter force -F_total (every node once, however many boxes hold it). With the counter
    force it stays zero to round-off; without, it grows by 2 F_g per step."""
    c = np.stack([CX, CY, CZ], axis=1).astype(np.float64)
    for counter, per_step in ((True, np.zeros(3)), (False, 2 * np.asarray(F_G))):
        ibm, a, b = _solver(case, counter=counter, steps_u=False)
        out = ibm.run(a, b, 20)
        p = c.T @ out.fluid.f.numpy().sum(axis=1)
        np.testing.assert_allclose(p, 20 * per_step, rtol=0, atol=1e-12)
        field = out.fluid.force.numpy().sum(axis=0)
        np.testing.assert_allclose(field, per_step, rtol=0, atol=1e-14)


def test_each_particle_is_checked_against_its_own_box():
    """The second particle's bounding box grown past its box (the first's fits): the watchdog's
    box_excess reports it and the next step raises the overflow flag; moved by 3 nodes in a step
    (overlapped step), the motion check of that particle raises its flag."""
    ibm, a, b = _solver("close_periodic_surface")
    r = ibm.run(a, b, 2)
    other = b if r is a else a
    bb = r.bbox.numpy()
    values = wp.array(watch_init(FLUID_COLUMNS), dtype=wp.float64, device="cpu")
    eval_fluid_watch(ibm.fluid.model, r.fluid, values, 0, **ibm_watch_arrays(ibm, r))
    assert reduce_watch(values.numpy(), FLUID_COLUMNS)["box_excess"] < 0
    grown = bb.copy()
    # particle 1 along y: 3 nodes more than its box holds (B - 2 MARGIN = 11 nodes)
    grown[BBOX_SIZE + 4] = grown[BBOX_SIZE + 1] + 11 - 1 + 3
    r.bbox.assign(grown)
    values = wp.array(watch_init(FLUID_COLUMNS), dtype=wp.float64, device="cpu")
    eval_fluid_watch(ibm.fluid.model, r.fluid, values, 0, **ibm_watch_arrays(ibm, r))
    assert reduce_watch(values.numpy(), FLUID_COLUMNS)["box_excess"] == 3
    ibm._step_kernels(r, other)
    assert int(ibm._fused.overflow.numpy()[0]) == OVERFLOW_BOX
    with pytest.raises(RuntimeError, match="max_extent"):
        ibm.check(other)

    ibm, a, b = _solver("close_periodic_surface", overlap=True)
    r = ibm.run(a, b, 2)
    other = b if r is a else a
    jumped = r.bbox.numpy()
    jumped[BBOX_SIZE + 1] += 3  # particle 1 as if it had moved 3 nodes along y in one step
    jumped[BBOX_SIZE + 4] += 3
    r.bbox.assign(jumped)
    ibm._step_kernels(r, other)
    assert int(ibm._fused.overflow.numpy()[0]) == OVERFLOW_MOTION
    with pytest.raises(RuntimeError, match="moved more than one node"):
        ibm.check(other)


def test_the_box_memory_is_per_particle():
    """Two capsules 32 nodes apart along y in a 24 x 64 x 24 lattice: their force (and u) buffer holds
    2 boxes of 15^3 nodes (3 R + 4 = 8.98 for R = 1.66), a quarter of the one box around both
    (the span of the centres plus 3 R + 4 along y: 24 x 47 x 24 nodes)."""
    model = FluidModel(24, 64, 24, 0.9, walls="none", force_field=True, dtype=wp.float64, device="cpu")
    members = [build_capsule(42, 1.0, shear_modulus=0.02, dtype=wp.float64, device="cpu") for _ in range(2)]
    ibm = IBMSolver(FluidSolver(model), build_group(members), interior_force=F_G)
    st = ibm._fused
    assert st.box == (15, 15, 15) and st.boxes == 2
    assert st.box_force.shape == st.u_box.shape == st.toggles.shape == ibm.marker.flags.shape == (2 * 15 ** 3,)
    assert st.boxinfo.shape == (10,) and ibm.marker.lo.shape == (6,)
    union = box_size(ibm.geometry, 32.0 + 3.0 * members[0].radius + 4.0)
    assert union == (24, 47, 24)
    assert 4 * st.box_force.shape[0] < int(np.prod(union))
    one = IBMSolver(FluidSolver(model), members[0])
    assert one._fused.box == st.box and one._fused.box_force.shape == (15 ** 3,)


@pytest.mark.parametrize("varied", [False, True])
@pytest.mark.parametrize("case", sorted(CASES))
def test_native_group_terms_give_the_group_forces_path_bit_for_bit(case, varied, monkeypatch):
    """A group of copies of one capsule (build_group's batched members) has its members' terms
    evaluated by K1/K2 (per-member volume and area sums, each member's moduli): 30 steps give bit for
    bit the state of the step that runs the group's compute_forces before K1 (positions, velocities,
    populations, force field), with the boxes disjoint or overlapping, the serial and the
    overlapped step; also with the members' moduli, areas and surface forces differing."""
    got = []
    for native in (True, False):
        monkeypatch.setattr(FusedStep, "_native_groups", native)
        for overlap in (False, True):
            ibm, a, b = _solver(case, overlap=overlap, varied=varied)
            assert ibm._fused.native == native and ibm._fused.multi
            if native:
                assert ibm._fused.flags_terms == (("skalak", True, True, True) if varied else
                                                  ("neo_hookean", True, True, False))
            got.append(_state(ibm, ibm.run(a, b, STEPS)))
    assert np.abs(got[0][0] - ibm.particle.placed(CASES[case][3])).max() > 0.05
    for other in got[1:]:
        for x, y in zip(got[0], other):
            np.testing.assert_array_equal(x, y)


def test_native_group_step_launches_no_group_term_kernel(monkeypatch):
    """Every Warp launch of 3 steps after the first (the steps' launches recorded): with the native
    group terms no kernel of the group's batched terms runs, and K1's name lists the terms it
    evaluates; with the group's compute_forces before K1, its batched kernels run every step (one
    per term, two for the volume: 5 per step with the neo-Hookean law, bending and the surface force)."""
    names = []
    real = wp.launch

    def spy(kernel, *args, **kwargs):
        names.append(kernel.key)
        return real(kernel, *args, **kwargs)

    counts = {}
    for native in (True, False):
        monkeypatch.setattr(FusedStep, "_native_groups", native)
        ibm, a, b = _solver("far_periodic_surface")
        out = ibm.run(a, b, 1)
        k1 = next(iter(ibm._plans.values()))[0][0].kernel.key
        assert k1 == ("ibm_prep_neo_hookean_dihedral_volume" if native else "ibm_prep")
        names.clear()
        monkeypatch.setattr(wp, "launch", spy)
        ibm.run(out, b if out is a else a, 3)
        monkeypatch.setattr(wp, "launch", real)
        counts[native] = sum(n.endswith("_batch") for n in names)
    assert counts == {True: 0, False: 5 * 3}


def test_a_group_with_a_repulsion_keeps_its_compute_forces():
    """Two capsules close together with a membrane repulsion between them: the fused step runs the
    group's compute_forces (the members' terms and the repulsion, not K1/K2's own terms), so the
    vertex forces of a step are those of compute_forces at its input positions bit for bit, and the
    repulsion's share of them is not zero."""
    def repulsion(members):
        offsets = np.cumsum([0] + [m.n_vertices for m in members])
        return [MembraneRepulsion(offsets, 0.01, 3.0, wp.float64, "cpu")]

    ibm, a, b = _solver("close_periodic_surface", interactions=repulsion)
    assert not ibm._fused.native and ibm._fused.terms == {}
    x0 = a.positions.numpy()
    ibm.run(a, b, 1)
    group = ibm.particle
    want = group.zeros_forces()
    group.compute_forces(a.positions, want)
    np.testing.assert_array_equal(ibm._forces.numpy(), want.numpy())
    bare = group.zeros_forces()
    build_group(group.members).compute_forces(wp.array(x0, dtype=wp.vec3d, device="cpu"), bare)
    assert np.abs(want.numpy() - bare.numpy()).max() > 1e-6
