"""Campaigns batch bead runs by themselves: the grouping, batched results equal to the single runs'
(bitwise on the CPU), per-member resuming, and a diverging member that stops alone."""
import copy
import json
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
import warp as wp

from bead_model.stability import explicit_step_limit, smallest_mobility_eigenvalue
from validation.running.batch import run_batch
from validation.campaigns import load_campaign, load_table, run_campaign
from validation.campaigns.batching import batch_key, batch_size, plan_tasks
from validation.campaigns.cli import main
from validation.campaigns.run import busy_workers, overhead_seconds
from validation.running.runner import SimulationDiverged, run
from validation.running.sims.bead import (_PREFLIGHT, batched_preflight_values, build_mobility, preflight_key,
                                          preflight_many)
from validation.running.sims.bead_batch import BatchedBeadSimulation
from validation.running.sims.particle import build_particles, build_shared_particles, initial_positions
from validation.running.scene import SceneError, scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenes" / "fig5b_capsule_walls_antiparallel.toml"


def _scene(u0=0.05, fg=-0.01, xc=30.0, dt=0.2, steps=120, **solver):
    d = tomllib.loads(BASE.read_text())
    d["particle"]["n_vertices"] = 42
    d["flow"]["u0"], d["external_force"]["F_g"] = u0, fg
    d["particle"]["center"] = [xc, 0.0, 0.0]
    d["run"]["steps"], d["output"]["every"] = steps, 20
    d["solver"]["dt"] = dt
    d["solver"].update(solver)
    return d


def test_batched_trajectories_equal_single_runs():
    """Three members (different u0, F_g, x_c, dt): every recorded observable is bitwise the single
    run's on the CPU."""
    scenes = [scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2)), scene_from_dict(_scene(-0.1, -0.001, 6.0, 0.1)),
              scene_from_dict(_scene(0.3, 0.02, -40.0, 0.15))]
    batched = run_batch(scenes, "cpu")
    for sc, b in zip(scenes, batched):
        single = run(sc, "cpu")
        for name in single._FIELDS:
            assert np.array_equal(getattr(single, name), getattr(b, name), equal_nan=True), name
    assert not np.array_equal(batched[0].center_of_mass, batched[1].center_of_mass)


def test_members_that_differ_in_flow_or_position_share_one_built_particle():
    """Members whose particle differs only in its centre (and whose force is the same) share one
    built model, the others get their own; each member still equals its single run bitwise."""
    decl = [_scene(0.05, -0.01, 30.0), _scene(-0.1, -0.01, 6.0), _scene(0.05, -0.001, 30.0),
            _scene(0.05, -0.01, -20.0)]
    decl[3]["particle"]["shear_modulus"] *= 2.0
    scenes = [scene_from_dict(d) for d in decl]
    batch = BatchedBeadSimulation(scenes, "cpu")
    models = [m.particle for m in batch.members]
    assert models[0] is models[1]
    assert models[2] is not models[0] and models[3] is not models[0] and models[3] is not models[2]
    # without the surface force term (the preflight's build) the members differing in F_g share too
    free = build_shared_particles(scenes, "cpu", with_external_force=False)
    assert free[0] is free[1] is free[2] and free[3] is not free[0]
    for sc, b in zip(scenes, run_batch(scenes, "cpu")):
        assert np.array_equal(run(sc, "cpu").center_of_mass, b.center_of_mass)


def test_diverging_member_stops_alone(tmp_path):
    """A member with a time step far above its explicit limit (stability check off) blows up; it
    ends with SimulationDiverged and its last good state on disk, the others equal their single
    runs; a member refused by its preflight gets its SceneError and is left out."""
    good = scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2))
    bad = scene_from_dict(_scene(0.05, -0.01, 20.0, 40.0, stability_check="off"))
    refused = scene_from_dict(_scene(0.05, -0.01, 10.0, 40.0, stability_check="refuse"))
    dirs = [tmp_path / n for n in ("good", "bad", "refused")]
    res = run_batch([good, bad, refused], "cpu", out_dirs=dirs)
    assert isinstance(res[1], SimulationDiverged), res[1]
    assert (dirs[1] / "last_good_state.h5").is_file()
    assert isinstance(res[2], SceneError) and "solver.dt" in str(res[2])
    single = run(good, "cpu")
    assert np.array_equal(single.center_of_mass, res[0].center_of_mass)


