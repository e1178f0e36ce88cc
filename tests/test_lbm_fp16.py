"""float16 storage of the populations (lbib.storage, FluidModel(storage="float16"), scene
precision "float16"): (f_q - w_q) 2^15 in IEEE binary16, loaded into float32, collided in float32,
rounded back to nearest.

Error model used for the tolerances below: a stored value x = f_q - w_q has a rounding error of at
most half an ulp, |dx| <= 2^-11 |x| (11-bit significand; the 2^15 scale keeps every |x| >= 2^-29 in
binary16's normal range), i.e. a relative error of the *deviation*, not of f_q. Physics checks take
the float32 tests' cases with the storage switched and a tolerance derived from that model.
"""
import math

import numpy as np
import pytest
import warp as wp

from lbib import flows
from lbib.fluid import FluidModel, FluidSolver, precision_options
from lbib.lattice import W
from lbib.storage import HALF_SCALE, Float16Storage
from lbib.watchdog import FLUID_COLUMNS, eval_fluid_watch
from validation.running.scene import scene_from_dict
from validation.running.solvers import assemble
from validation.running.sims.watchdog import WatchBuffer

HALF_REL = 2.0**-11
"""Largest relative rounding error of a stored deviation f_q - w_q (half an ulp of binary16)."""


def _run(solver, a, b, steps):
    for _ in range(steps):
        solver.step(a, b)
        a, b = b, a
    return a, b


def test_model_storage_attributes_and_refusals():
    """The precision label "float16" is float16 storage with float32 arithmetic: populations
    wp.float16, rho/u/force float32, 2 x 19 x 2 = 76 B moved per cell and step; float16 storage
    with float64 arithmetic and unknown storages are refused, naming the key."""
    m = FluidModel(4, 2, 2, 0.8, force_field=True, **precision_options("float16"), collision="trt")
    assert (m.storage, m.f_dtype, m.dtype, m.vec3, m.precision, m.bytes_per_cell) == (
        "float16", wp.float16, wp.float32, wp.vec3f, "float16", 76)
    assert FluidModel(4, 2, 2, 0.8, dtype=wp.float32, collision="trt").bytes_per_cell == 152
    s = m.state()
    assert s.f.dtype == wp.float16 and s.f.shape == (19, m.ncell) and s.force.dtype == wp.vec3f
    with pytest.raises(ValueError, match="storage='float16' computes in float32"):
        FluidModel(4, 2, 2, 0.8, dtype=wp.float64, storage="float16", collision="trt")
    with pytest.raises(ValueError, match="storage must be one of"):
        FluidModel(4, 2, 2, 0.8, storage="bfloat16", collision="trt", dtype=wp.float64)
    with pytest.raises(ValueError, match="precision must be one of"):
        precision_options("float8")


def test_init_and_readback_round_to_nearest(device):
    """init_rest / init_equilibrium store the shifted equilibrium rounded to nearest: the decoded
    populations equal the float32 model's, each rounded to binary16 after the 2^15 scale (so they
    differ from them by at most 2^-11 of the deviation), and populations()/total_mass() decode them."""
    rng = np.random.default_rng(5)
    rho = 1.0 + 0.01 * rng.standard_normal((4, 3, 2))
    u = 0.03 * rng.standard_normal((4, 3, 2, 3))
    out = {}
    for prec in ("float32", "float16"):
        m = FluidModel(4, 3, 2, 0.9, body_force=(0.0, 1e-5, 0.0), device=device, **precision_options(prec), collision="trt")
        s = FluidSolver(m)
        a = m.state()
        s.init_equilibrium(a, rho=rho, u=u)
        out[prec] = (s.shifted_populations(a), s.populations(a), s.total_mass(a))
    f32, f16 = out["float32"][0], out["float16"][0]
    expect = Float16Storage.decode(Float16Storage.encode(f32))  # f32 is exactly the float32 value
    np.testing.assert_array_equal(f16, expect)
    assert np.all(np.abs(f16 - f32) <= HALF_REL * np.abs(f32))
    assert np.abs(f16 - f32).max() > 0  # rounding really happened
    np.testing.assert_array_equal(out["float16"][1].reshape(19, -1), f16 + W[:, None])
    assert out["float16"][2] == pytest.approx(out["float32"][2], abs=HALF_REL * np.abs(f32).sum())


