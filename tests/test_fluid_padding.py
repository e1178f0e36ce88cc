"""Padded z rows of the populations (FluidModel(z_stride=...), lbib.fluid.aligned_z_stride).

A padded model stores node (i, j, k) at (i * ny + j) * z_stride + k; the slots after each z row are
never read or written. So a padded fluid must evolve bitwise like the dense one (every node's update
is the same arithmetic on the same inputs), with NaN in its padding, and every host accessor must
return the dense cell order. The padding changes only where a z row starts in memory.
"""
import numpy as np
import pytest
import warp as wp

from bead_model.particles.model import build_capsule
from bead_model.particles.watchdog import reduce_watch, watch_init
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver, aligned_z_stride, precision_options
from lbib.watchdog import FLUID_COLUMNS, eval_fluid_watch

SHAPE = (8, 5, 6)
STRIDE = 9  # deliberately not a multiple of anything: the index map, not the alignment, is tested


def _poison_padding(model, state):
    """Fill the padding slots of ``state.f`` with NaN (the kernels must neither read nor write them)."""
    f = state.f.numpy().reshape(19, model.nx * model.ny, model.z_stride)
    f[:, :, model.nz:] = np.nan
    state.f.assign(f.reshape(19, model.f_cells))


def _padding(model, state) -> np.ndarray:
    return state.f.numpy().reshape(19, model.nx * model.ny, model.z_stride)[:, :, model.nz:].astype(np.float64)


def _fluid(walls, precision, z_stride, device):
    uw = (0.02, -0.01) if walls == "two" else (0.02, 0.0) if walls == "one" else (0.0, 0.0)
    m = FluidModel(*SHAPE, 0.8, walls=walls, wall_velocity=uw, body_force=(1e-5, 2e-5, -1e-5), force_field=True,
                   device=device, z_stride=z_stride, **precision_options(precision))
    return m, FluidSolver(m)


@pytest.mark.parametrize("walls", ["two", "one", "none"])
@pytest.mark.parametrize("precision", ["float32", "float64", "float16"])
def test_padded_rows_evolve_bitwise_like_dense_rows(device, walls, precision):
    """A random non-equilibrium start with a random force field, 7 steps (both sweep directions):
    populations, fields, wall forces, total mass and the watchdog's sums are bitwise those of the
    dense model, the NaN padding is neither read (no NaN anywhere) nor written (still NaN)."""
    rng = np.random.default_rng(3)
    shifted = 0.01 * rng.standard_normal((19, *SHAPE))
    force = 1e-4 * rng.standard_normal((np.prod(SHAPE), 3))
    got = []
    for zs in (None, STRIDE):
        m, s = _fluid(walls, precision, zs, device)
        a, b = s.state_pair()
        s.set_shifted_populations(a, shifted)
        a.force.assign(force.astype(np.float32 if m.dtype == wp.float32 else np.float64))
        if zs is not None:
            _poison_padding(m, a)
            _poison_padding(m, b)
        for _ in range(7):
            s.step(a, b)
            a, b = b, a
        s.macroscopic(a)
        values = wp.array(watch_init(FLUID_COLUMNS), dtype=wp.float64, device=device)
        eval_fluid_watch(m, a, values, 0)
        watch = reduce_watch(values.numpy(), FLUID_COLUMNS)
        fields = s.fields(a)
        got.append(dict(f=s.shifted_populations(a), rho=fields["rho"], u=fields["u"], walls=s.wall_forces(a),
                        mass=s.total_mass(a), bad=watch["nonfinite_cells"], dsum=watch["density_shift_sum"]))
        if zs is not None:
            assert np.isnan(_padding(m, a)).all() and np.isnan(_padding(m, b)).all()
    dense, padded = got
    assert np.isfinite(padded["f"]).all() and padded["bad"] == 0
    for key in ("f", "rho", "u"):
        np.testing.assert_array_equal(padded[key], dense[key], err_msg=key)
    assert padded["walls"].keys() == dense["walls"].keys()
    for name in dense["walls"]:
        np.testing.assert_array_equal(padded["walls"][name], dense["walls"][name])
    assert (padded["mass"], padded["dsum"]) == (dense["mass"], dense["dsum"])