def test_stepping_ahead_changes_nothing(tmp_path):
    """Queuing the steps to the next event before the host reads the current one (``ahead``, the
    default) gives bitwise the trajectories, the divergence step and cause, and the last good state
    of reading each event before stepping on; the diverging member's record stops at the same step
    although steps past it were queued."""
    good = scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2))
    bad = scene_from_dict(_scene(0.05, -0.01, 20.0, 40.0, stability_check="off"))
    out = {}
    for ahead in (True, False, 1, 3):
        dirs = [tmp_path / f"{ahead}" / n for n in ("good", "bad")]
        out[ahead] = (run_batch([good, bad], "cpu", out_dirs=dirs, ahead=ahead), dirs)
    off, dirs_off = out[False]
    for ahead in (True, 1, 3):
        on, dirs_on = out[ahead]
        for name in on[0]._FIELDS:
            assert np.array_equal(getattr(on[0], name), getattr(off[0], name), equal_nan=True), (ahead, name)
        assert isinstance(on[1], SimulationDiverged) and isinstance(off[1], SimulationDiverged)
        assert (on[1].step, on[1].cause) == (off[1].step, off[1].cause)
        with h5py.File(dirs_on[1] / "last_good_state.h5") as a, h5py.File(dirs_off[1] / "last_good_state.h5") as b:
            names = []
            a.visit(lambda n: names.append(n) if isinstance(a[n], h5py.Dataset) else None)
            assert names
            for n in names:
                assert np.array_equal(a[n][()], b[n][()]), (ahead, n)


def test_frame_holds_its_step_while_the_state_runs_ahead():
    """After ``advance(k)`` and ``queue_frame(m)`` the members still read step k (positions, time,
    observables) though the live state is at k + m; a later ``advance(m)`` takes no step twice: the
    frame then equals a batch advanced k + m steps at once."""
    scenes = [scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2)), scene_from_dict(_scene(-0.1, -0.001, 6.0, 0.1))]
    a, b = BatchedBeadSimulation(scenes, "cpu", frames=2), BatchedBeadSimulation(scenes, "cpu")
    a.advance(6)
    x6, t6 = a.host_positions().copy(), [m.time for m in a.members]
    a.queue_frame(10)
    assert a.step == 6 and a.a.step == 16
    assert np.array_equal(a.host_positions(), x6) and [m.time for m in a.members] == t6
    assert np.array_equal(a.members[1].positions(), x6[1])
    a.advance(10)
    b.advance(16)
    assert a.step == b.step == 16
    assert np.array_equal(a.host_positions(), b.host_positions())
    assert [m.time for m in a.members] == [m.time for m in b.members]
    assert not np.array_equal(a.host_positions(), x6)


def test_frames_captured_ahead_hold_their_steps():
    """Frames queued ahead (``queue_frame``) hold the positions of their own steps while the members
    still read theirs, ``advance`` takes them without stepping again, each equal to a batch
    advanced to that step at once; a frame the live state has passed cannot be made, and a batch
    whose frames are all in use refuses another."""
    scenes = [scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2)), scene_from_dict(_scene(-0.1, -0.001, 6.0, 0.1))]
    a, ref = BatchedBeadSimulation(scenes, "cpu", frames=3), BatchedBeadSimulation(scenes, "cpu")
    a.advance(6)
    x6 = a.host_positions().copy()
    a.queue_frame(10)
    a.queue_frame(4)
    assert a.queued_steps == [16, 20] and a.a.step == 20 and a.free_frames == 0
    with pytest.raises(RuntimeError, match="frames are in use"):
        a.queue_frame(1)
    assert a.step == 6 and np.array_equal(a.host_positions(), x6)
    for n, step in ((10, 16), (4, 20)):
        a.advance(n)
        ref.advance(step - ref.step)
        assert a.step == step and a.a.step == 20
        assert np.array_equal(a.host_positions(), ref.host_positions())
        assert [m.time for m in a.members] == [m.time for m in ref.members]
        assert a.host_watch() == ref.host_watch()
    b = BatchedBeadSimulation(scenes, "cpu", frames=3)
    b.queue_frame(10)
    b.queue_frame(10)
    b.advance(20)  # the frame at 10 is dropped, the one at 20 read
    ref.advance(0)
    assert b.step == 20 and b.queued_steps == [] and np.array_equal(b.host_positions(), ref.host_positions())
    b.queue_frame(5)
    with pytest.raises(ValueError, match="no frame at step 22"):
        b.advance(2)
    with pytest.raises(ValueError, match="frames must be an int >= 1"):
        BatchedBeadSimulation(scenes, "cpu", frames=0)


