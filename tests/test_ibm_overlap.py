"""The overlapped fused coupled step (LaunchConfig(overlap=True), lbib.ibm.fused.FusedStep): its bulk
and region launches update every node exactly once, the step gives the populations, forces and
positions of the serial fused step (bitwise on the CPU, where each node's arithmetic is the same),
with the bulk's early exit at a region's node (the CPU's default) and without it, and a box that
jumps more than one node is caught."""
import numpy as np
import pytest
import warp as wp

from lbib.bench import comparison_scene
from lbib.coupled import IBMSolver
from lbib.ibm.fused import OVERFLOW_MOTION
from lbib.launch import LaunchConfig
from region_fixtures import solver_region_mask

SHAPE = (24, 20, 22)
# capsule centres: mid-channel; near the wall at x = -d and across the periodic y and z ends
CENTRES = {"middle": None, "corner": (3.5, 19.2, 0.4)}


def _periodic_scene(overlap, early=None):
    """A fully periodic lattice (x too) with a small capsule across the x, y and z seams."""
    from bead_model.particles.model import build_capsule
    from lbib.fluid import FluidModel, FluidSolver

    model = FluidModel(*SHAPE, 0.9, collision="bgk", walls="none", force_field=True, dtype=wp.float32, device="cpu")
    fs = FluidSolver(model)
    cap = build_capsule(42, 1.0, shear_modulus=0.01, volume_modulus=0.1, external_force=(0.0, -1e-3, 2e-4),
                        device="cpu")
    s = IBMSolver(fs, cap, launch=LaunchConfig(overlap=overlap, use_graph=False, bulk_early_exit=early))
    x = cap.reference_positions + np.array([0.3, 19.6, 21.5]) + s.geometry.origin
    a, b = s.state_pair(x)
    return s, a, b


def _scene(mode, device, overlap, centre=None, early=None):
    if mode == "periodic":
        return _periodic_scene(overlap, early)
    s, a, b = comparison_scene(mode, device, SHAPE, 42, launch=LaunchConfig(overlap=False, use_graph=False))
    if overlap:
        s = IBMSolver(s.fluid, s.particle, delta="peskin", interior_force=s.interior_force,
                      launch=LaunchConfig(overlap=True, use_graph=False, bulk_early_exit=early))
    if centre is not None:
        x = s.particle.reference_positions + np.asarray(centre) + s.geometry.origin
        a.positions.assign(x.astype(np.float64))
    return s, a, b


@pytest.mark.parametrize("early", [True, False])
@pytest.mark.parametrize("where", sorted(CENTRES) + ["periodic"])
def test_bulk_and_region_launches_partition_the_lattice(where, early):
    s, a, b = _scene("periodic" if where == "periodic" else "surface", "cpu", True, CENTRES.get(where), early)
    assert s.launch.bulk_early_exit is early
    st = s._fused
    st.refresh(a)
    launches = st.plan(a, b, True)
    k1, k2, region, _, bulk = launches
    mask = solver_region_mask(s, a.bbox.numpy())
    assert 0 < mask.sum() < mask.size  # the region is a proper part of this lattice
    b.fluid.f.fill_(float("nan"))
    bulk.launch()
    f = b.fluid.f.numpy().reshape(19, *SHAPE)
    untouched = np.isnan(f).all(axis=0)
    assert np.array_equal(untouched, mask)  # the bulk wrote every node but the region's
    for launch in (k1, k2, region):
        launch.launch()
    assert np.isfinite(b.fluid.f.numpy()).all()  # the region launch wrote the rest


@pytest.mark.parametrize("mode, where", [(m, w) for m in ("surface", "interior") for w in sorted(CENTRES)]
                         + [("periodic", None)])
def test_overlapped_step_equals_the_serial_step_on_cpu(mode, where):
    """The serial step, the overlapped step with the bulk's early exit and without it: bitwise."""
    out = []
    for overlap, early in ((False, None), (True, True), (True, False)):
        s, a, b = _scene(mode, "cpu", overlap, CENTRES.get(where), early)
        r = s.run(a, b, 5)
        s.check(r)
        out.append([r.positions.numpy(), r.velocities.numpy(), r.fluid.f.numpy(), r.fluid.force.numpy()])
    for other in out[1:]:
        for x, y in zip(out[0], other):
            np.testing.assert_array_equal(x, y)


