"""Stepping ahead in a single run (validation.running.runner.run(ahead=...), validation.running.sims.frame):
an LBM run whose records, checks and HDF5 writes read a frame of their step while the next steps
are queued gives the same bits as reading the live state (every observable of run.h5, the mass
included, the trajectory, the divergence step, its cause and the last good state), on the CPU;
on CUDA to round-off. A frame keeps its step while the simulation steps on, and refuses what only
the live state holds."""
import copy
from pathlib import Path

import h5py
import numpy as np
import pytest
import warp as wp

from test_hard_cases import HUGE_CA_CAPSULE
from test_watchdog import LBM_CAPSULE
from validation.running.checkpoint import read_checkpoint
from validation.running.runner import FileOutput, SimulationDiverged, run
from validation.running.scene import load_scene, scene_from_dict
from validation.running.solvers import assemble

#: the watchdog tests' LBM capsule in shear, run longer: records every 20 steps, checks every 30
CAPSULE = LBM_CAPSULE | {"run": {"steps": 200, "check_every": 30}, "output": {"every": 20}}


def _h5_observables(path) -> dict:
    """Every dataset under /observables and /particles of a run.h5, by path."""
    out = {}
    with h5py.File(path, "r") as f:
        for group in ("observables", "particles"):
            if group in f:
                f[group].visititems(lambda name, obj, g=group: out.__setitem__(f"{g}/{name}", obj[()])
                                    if isinstance(obj, h5py.Dataset) else None)
    return out


def _run_both(tmp_path, scene, device="cpu", fields_every=None):
    res = {}
    for ahead in (True, False):
        out = tmp_path / f"ahead_{ahead}"
        traj = run(scene, device=device, ahead=ahead,
                   operations=[FileOutput(out, ["hdf5"], scene.output.every, fields_every)])
        res[ahead] = (traj, _h5_observables(out / "run.h5"))
    return res


def test_lbm_run_ahead_records_the_same_bits(tmp_path):
    """Records every 20 steps, checks every 30 (events at both), fields at 100: the frame path at the
    record and check steps, the live path at the field steps; every dataset of run.h5 (mass,
    centre of mass, deformation, volume, positions, the fields) is the same bits either way."""
    res = _run_both(tmp_path, scene_from_dict(CAPSULE), fields_every=100)
    (ta, ha), (tb, hb) = res[True], res[False]
    assert sorted(ha) == sorted(hb) and "observables/mass/value" in ha and "observables/fluid/u/value" in ha
    for name in ha:
        assert np.array_equal(ha[name], hb[name], equal_nan=True), name
    for name in ta._FIELDS:
        assert np.array_equal(getattr(ta, name), getattr(tb, name), equal_nan=True), name
    assert list(ta.step) == list(range(0, 201, 20))
    # the recorded mass is the lattice's: 16 x 16 x 16 nodes at rho = 1, to round-off
    assert "particles/particle/position/value" in ha
    assert abs(ha["observables/mass/value"][-1] - 16 * 16 * 16) < 1e-6 * 16 ** 3


def test_two_capsules_and_a_bare_fluid_run_ahead_record_the_same_bits(tmp_path):
    """Several particles (each its own watch columns and positions in the frame) and no particle
    (the mass alone): every dataset of run.h5 the same bits with and without frames."""
    two = load_scene(Path(__file__).parents[1] / "scenes" / "two_capsules_shear_lbm.toml")
    two = two.model_copy(update={"output": two.output.model_copy(update={"every": 20}), "device": "cpu",
                                 "run": two.run.model_copy(update={"steps": 120})})
    fluid = scene_from_dict({"domain": {"walls": "two", "d": 6, "length_y": 4, "length_z": 4},
                             "flow": {"kind": "poiseuille", "u0": 0.01},
                             "solver": {"kind": "lbm", "tau": 0.9, "init": "equilibrium"},
                             "run": {"steps": 100, "check_every": 30}, "output": {"every": 20}, "device": "cpu"})
    for name, scene in (("two", two), ("fluid", fluid)):
        res = _run_both(tmp_path / name, scene)
        ha, hb = res[True][1], res[False][1]
        assert sorted(ha) == sorted(hb) and "observables/mass/value" in ha
        for key in ha:
            assert np.array_equal(ha[key], hb[key], equal_nan=True), (name, key)
    assert "particles/particle_1/position/value" in _h5_observables(tmp_path / "two" / "ahead_True" / "run.h5")