CASES = [
    # collision, walls, wall_velocity, body_force, force field
    ("trt", "two", (0.03, -0.05), (1e-4, 2e-4, -3e-4), True),
    ("bgk", "one", (0.02, 0.0), (2e-4, 0.0, 0.0), False),
    ("trt", "none", (0.0, 0.0), (0.0, -2e-4, 3e-4), True),
    ("bgk", "two", (0.04, 0.02), (0.0, 0.0, 0.0), False),
]


@pytest.mark.parametrize("collision,walls,uw,g,has_field", CASES)
def test_one_step_is_float32_arithmetic_rounded_once(device, collision, walls, uw, g, has_field):
    """Exactness of the arithmetic path: from the same float16-representable input, the float16
    kernel's output is the float32 kernel's output rounded to nearest binary16 (after the 2^15
    scale), i.e. within half a binary16 ulp of it; rho and u (write_macro) equal float32's (bit for
    bit on the CPU; on CUDA within one binary16 ulp, as the compiler may fuse multiply-adds
    differently in the two kernels). Every collision, wall and forcing variant of the stream-collide
    kernel; box 4 x 3 x 5."""
    rng = np.random.default_rng(11)
    shape = (4, 3, 5)
    x = 0.2 * W[:, None] * rng.uniform(-1.0, 1.0, (19, int(np.prod(shape))))
    x = Float16Storage.decode(Float16Storage.encode(x))  # representable in both formats
    field = 1e-4 * rng.standard_normal((x.shape[1], 3)).astype(np.float32)
    res = {}
    for prec in ("float32", "float16"):
        m = FluidModel(*shape, 0.7, collision=collision, walls=walls, wall_velocity=uw, body_force=g,
                       force_field=has_field, device=device, **precision_options(prec))
        s = FluidSolver(m)
        a, b = s.state_pair()
        if has_field:
            a.force.assign(field)
        s.set_shifted_populations(a, x)
        np.testing.assert_array_equal(s.shifted_populations(a), x)
        s.step(a, b, macroscopic=True)
        res[prec] = (b.f.numpy(), b.rho.numpy(), b.u.numpy())
    f32 = res["float32"][0]
    f16 = res["float16"][0]
    assert f16.dtype == np.float16
    err = np.abs(Float16Storage.decode(f16) - f32)
    if device == "cpu":  # one compiler, the same float32 code: bit for bit
        np.testing.assert_array_equal(f16, Float16Storage.encode(f32.astype(np.float64)))
        assert np.all(err <= HALF_REL * np.abs(f32.astype(np.float64)))
        np.testing.assert_array_equal(res["float16"][1], res["float32"][1])
        np.testing.assert_array_equal(res["float16"][2], res["float32"][2])
    else:  # NVRTC may contract the two kernels' float32 arithmetic differently (FMA): one binary16 ulp
        assert np.all(err <= 2.0 * HALF_REL * np.abs(f32.astype(np.float64)) + 2.0**-40)
        np.testing.assert_allclose(res["float16"][1], res["float32"][1], rtol=1e-6)
        np.testing.assert_allclose(res["float16"][2], res["float32"][2], rtol=0, atol=1e-7)


def test_mass_conserved_to_float16_round_off(device):
    """Total mass under every ingredient (moving walls, body force, random force field, random
    density): a step conserves the mass in exact arithmetic, so its only change is the rounding of
    the 19 stored values per cell, |dm_step| <= 2^-11 sum_{q,cells} |f_q - w_q| (+ float32 round-off
    of the collision, ~2^-22 of the same sum). The measured drift stays below that bound summed
    over the steps (it is a random-walk sum of many such errors, far below the bound)."""
    model = FluidModel(6, 3, 4, 0.73, collision="trt", walls="two", wall_velocity=(0.02, -0.03),
                       body_force=(1e-5, 2e-5, -1e-5), force_field=True, device=device,
                       **precision_options("float16"))
    solver = FluidSolver(model)
    a, b = solver.state_pair()
    rng = np.random.default_rng(3)
    a.force.assign(1e-4 * rng.standard_normal((model.ncell, 3)))
    solver.init_equilibrium(a, rho=1.0 + 0.01 * rng.standard_normal((6, 3, 4)),
                            u=0.02 * rng.standard_normal((6, 3, 4, 3)))
    m0 = solver.total_mass(a)
    bound = 0.0
    for _ in range(200):
        bound += (HALF_REL + 2.0**-22) * np.abs(solver.shifted_populations(a)).sum()
        solver.step(a, b)
        a, b = b, a
    drift = abs(solver.total_mass(a) - m0)
    assert drift <= bound, (drift, bound)
    assert drift < 1e-5 * m0  # measured (cpu): 4.4e-5 against the bound 0.11 (relative 6.1e-7 of m0)
    assert abs(m0 - model.ncell) > 1e-3  # the density really was perturbed