@pytest.mark.gpu
def test_cuda_frame_and_ahead():
    """On cuda:0: the frame holds its step while queued steps run (its host copy is of step k, not
    of the live state), and stepping ahead gives each member's recorded trajectory to round-off
    (the pair sums' atomics add in another order from run to run)."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    scenes = [scene_from_dict(_scene(0.05, -0.01, 30.0, 0.2)), scene_from_dict(_scene(-0.1, -0.001, 6.0, 0.1))]
    a, b = BatchedBeadSimulation(scenes, "cuda:0", frames=2), BatchedBeadSimulation(scenes, "cuda:0")
    a.advance(6)
    a.queue_frame(40)
    b.advance(6)
    assert a.step == 6 and a.a.step == 46
    np.testing.assert_allclose(a.host_positions(), b.host_positions(), rtol=0, atol=1e-12)
    a.advance(40)
    b.advance(40)
    np.testing.assert_allclose(a.host_positions(), b.host_positions(), rtol=0, atol=1e-12)
    c = BatchedBeadSimulation(scenes, "cuda:0", frames=3)
    c.queue_frame(6)
    c.queue_frame(40)
    assert c.step == 0 and c.queued_steps == [6, 46]
    d = BatchedBeadSimulation(scenes, "cuda:0")
    d.advance(6)
    c.advance(6)  # the frame captured ahead at 6, read while the device took the steps to 46
    np.testing.assert_allclose(c.host_positions(), d.host_positions(), rtol=0, atol=1e-12)
    c.advance(40)
    np.testing.assert_allclose(c.host_positions(), b.host_positions(), rtol=0, atol=1e-12)
    on, off = run_batch(scenes, "cuda:0", ahead=True), run_batch(scenes, "cuda:0", ahead=False)
    for x, y in zip(on, off):
        np.testing.assert_allclose(x.center_of_mass, y.center_of_mass, rtol=0, atol=1e-11)
        assert np.array_equal(x.step, y.step)


def _campaign(tmp_path, name="batched"):
    text = f'''[campaign]
name = "{name}"
measure = "validation.analysis.vm:measure_run"
base = "{BASE}"
output = "{tmp_path / name}"
[profile.cpu]
"particle.n_vertices" = 42
"run.steps" = 1600
"output.every" = 10
[sweep]
mode = "product"
"flow.u0" = [0.05, -0.2]
"external_force.F_g" = [-0.01, 0.02]
x_over_d = [0.3, 0.6]
'''
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_grouping_and_batch_option(tmp_path):
    specs = load_campaign(_campaign(tmp_path)).expand("cpu")
    keys = {batch_key(s) for s in specs}
    assert len(keys) == 1 and None not in keys  # differ only in u0, F_g, x_c: one group
    tasks = plan_tasks(specs, 3)
    assert sorted(len(t) for t in tasks) == [2, 3, 3]  # 8 members in 3 nearly equal batches
    assert plan_tasks(specs, 1) == specs
    assert batch_size("auto", "cpu") == 1 and batch_size("auto", "cuda:0") > 1 and batch_size(5, "cpu") == 5
    with pytest.raises(ValueError, match="batch"):
        batch_size(0, "cpu")
    other = copy.deepcopy(specs[0])
    other.scene["solver"]["integrator"] = "euler"
    assert batch_key(other) != batch_key(specs[0])


def _table(out):
    rows = load_table(out)
    drop = {"wall_seconds", "sim_seconds", "batch_size", "device"}
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def test_batched_campaign_equals_single_and_resumes(tmp_path):
    """The same campaign with batch = off and batch = 8 gives the same table (bitwise values); a
    batched rerun after one member's result is deleted runs that member only."""
    path = _campaign(tmp_path)
    single = run_campaign(path, device="cpu", executor="local", batch="off", progress=False,
                          output=tmp_path / "single")
    batched = run_campaign(path, device="cpu", executor="local", batch=8, progress=False,
                           output=tmp_path / "batch")
    assert single.n_failed == 0 and batched.n_failed == 0
    assert _table(tmp_path / "single") == _table(tmp_path / "batch")
    rows = load_table(tmp_path / "batch")
    assert {r["batch_size"] for r in rows} == {8}
    victim = next((tmp_path / "batch" / "runs").iterdir())
    (victim / "result.json").unlink()
    again = run_campaign(path, device="cpu", executor="local", batch=8, progress=False, output=tmp_path / "batch")
    assert again.n_done == 1 and again.n_skipped == 7
    assert _table(tmp_path / "batch") == _table(tmp_path / "single")
    hist = json.loads((tmp_path / "batch" / "history.json").read_text())
    assert hist[-1]["stepping_seconds"] > 0 and hist[-1]["batch"] == 8