def test_the_region_follows_the_particle_not_the_box_capacity():
    """The comparison scene's capsule (radius 6.67, 642 vertices) spans 14 nodes per axis in a box of
    30 (sized for 3 R + 4): its region has 14 + 2 MARGIN + 2 = 20 nodes per axis, not 32."""
    s, a, b = comparison_scene("surface", "cpu", launch=LaunchConfig(overlap=True, use_graph=False))
    s._fused.refresh(a)
    bb = a.bbox.numpy()
    ext = bb[3:] - bb[:3] + 1
    assert s._fused.box == (30, 30, 30) and list(ext) == [14, 14, 14]
    mask = solver_region_mask(s, bb)
    assert mask.sum() == 20 ** 3
    b.fluid.f.fill_(float("nan"))
    launches = s._fused.plan(a, b, True)
    launches[-1].launch()  # the bulk
    assert np.isnan(b.fluid.f.numpy()[0]).sum() == 20 ** 3


@pytest.mark.parametrize("shift", [(3, 3), (0, -3), (-2, 0)])
def test_a_box_that_jumps_is_caught(shift):
    """cmin or fmax moving more than one node in a step (shift: added to both along y) is caught."""
    s, a, b = _scene("surface", "cpu", True)
    r = s.run(a, b, 2)  # a step since the refresh: the previous box is known
    s.check(r)
    other = b if r is a else a
    bb = r.bbox.numpy()
    bb[1] += shift[0]  # as if the particle had moved (or shrunk) along y in one step
    bb[4] += shift[1]
    r.bbox.assign(bb)
    s._step_kernels(r, other)
    assert int(s._fused.overflow.numpy()[0]) == OVERFLOW_MOTION
    with pytest.raises(RuntimeError, match="moved more than one node"):
        s.check(other)


def test_overlap_needs_the_fused_step():
    with pytest.raises(ValueError, match="overlap=True needs the fused step"):
        LaunchConfig(fused=False, overlap=True)
    with pytest.raises(ValueError, match="overlap must be None, True or False"):
        LaunchConfig(overlap="yes")


def test_default_overlaps_the_fused_step_on_every_device():
    """The fused step overlaps by default (on the CPU for the bulk launch's uniform force), with the
    bulk's early exit on the CPU only; the reference step never overlaps."""
    s, a, b = comparison_scene("surface", "cpu", SHAPE, 42, launch=LaunchConfig(use_graph=False))
    assert (s.launch.overlap, s.launch.bulk_early_exit) == (True, True)
    assert LaunchConfig.for_device("cpu").overlap is True
    assert LaunchConfig.for_device("cpu", fused=False).overlap is False
    assert IBMSolver(s.fluid, s.particle, launch=LaunchConfig(overlap=False)).launch.overlap is False
    if wp.is_cuda_available():
        cfg = LaunchConfig.for_device("cuda:0")
        assert (cfg.overlap, cfg.bulk_early_exit) == (True, False)
        assert LaunchConfig.for_device("cuda:0", fused=False).overlap is False


def test_a_moving_capsule_leaves_the_same_force_field_behind():
    """A capsule carried by a uniform flow (0.08 and -0.05 nodes per step along y and z) for 50 steps:
    its bounding box moves about 3 nodes, so the region launch resets the dense force field where
    the particle left, and box nodes outside the region keep the uniform force. Populations, dense
    force field, positions: bitwise the serial fused step's (CPU)."""
    out = []
    for overlap in (False, True):
        s, a, b = _periodic_scene(overlap)
        s.fluid.init_equilibrium(a.fluid, u=np.array([0.0, 0.08, -0.05]))
        x0 = a.positions.numpy().copy()
        r = s.run(a, b, 50)
        s.check(r)
        moved = r.positions.numpy().mean(axis=0) - x0.mean(axis=0)
        assert moved[1] > 2.0 and moved[2] < -1.2, moved  # several nodes: the region moved with it
        out.append([r.positions.numpy(), r.fluid.f.numpy(), r.fluid.force.numpy()])
    for x, y in zip(*out):
        np.testing.assert_array_equal(x, y)
    field = out[1][2].reshape(*SHAPE, 3)
    assert np.abs(field).max() > 0.0  # the particle's force is in the field
