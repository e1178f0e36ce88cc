"""The device watchdog (validation.running.sims.watchdog, lbib.watchdog, bead_model.particles.watchdog):
it trips on a planted NaN in the populations and in the positions, on an inverted triangle, on a
lattice speed above the limit and on a volume drift; it does not trip on a healthy run; an
untripped check costs one small device -> host copy."""
import copy

import numpy as np
import pytest
import warp as wp

from validation.running.checkpoint import read_checkpoint
from validation.running.runner import Operation, SimulationDiverged, run
from validation.running.scene import scene_from_dict
from validation.running.solvers import assemble

LBM_CAPSULE = {"domain": {"walls": "two", "d": 8, "length_y": 16, "length_z": 16},
               "flow": {"kind": "shear", "gammadot": 0.004},
               "particle": {"kind": "capsule", "n_vertices": 42, "shear_modulus": 0.01, "bending": 0.001,
                            "volume_modulus": 0.01, "center": [0.0, 8.0, 8.0]},
               "external_force": {"F_g": -1e-4}, "solver": {"kind": "lbm", "tau": 0.8},
               "run": {"steps": 40, "check_every": 10}, "output": {"every": 10}, "device": "cpu"}
BEAD_CAPSULE = {"domain": {"walls": "two", "d": 60.0}, "flow": {"kind": "poiseuille", "u0": 0.5},
                "particle": {"kind": "capsule", "n_vertices": 42, "bead_radius": 0.2, "center": [30.0, 0.0, 0.0]},
                "external_force": {"F_g": -0.01}, "solver": {"kind": "bead", "dt": 0.2, "integrator": "heun"},
                "run": {"steps": 40, "check_every": 10}, "output": {"every": 10}, "device": "cpu"}


@pytest.fixture(scope="module", params=["cpu"] + ([pytest.param("cuda:0", marks=pytest.mark.gpu)]
                                                     if wp.is_cuda_available() else []))
def lbm(request):
    """An LBM capsule after 20 steps, on every Warp device (cuda:0 only where there is one)."""
    sim = assemble(scene_from_dict(LBM_CAPSULE), request.param)
    sim.advance(20)
    return sim


def _planted(sim, name, edit):
    """Check ``sim`` with array ``name`` of its state edited by ``edit(numpy copy)``; restore after."""
    arr = sim.state_arrays()[name]
    keep = arr.numpy().copy()
    x = keep.copy()
    edit(x)
    arr.assign(x)
    try:
        return sim.check()
    finally:
        arr.assign(keep)


def test_healthy_lbm_capsule_passes_with_its_values(lbm):
    ok, cause = lbm.check()
    assert ok and cause == ""
    fl, pa = lbm.last_watch["fluid"], lbm.last_watch["particle"]
    assert fl["nonfinite_cells"] == 0 and 0.0 < np.sqrt(fl["speed2_max"]) < 0.04  # walls at +-0.032
    assert fl["box_overflow"] == 0 and fl["box_excess"] < 0
    assert pa["inverted_triangles"] == 0 and pa["orientation_min"] > 0.5
    assert abs(pa["volume"] / lbm._pwatches[0].volume0 - 1.0) < 1e-2


def test_nan_in_one_population_trips(lbm):
    ok, cause = _planted(lbm, "fluid/f", lambda f: f.__setitem__((7, 1234), np.nan))
    assert not ok and "watchdog populations_finite: non-finite lattice populations (1 cells)" in cause


def test_infinity_in_one_vertex_trips(lbm):
    ok, cause = _planted(lbm, "ibm/positions", lambda x: x.__setitem__((5, 2), np.inf))
    assert not ok and "watchdog positions_finite: non-finite membrane vertex positions (1 vertices)" in cause


def test_inverted_triangle_trips(lbm):
    """Swapping two neighbouring vertices flips the two triangles of their edge."""
    i, j = lbm.particle.triangles_np[0][:2]
    ok, cause = _planted(lbm, "ibm/positions", lambda x: x.__setitem__([i, j], x[[j, i]]))
    assert not ok and "watchdog triangles: 2 inverted membrane triangles" in cause


def test_speed_above_the_limit_trips(lbm):
    """0.3 added to the +x population of one cell: |u| ~ 0.3 / 1.3 = 0.23 > 1.5 x 0.1."""
    ok, cause = _planted(lbm, "fluid/f", lambda f: f.__setitem__((1, 99), f[1, 99] + 0.3))
    assert not ok and "watchdog lattice_speed: max |u| = 0.23" in cause and "above the limit 0.15" in cause