def test_trajectories_report_reads_the_runs_of_the_given_output(tmp_path):
    """A campaign run with --out elsewhere than its file's output: the trajectories report finds
    the runs' run.h5 there (it once looked under the file's default output), and the trajectory it
    draws starts at the run's x_c / d."""
    text = f'''[campaign]
name = "traj"
measure = "validation.analysis.vm:measure_equilibrium"
report = "validation.analysis.reports:trajectories_report"
base = "{BASE}"
output = "{tmp_path / 'default_never_used'}"
[profile.cpu]
"particle.n_vertices" = 42
"run.steps" = 600
"output.every" = 10
[sweep]
x_over_d = [0.5]
"flow.u0" = [0.05]
'''
    path = tmp_path / "traj.toml"
    path.write_text(text)
    res = run_campaign(path, device="cpu", executor="local", progress=False, output=tmp_path / "elsewhere")
    assert res.report_error == "" and res.n_failed == 0
    assert (tmp_path / "elsewhere" / "trajectories.png").is_file()
    assert not (tmp_path / "default_never_used").exists()


def test_remeasure_rebuilds_the_records_from_the_run_files(tmp_path, capsys):
    """``--remeasure`` steps nothing: each finished run's measurement is made again from its run.h5,
    so a record measured by older code (here: without the trajectory fit, and with a spoiled vm)
    gets exactly what a fresh measurement gives; a run whose run.h5 is gone keeps its record."""
    path = _campaign(tmp_path, "remeasure")
    res = run_campaign(path, device="cpu", executor="local", progress=False, report=False, batch="off")
    assert res.n_done == 8
    specs = load_campaign(path).expand("cpu")
    fresh = {s.run_id: json.loads((s.run_dir / "result.json").read_text()) for s in specs}
    assert all("x_fit_c2" in r["result"] for r in fresh.values())
    for s in specs:
        rec = fresh[s.run_id]
        old = {k: v for k, v in rec["result"].items() if not k.startswith("x_fit")} | {"vm": 123.0}
        (s.run_dir / "result.json").write_text(json.dumps(rec | {"result": old}))
    (specs[0].run_dir / "run.h5").unlink()
    assert main([str(path), "--device", "cpu", "--remeasure", "--no-progress"]) == 0
    assert "re-measured 7 of 8 finished run(s)" in capsys.readouterr().out
    for s in specs:
        got = json.loads((s.run_dir / "result.json").read_text())["result"]
        if s is specs[0]:
            assert got["vm"] == 123.0 and "x_fit_c2" not in got
        else:
            assert got == fresh[s.run_id]["result"]


def test_overhead_counts_only_the_workers_that_had_a_task():
    """A campaign of one batch keeps one worker of a pool of two busy: its rest is the running time
    minus the stepping (43.4 s - 35.3 s = 8.1 s), not twice the running time minus the stepping
    (the idle worker once counted as 43 s of overhead). Several tasks fill the pool up to its size."""
    assert busy_workers("processes", 2, 1) == 1
    assert busy_workers("processes", 2, 5) == 2
    assert busy_workers("local", 8, 5) == 1
    assert overhead_seconds(43.4, 35.3, busy_workers("processes", 2, 1)) == pytest.approx(8.1)
    assert overhead_seconds(10.0, 25.0, 2) == 0.0  # stepping shares that overlap never go negative


def test_batched_preflight_equals_each_members_own_checks():
    """The preflight of a batch's distinct scenes, batched (one product per iteration for all):
    each member's smallest mobility eigenvalue and explicit step limit are bitwise its single
    check's on the CPU (members at other positions and with another modulus); a member whose dt
    is above its limit is refused with its own SceneError, the others pass."""
    decl = [_scene(0.05, -0.01, 30.0, 0.2), _scene(0.05, -0.01, -40.0, 0.2), _scene(0.05, -0.01, 10.0, 0.2),
            _scene(0.05, -0.01, 20.0, 40.0, stability_check="refuse")]
    decl[2]["particle"]["shear_modulus"] *= 3.0
    scenes = [scene_from_dict(d) for d in decl]
    lam, limits = batched_preflight_values(scenes, "cpu")
    assert sorted(limits) == [0, 1, 2, 3]
    for k, sc in enumerate(scenes):
        p = build_particles(sc, "cpu", with_external_force=False)[0]
        x = initial_positions(sc, p)
        assert lam[k] == smallest_mobility_eigenvalue(build_mobility(sc), x)
        assert limits[k] == explicit_step_limit(build_mobility(sc), p, x)
    assert limits[2] != limits[0] and lam[1] != lam[0]
    for sc in scenes:
        _PREFLIGHT.pop(preflight_key(sc), None)
    refused = preflight_many(scenes, "cpu")
    assert list(refused) == [3] and "solver.dt" in str(refused[3])
    assert all(preflight_key(sc) in _PREFLIGHT for sc in scenes)