def _poiseuille_error(d, u0, tau, storage, device, from_rest):
    model = flows.poiseuille_model(d, u0, tau, collision="trt", dtype=wp.float32, device=device, storage=storage)
    solver = FluidSolver(model)
    exact = flows.poiseuille_profile(model.x_coordinates(), u0, d)
    a, b = solver.state_pair()
    solver.init_equilibrium(a, u=None if from_rest else np.stack([0 * exact, exact, 0 * exact], -1))
    steps = int(20.0 * (2 * d) ** 2 / (math.pi**2 * model.nu)) + 100  # slowest mode down by e^-20
    a, _ = _run(solver, a, b, steps)
    u = solver.fields(a)["u"][:, 0, 0, 1].astype(np.float64)
    return np.abs(u - exact).max() / u0


def test_poiseuille_float16_within_the_stall_estimate(device):
    """TRT 3/16 channel, d = 4, u0 = 0.05, tau = 0.8 (the float32 test's case). In float32 the
    parabola comes out to 1e-5 u0. In float16 the approach to the steady state stalls once the
    per-step change of a population falls below half its ulp. With u = (1 - delta) u_exact the
    net force on a node is g - eta (1 - delta) 2 u0 / d^2 = delta g (g = 2 nu u0 / d^2), which
    changes a population by ~ 3 w_q delta g per step; its half-ulp is 2^-12 |f_q - w_q| ~
    2^-12 3 w_q u0. The flow stops approaching the parabola at

        delta* ~ 2^-12 u0 / g = 2^-12 d^2 / (2 nu)   (0.0195 here; it grows as d^2 / nu).

    Measured (cpu, max |u - u_exact| / u0): from rest 9.9e-3, from the exact profile 6.5e-3
    (float32: 4.7e-6 and 1.7e-6): within delta*, 2e3..4e3 times float32's error."""
    d, u0, tau = 4, 0.05, 0.8
    nu = (tau - 0.5) / 3.0
    stall = 2.0**-12 * d**2 / (2.0 * nu)
    e32 = _poiseuille_error(d, u0, tau, "native", device, from_rest=True)
    assert e32 < 1e-5
    for from_rest in (True, False):
        e16 = _poiseuille_error(d, u0, tau, "float16", device, from_rest)
        assert e16 < stall, (from_rest, e16, stall)
        assert e16 > 10 * e32  # the cost is real (a test that could not fail otherwise)


def test_shear_wave_decays_at_nu_k2(device):
    """Periodic shear wave u_y = A sin(k x) (walls="none", L = 32, TRT tau = 0.8): the amplitude
    decays as exp(-nu k^2 t). Rate over 300 steps (ln A0/A = 1.16) from the projection on sin(k x):
    float32 within 1 % of nu k^2 (the lattice's O(k^2) dispersion; measured +0.13 %); float16
    within 0.5 % of float32's rate. Estimate: a step takes nu k^2 A = 3.9e-3 A off the amplitude
    and rounds it by up to 2^-12 A, 6 % of the decrement if that rounding were systematic; over
    300 steps and 32 nodes it averages down to ~ 0.06 / sqrt(9600) = 6e-4 (measured -1.2e-3)."""
    from lbib.flows import shear_wave_decay_rate

    rates = {}
    for prec in ("float32", "float16"):
        rates[prec], nu_k2 = shear_wave_decay_rate(prec, device, L=32, tau=0.8, A=0.05, steps=300)
    assert nu_k2 == pytest.approx((0.8 - 0.5) / 3.0 * (2.0 * math.pi / 32) ** 2, rel=1e-12)
    assert rates["float32"] == pytest.approx(nu_k2, rel=1e-2)
    assert rates["float16"] == pytest.approx(rates["float32"], rel=5e-3)