def test_an_untripped_check_is_one_small_copy(lbm, monkeypatch):
    """Every host read of a Warp array goes through wp.array.numpy: a check makes exactly one, of
    the (32, 13) float64 watch array (3.3 KiB)."""
    lbm.check()  # kernels built
    reads = []
    orig = wp.array.numpy

    def counting(self):
        reads.append((self.shape, self.dtype))
        return orig(self)

    monkeypatch.setattr(wp.array, "numpy", counting)
    assert lbm.check()[0]
    assert reads == [((32, 13), wp.float64)]


def test_total_mass_is_the_host_sum_read_from_one_small_copy(lbm, monkeypatch):
    """FluidSolver.total_mass reduces on the device (float64 per cell): it equals the float64 host
    sum of the decoded populations to round-off, copies only the (32, 5) watch array, and a NaN in
    one population makes it NaN (it is not silently skipped)."""
    fluid, state = lbm.fluid, lbm._fluid_state()
    host = lbm.fluid_model.ncell + fluid.shifted_populations(state).sum(dtype=np.float64)
    assert abs(fluid.total_mass(state) - host) < 1e-12 * host
    assert abs(host / lbm.fluid_model.ncell - 1.0) < 1e-5  # a real density, not the shift alone
    reads = []
    orig = wp.array.numpy
    monkeypatch.setattr(wp.array, "numpy", lambda self: (reads.append(self.shape), orig(self))[1])
    fluid.total_mass(state)
    assert reads == [(32, 5)]
    monkeypatch.undo()
    f = state.f.numpy()
    keep = f.copy()
    f[3, 77] = np.nan
    state.f.assign(f)
    try:
        assert np.isnan(fluid.total_mass(state))
    finally:
        state.f.assign(keep)


def test_bead_watchdog_trips_on_nan_inversion_and_volume_but_not_when_healthy():
    sim = assemble(scene_from_dict(BEAD_CAPSULE), "cpu")
    sim.advance(20)
    assert sim.check() == (True, "")
    ok, cause = _planted(sim, "bead/positions", lambda x: x.__setitem__((3, 0), np.nan))
    assert not ok and "non-finite bead positions (1 beads)" in cause
    i, j = sim.particle.triangles_np[4][:2]
    ok, cause = _planted(sim, "bead/positions", lambda x: x.__setitem__([i, j], x[[j, i]]))
    assert not ok and "inverted membrane triangles" in cause
    c = sim.positions().mean(axis=0)
    ok, cause = _planted(sim, "bead/positions", lambda x: x.__setitem__(slice(None), c + 1.1 * (x - c)))
    assert not ok and "watchdog volume: volume drift V/V0 - 1 = 0.33" in cause  # 1.1^3 - 1


class _PlantNaN(Operation):
    """Writes a NaN into the populations once, at step ``at`` (an operation, so between steps)."""

    def __init__(self, at):
        self.period, self.at, self.at_start = at, at, False

    def __call__(self, sim, ctx):
        if sim.step == self.at:
            f = sim.state_arrays()["fluid/f"]
            x = f.numpy()
            x[0, 0] = np.nan
            f.assign(x)


def test_a_run_stops_at_the_next_check_naming_it_with_the_last_good_state(tmp_path):
    """NaN planted after the check of step 15 (every due operation is preceded by a check); the
    check at step 20 stops the run; the last good state is the checkpoint of step 15, the state of a
    run never disturbed."""
    data = copy.deepcopy(LBM_CAPSULE)
    scene = scene_from_dict(data)
    with pytest.raises(SimulationDiverged) as exc:
        run(scene, steps=40, operations=[_PlantNaN(15)], out_dir=tmp_path)
    err = exc.value
    assert err.step == 20 and "run diverged at step 20: watchdog populations_finite" in str(err)
    good = read_checkpoint(err.saved)
    assert good.step == 15 and np.all(np.isfinite(good.arrays["fluid/f"]))
    ref = assemble(scene, "cpu")
    ref.advance(15)
    assert np.array_equal(ref.state_dict()["fluid/f"], good.arrays["fluid/f"])
    assert np.array_equal(ref.positions(), good.arrays["ibm/positions"])