def test_lbm_run_ahead_stops_at_the_same_step_with_the_same_last_good_state(tmp_path):
    """The capsule at Ca = 5.5 outgrows its IBM box; with frames the run stops at the same check,
    names the same cause and saves the same last good state (the previous check's, bitwise) as
    without."""
    errs = {}
    for ahead in (True, False):
        with pytest.raises(SimulationDiverged, match="force box") as exc:
            run(scene_from_dict(HUGE_CA_CAPSULE), ahead=ahead, out_dir=tmp_path / str(ahead))
        errs[ahead] = exc.value
    a, b = errs[True], errs[False]
    assert a.step == b.step and a.cause == b.cause
    ga, gb = read_checkpoint(a.saved), read_checkpoint(b.saved)
    assert ga.step == gb.step == a.step - 250
    assert sorted(ga.arrays) == sorted(gb.arrays)
    for name in ga.arrays:
        assert np.array_equal(ga.arrays[name], gb.arrays[name]), name


def test_a_frame_keeps_its_step_while_the_simulation_steps_on():
    """The view of step 10 after 15 more steps: its positions, observables and check are step
    10's (equal to a simulation stopped there); its mark_good makes step 10's state the last good
    one; the live state's arrays, fields and point data are refused."""
    scene = scene_from_dict(CAPSULE)
    sim, ref = assemble(scene, "cpu"), assemble(scene, "cpu")
    sim.advance(10)
    ref.advance(10)
    view = sim.capture_frame()
    sim.advance(15)
    assert view.step == 10 and sim.step == 25
    assert np.array_equal(view.positions(), ref.positions())
    assert not np.array_equal(sim.positions(), ref.positions())
    want, got = ref.observables(), view.observables()
    assert sorted(want) == sorted(got)
    for name in want:
        assert np.array_equal(np.asarray(want[name][0]), np.asarray(got[name][0]), equal_nan=True), name
    assert view.check() == ref.check()
    view.mark_good()
    assert sim._good_counters == (10, 10.0)
    for name, arr in ref.state_arrays().items():
        assert np.array_equal(sim._good[name].numpy(), arr.numpy()), name
    for live in (view.state_arrays, view.fields, view.point_data):
        with pytest.raises(RuntimeError, match="live state"):
            live()


@pytest.mark.gpu
def test_cuda_run_ahead_records_the_same_trajectory(tmp_path):
    """On cuda:0 the frame path gives the live path's trajectory and run.h5 to within the spread of
    two live runs (the IBM's float32 atomics add in another order from run to run, and a drift of
    1e-7 per step carries that round-off along): every dataset of the frame run lies within 4 times
    the two live runs' largest difference (plus one float32 rounding of the largest value) of the first."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    data = copy.deepcopy(CAPSULE) | {"device": "cuda:0"}
    scene = scene_from_dict(data)
    res = _run_both(tmp_path, scene, device="cuda:0", fields_every=100)
    out = tmp_path / "live_again"
    run(scene, device="cuda:0", ahead=False, operations=[FileOutput(out, ["hdf5"], scene.output.every, 100)])
    again = _h5_observables(out / "run.h5")
    (ta, ha), (tb, hb) = res[True], res[False]
    assert sorted(ha) == sorted(hb) == sorted(again)
    for name in ha:
        a, b, c = (np.asarray(x, dtype=np.float64) for x in (ha[name], hb[name], again[name]))
        assert a.shape == b.shape, name
        spread = float(np.max(np.abs(c - b), initial=0.0))
        scale = float(np.max(np.abs(b), initial=0.0))
        assert float(np.max(np.abs(a - b), initial=0.0)) <= 4.0 * spread + 1e-7 * scale + 1e-12, (name, spread)
    assert list(ta.step) == list(tb.step)