CAPSULE = {"domain": {"walls": "two", "d": 8, "length_y": 16, "length_z": 16},
           "flow": {"kind": "shear", "gammadot": 0.004},
           "particle": {"kind": "capsule", "n_vertices": 42, "shear_modulus": 0.01, "bending": 0.001,
                        "volume_modulus": 0.01, "center": [0.0, 8.0, 8.0]},
           "external_force": {"F_g": -1e-4}, "solver": {"kind": "lbm", "tau": 0.8, "precision": "float16"},
           "run": {"steps": 20, "check_every": 10}, "output": {"every": 10}, "device": "cpu"}


@pytest.fixture(scope="module")
def capsule16():
    sim = assemble(scene_from_dict(CAPSULE), "cpu")
    sim.advance(20)
    return sim


def test_scene_float16_capsule_runs_close_to_float32(capsule16):
    """solver.precision = "float16" validates, builds a float16-storage fluid with float32 fields
    and runs the fused coupled IBM step. After 20 steps the vertices of the float16 and float32 runs
    differ by less than 2^-11 (the relative rounding of a stored deviation) of their displacement
    (0.13; measured 1.2e-4 of it, cpu) and the interpolated velocities by less than 2^-11 of their
    largest value (measured 1.9e-4); the mass stays within 1e-5 (measured 3.1e-6, float32 1.7e-9)."""
    sim16 = capsule16
    m = sim16.fluid_model
    assert (m.storage, m.f_dtype, m.dtype) == ("float16", wp.float16, wp.float32)
    assert sim16.ibm._fused is not None and sim16.a.fluid.f.dtype == wp.float16
    data = {**CAPSULE, "solver": {**CAPSULE["solver"], "precision": "float32"}}
    sim32 = assemble(scene_from_dict(data), "cpu")
    sim32.advance(20)
    x16, x32 = sim16.positions(), sim32.positions()
    x0 = sim32.particle.reference_positions + np.array(CAPSULE["particle"]["center"])
    disp = np.abs(x32 - x0).max()
    assert disp > 0.1  # the capsule moved
    assert np.abs(x16 - x32).max() < HALF_REL * disp
    v16, v32 = sim16.a.velocities.numpy(), sim32.a.velocities.numpy()
    assert np.abs(v16 - v32).max() < HALF_REL * np.abs(v32).max()
    obs = sim16.observables()
    assert abs(obs["mass"][0] / m.ncell - 1.0) < 1e-5


def test_watchdog_trips_on_nan_in_float16_populations(capsule16):
    """A NaN planted in one binary16 population trips the populations_finite check; the healthy
    state passes. An overflow (|f - w| >= 2, stored as inf) trips it as well (fluid-only model)."""
    sim = capsule16
    ok, cause = sim.check()
    assert ok, cause
    arr = sim.state_arrays()["fluid/f"]
    keep = arr.numpy().copy()
    x = keep.copy()
    x[7, 1234] = np.float16(np.nan)
    arr.assign(x)
    try:
        ok, cause = sim.check()
    finally:
        arr.assign(keep)
    assert not ok and "watchdog populations_finite: non-finite lattice populations (1 cells)" in cause

    m = FluidModel(4, 2, 2, 0.8, **precision_options("float16"), collision="trt")
    s = FluidSolver(m)
    st = m.state()
    f = np.zeros((19, m.ncell))
    f[3, 5] = 2.5  # (f - w) 2^15 > 65504: stored as inf
    s.set_shifted_populations(st, f)
    assert np.isinf(st.f.numpy()[3, 5])
    w = WatchBuffer("cpu", [("fluid", FLUID_COLUMNS)])
    w.reset()
    eval_fluid_watch(m, st, w.values, w.col("fluid"))
    assert w.read()["fluid"]["nonfinite_cells"] == 1