def test_padded_init_and_accessors_use_the_dense_cell_order(device):
    """init_equilibrium writes each node's populations at its padded slot and leaves the padding 0;
    populations() and shifted_populations() return (19, nx, ny, nz) / (19, ncell) in dense order,
    equal to the dense model's."""
    rng = np.random.default_rng(8)
    rho = 1.0 + 0.01 * rng.standard_normal(SHAPE)
    u = 0.02 * rng.standard_normal((*SHAPE, 3))
    out, raw = [], []
    for zs in (None, STRIDE):
        m, s = _fluid("two", "float64", zs, device)
        a = m.state(force=None)
        s.init_equilibrium(a, rho=rho, u=u)
        assert a.f.shape == (19, SHAPE[0] * SHAPE[1] * (zs or SHAPE[2])) and m.f_cells == a.f.shape[1]
        raw.append(a.f.numpy().reshape(19, SHAPE[0], SHAPE[1], zs or SHAPE[2]))
        if zs is not None:
            assert not _padding(m, a).any()
        out.append((s.populations(a), s.shifted_populations(a)))
    np.testing.assert_array_equal(raw[1][:, :, :, : SHAPE[2]], raw[0])  # each node at its padded slot
    assert out[1][0].shape == (19, *SHAPE) and out[1][1].shape == (19, np.prod(SHAPE))
    for p, d in zip(out[1], out[0]):
        np.testing.assert_array_equal(p, d)


@pytest.mark.parametrize("mode", ["surface", "interior"])
@pytest.mark.parametrize("overlap", [False, True])
def test_coupled_step_on_padded_rows_is_bitwise_the_dense_step(mode, overlap):
    """The fused coupled step (serial, and overlapped: bulk and region launches) on a padded fluid
    gives the dense fluid's populations, force field and vertex positions, bitwise, on the CPU; the
    capsule sits across the periodic y and z seams, so the region's wrapped rows are exercised."""
    out = []
    for zs in (None, 23):
        model = FluidModel(24, 20, 18, 0.9, collision="bgk", walls="two", body_force=(0.0, 2e-6, 0.0),
                           force_field=True, dtype=wp.float32, device="cpu", z_stride=zs)
        fs = FluidSolver(model)
        fg = (0.0, -1e-3, 2e-4)
        cap = build_capsule(42, 1.0, shear_modulus=0.01, volume_modulus=0.1,
                            external_force=fg if mode == "surface" else None, device="cpu")
        s = IBMSolver(fs, cap, overlap=overlap, use_graph=False, interior_force=fg if mode == "interior" else None)
        x = cap.reference_positions + np.array([8.0, 19.6, 17.5]) + s.geometry.origin
        a, b = s.state_pair(x)
        if zs is not None:
            _poison_padding(model, a.fluid)
            _poison_padding(model, b.fluid)
        end = s.run(a, b, 12)
        out.append((fs.shifted_populations(end.fluid), end.fluid.force.numpy(), end.positions.numpy()))
        if zs is not None:
            assert np.isnan(_padding(model, end.fluid)).all()
    for name, d, p in zip(("populations", "force", "positions"), *out):
        assert np.isfinite(p).all(), name
        np.testing.assert_array_equal(p, d, err_msg=name)
    assert np.abs(out[0][1]).max() > 0  # the particle did spread a force


def test_aligned_z_stride_rounds_rows_up_to_whole_sectors():
    """32-byte sectors: 8 float32, 4 float64 or 16 float16 populations; the comparison lattice's rows
    of 100 become 104 in float32, stay 100 in float64; a row already whole is kept."""
    assert [aligned_z_stride(100, p) for p in ("float32", "float64", "float16")] == [104, 100, 112]
    assert [aligned_z_stride(n) for n in (1, 8, 9, 256)] == [8, 8, 16, 256]
    with pytest.raises(ValueError, match="nz must be an integer >= 1"):
        aligned_z_stride(0)
    with pytest.raises(ValueError, match="precision must be one of"):
        aligned_z_stride(100, "bfloat16")


@pytest.mark.parametrize("bad", [5, -1, 2.5, True, "104"])
def test_z_stride_below_nz_or_not_an_int_is_refused(bad):
    with pytest.raises(ValueError, match=rf"z_stride must be an integer >= nz=6 \(or None\), got z_stride={bad!r}"):
        FluidModel(*SHAPE, 0.8, z_stride=bad)