def test_float16_checkpoint_restart_is_bitwise(tmp_path):
    """The HDF5 checkpoint stores the binary16 populations as they are (dtype float16); a restart
    continues bit for bit."""
    from validation.running.checkpoint import read_checkpoint

    scene = scene_from_dict(CAPSULE)
    straight = assemble(scene, "cpu")
    straight.advance(12)
    first = assemble(scene, "cpu")
    first.advance(6)
    ck = read_checkpoint(first.save_checkpoint(tmp_path / "ck.h5"))
    assert ck.arrays["fluid/f"].dtype == np.float16
    fresh = assemble(ck.scene, "cpu")
    fresh.load_state(ck.arrays, ck.step, ck.time)
    fresh.advance(6)
    a, b = straight.state_dict(), fresh.state_dict()
    for key in a:
        assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), key


def test_scale_is_exact_and_range():
    """The 2^15 scale is a power of two (exact both ways); the decoded range is [2^-29 (normal),
    65504 / 2^15 = 1.999]."""
    assert HALF_SCALE == 2.0**15
    x = np.array([2.0**-29, 1.999, -0.3, 1e-6, 0.0])
    back = Float16Storage.decode(Float16Storage.encode(x))
    assert np.all(np.abs(back - x) <= HALF_REL * np.abs(x))
    assert np.isinf(Float16Storage.encode(np.array([2.0]))[0])


def _accessor_kernel(storage, dtype, is32):
    from typing import Any

    from lbib.storage import get_storage
    load, load_select, store = get_storage(storage).accessors(dtype, is32)

    def access(f: wp.array2d(dtype=Any), g: wp.array2d(dtype=Any), sel: wp.array2d(dtype=wp.float32),
               ncell: int):
        c = wp.tid()
        for q in range(wp.static(19)):
            v = wp.static(load)(f, q, c)
            # element (18 - q, ncell - 1 - c) where c is even, (q, (c + 1) % ncell) elsewhere
            s = wp.static(load_select)(f, q, (c + 1) % ncell, wp.static(18 - q), ncell - 1 - c, c % 2 == 0)
            sel[q, c] = wp.float32(s)
            wp.static(store)(g, q, c, v + v)

    return wp.kernel(access, enable_backward=False, module="unique")


@pytest.mark.parametrize("is32", [True, False])
@pytest.mark.parametrize("dtype,storage", [(wp.float32, "native"), (wp.float64, "native"), (wp.float32, "float16")])
def test_population_accessors_address_row_q_column_c(device, dtype, storage, is32):
    """The storages' native accessors (lbib.storage) address element (q, c) of a (19, ncell) array
    at data[q ncell + c], with a 32-bit or a 64-bit index: load, store and load_select (its two
    candidates, picked per node) agree with numpy indexing, for each population dtype; FluidState
    refuses a non-contiguous view (the accessors would read the wrong elements) and a wrong shape;
    the model takes the 32-bit index up to 19 ncell = 2^31."""
    from lbib.fluid import FluidState
    from lbib.storage import get_storage, index32
    n = 37
    st = get_storage(storage)
    raw = (np.arange(19 * n, dtype=np.float64).reshape(19, n) % 97 - 48) / 64.0  # exact in binary16
    f = wp.array(st.encode(raw, dtype), dtype=st.array_dtype(dtype), device=device)
    g = wp.zeros_like(f)
    sel = wp.zeros((19, n), dtype=wp.float32, device=device)
    wp.launch(_accessor_kernel(storage, dtype, is32), dim=n, inputs=[f, g, sel, n], device=device)
    np.testing.assert_array_equal(st.decode(g.numpy()), 2.0 * raw)
    c = np.arange(n)
    expect = np.where(c % 2 == 0, raw[::-1, ::-1], raw[:, (c + 1) % n])
    np.testing.assert_array_equal(sel.numpy().astype(np.float64), expect)
    FluidState(f=f)  # contiguous (19, ncell): fine
    wide = wp.zeros((19, 2 * n), dtype=st.array_dtype(dtype), device=device)
    with pytest.raises(ValueError, match="not contiguous"):
        FluidState(f=wide[:, ::2])
    with pytest.raises(ValueError, match=r"shape \(19, ncell\)"):
        FluidState(f=wp.zeros((18, n), dtype=st.array_dtype(dtype), device=device))
    assert index32(113_025_455) and not index32(113_025_456)  # 19 * 113,025,455 = 2^31 - 3 (+ 19 > 2^31 - 1)
    assert FluidModel(4, 4, 4, 0.8, dtype="float32", device=device, collision="trt").access == (wp.float32, True)
