"""End to end: a scene runs through the CLI, writes readable outputs with the resolved scene and
its effects, builds exactly the declared effects, and a diverging run stops with the last good
state saved instead of writing NaN."""
import copy
import json
import pickle

import h5py
import numpy as np
import pytest
import pyvista as pv

from validation.running.sims import built_effects
from validation.running.solvers import assemble
from validation.cli import main
from validation.running.checkpoint import read_checkpoint
from validation.running.runner import SimulationDiverged, Trajectory, run_scene
from validation.running.scene import scene_from_dict

RING = {
    "meta": {"name": "ring_test"},
    "domain": {"walls": "none", "d": 60.0},
    "flow": {"kind": "poiseuille", "u0": 0.5},
    "particle": {"kind": "ring", "center": [30.0, 0.0, 0.0]},
    "external_force": {"F_g": -0.01},
    "solver": {"kind": "bead", "dt": 0.1, "integrator": "heun"},
    "run": {"steps": 60},
    "output": {"every": 20},
    "device": "cpu",
}


def test_cli_check_and_run_write_outputs(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(
        'device = "cpu"\n[meta]\nname = "cli"\n[domain]\nwalls = "two"\nd = 20.0\n'
        '[flow]\nkind = "shear"\ngammadot = 0.01\n[particle]\nkind = "ring"\ncenter = [5.0, 0.0, 0.0]\n'
        '[solver]\nkind = "bead"\ndt = 0.1\n[run]\nsteps = 40\n[output]\nevery = 20\n')
    assert main(["check", str(scene)]) == 0
    printed = capsys.readouterr().out
    assert "effects: solver:bead, walls:two, flow:shear, particle:ring, springs, bending:ring, mobility:blake" in printed
    assert main(["run", str(scene), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    with h5py.File(tmp_path / "o" / "run.h5") as f:
        pos = f["particles/particle/position"]
        assert list(pos["step"][:]) == [0, 20, 40]
        assert pos["value"].shape == (3, 16, 3)
        assert [e.decode() for e in f["parameters/effects"][:]][-1] == "mobility:blake"
        assert json.loads(f["parameters/scene"][()])["flow"]["gammadot"] == 0.01
        assert f["connectivity/particle_bonds"].shape == (16, 2)
    series = pv.get_reader(str(tmp_path / "o" / "vtk" / "series.pvd"))
    assert len(series.time_values) == 3
    assert (tmp_path / "o" / "trajectory.png").stat().st_size > 1000


def test_cli_refuses_bad_scene_before_running(tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text('[particle]\nkind = "ring"\n[solver]\nkind = "bead"\ndt = -1\n[run]\nsteps = 5\n')
    assert main(["run", str(scene), "--out", str(tmp_path / "o")]) == 2
    assert "solver.dt = -1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("data", [
    RING,
    {**RING, "domain": {"walls": "one", "d": 60.0}, "flow": {"kind": "none"}, "external_force": None},
])
def test_assembled_bead_solver_has_exactly_the_declared_effects(data):
    data = {k: v for k, v in data.items() if v is not None}
    scene = scene_from_dict(data)
    sim = assemble(scene, "cpu")
    assert built_effects(sim) == scene.effects()


def test_time_step_beyond_the_explicit_limit_is_refused_before_any_step():
    """dt above 2 / lambda_max(M K) of the particle at its initial shape: refused, naming solver.dt
    and the limit (the springs' k / (6 pi eta a) sets it here: k = 1e3, a = 0.5 -> ~0.01)."""
    from validation.running.scene import SceneError
    from validation.running.solvers import preflight
    data = copy.deepcopy(RING)
    data["particle"]["spring_k"] = 1e3
    data["solver"] = {"kind": "bead", "dt": 5.0, "integrator": "euler"}
    with pytest.raises(SceneError, match=r"solver.dt = 5.0: above the explicit stability limit"):
        preflight(scene_from_dict(data))
    data["solver"]["dt"] = 1e-3
    preflight(scene_from_dict(data))


def test_diverging_run_stops_with_last_good_state(tmp_path, capsys):
    data = copy.deepcopy(RING)
    data["particle"]["spring_k"] = 1e3  # explicit Euler far beyond its stability limit
    # the prediction would refuse this scene; "warn" runs it, so that the run-time check is seen
    data["solver"] = {"kind": "bead", "dt": 5.0, "integrator": "euler", "stability_check": "warn"}
    data["run"] = {"steps": 400, "check_every": 10}
    data["output"] = {"every": 10}
    scene = scene_from_dict(data)
    with pytest.raises(SimulationDiverged) as exc:
        run_scene(scene, out_dir=tmp_path, progress=False)
    err = exc.value
    assert 0 < err.step <= 400 and err.step % 10 == 0
    good = read_checkpoint(err.saved)  # the last good state is a restartable checkpoint
    assert np.all(np.isfinite(good.arrays["bead/positions"])) and good.step == err.step - 10
    assert "above the explicit stability limit" in capsys.readouterr().err
    with h5py.File(tmp_path / "run.h5") as f:  # the trajectory up to the last good output, no NaN
        v = f["particles/particle/position/value"][:]
        assert np.all(np.isfinite(v)) and f["particles/particle/position/step"][-1] < err.step


LBM_FLUID = {
    "meta": {"name": "lbm_fluid"},
    "domain": {"walls": "two", "d": 6, "length_y": 2, "length_z": 2},
    "flow": {"kind": "poiseuille", "u0": 0.02},
    "solver": {"kind": "lbm", "tau": 0.9, "collision": "trt", "precision": "float64", "init": "equilibrium"},
    "run": {"steps": 6000},
    "output": {"every": 2000, "fields_every": 2000},
    "device": "cpu",
}


def test_fluid_only_lbm_scene_keeps_the_exact_parabola_and_writes_fields(tmp_path):
    res = run_scene(scene_from_dict(LBM_FLUID), out_dir=tmp_path, progress=False)
    assert res.effects == ["solver:lbm", "fluid:trt", "walls:two", "flow:poiseuille", "drive:body_force"]
    with h5py.File(res.h5) as f:
        u = f["observables/fluid/u/value"]
        assert list(f["observables/fluid/u/step"][:]) == [0, 2000, 4000, 6000]
        x = -5.5 + np.arange(12)
        # TRT with Lambda = 3/16 and halfway bounce-back: the steady state is the parabola to round-off
        # (the equilibrium start lacks the non-equilibrium part; its transient decays ~ exp(-t nu/d^2))
        np.testing.assert_allclose(u[-1][:, 0, 0, 1], 0.02 * (1 - x**2 / 36), rtol=0, atol=1e-13)
        assert "particles" not in f
    g = pv.read(tmp_path / "vtk" / "fluid_00006000.vti")
    np.testing.assert_allclose(g.origin, (-5.5, 0.5, 0.5))
    assert not (tmp_path / "trajectory.png").exists()


@pytest.mark.parametrize("apply", ["surface", "interior"])
def test_assembled_lbm_solver_has_exactly_the_declared_effects(apply):
    data = {
        "domain": {"walls": "two", "d": 6, "length_y": 12, "length_z": 12},
        "flow": {"kind": "shear", "gammadot": 0.001},
        "particle": {"kind": "capsule", "n_vertices": 42, "edge_length": 1.0, "bending": None,
                     "center": [0.0, 6.0, 6.0]},
        "external_force": {"F_g": -1e-5, "apply": apply},
        "solver": {"kind": "lbm", "delta": "3pt"},
        "run": {"steps": 1},
    }
    scene = scene_from_dict(data)
    assert built_effects(assemble(scene, "cpu")) == scene.effects()


def test_indefinite_mobility_is_refused_before_any_step():
    """The paper's capsule (N = 642, b = 1) with bead radius a = 0.4: the Oseen matrix has a negative
    eigenvalue, so F.M.F < 0 for some force and the energy can grow; refused, naming the key."""
    from validation.running.scene import SceneError
    data = {**RING, "particle": {"kind": "capsule", "n_vertices": 642, "bead_radius": 0.4, "center": [30.0, 0.0, 0.0]}}
    with pytest.raises(SceneError, match=r"particle.bead_radius = 0.4: .*not positive definite"):
        assemble(scene_from_dict(data), "cpu")
    data["particle"]["bead_radius"] = 0.2
    assemble(scene_from_dict(data), "cpu")


def test_every_shipped_bead_scene_assembles():
    from pathlib import Path

    from validation.running.scene import load_scene
    scenes = [load_scene(p) for p in sorted(Path(__file__).parent.parent.joinpath("scenes").glob("*.toml"))]
    bead = [s for s in scenes if s.solver.kind == "bead"]
    assert len(bead) >= 6
    for s in bead:
        assert built_effects(assemble(s, "cpu")) == s.effects()


def test_lbm_capsule_scene_writes_membrane_and_fluid_on_one_time_axis(tmp_path):
    """The shipped quiescent-capsule scene (shortened): ParaView's collection lists the membrane
    (part 0) and the fluid (part 1) at the same times; the capsule at rest stays put."""
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from validation.running.scene import load_scene
    scene = load_scene(Path(__file__).parent.parent / "scenes" / "lbm_capsule_quiescent.toml")
    scene = scene.model_copy(update={"output": scene.output.model_copy(update={"every": 10, "fields_every": 10})})
    res = run_scene(scene, out_dir=tmp_path, steps=20, progress=False)
    ds = ET.parse(res.pvd).getroot().findall("./Collection/DataSet")
    parts = {(float(d.get("timestep")), d.get("part")) for d in ds}
    assert parts == {(t, p) for t in (0.0, 10.0, 20.0) for p in ("0", "1")}
    mesh = pv.read(tmp_path / "vtk" / "particle_00000020.vtp")
    fluid = pv.read(tmp_path / "vtk" / "fluid_00000020.vti")
    assert mesh.n_points == 162 and fluid.dimensions == (24, 24, 24)
    # the membrane sits inside the fluid box, at the scene's centre, and has not moved
    np.testing.assert_allclose(mesh.points.mean(axis=0), scene.particle.center, atol=1e-9)
    lo, hi = np.array(fluid.bounds).reshape(3, 2).T
    assert np.all(mesh.points.min(axis=0) > lo) and np.all(mesh.points.max(axis=0) < hi)


def test_run_returns_the_trajectory_that_the_hdf5_file_records(tmp_path):
    """One loop for every consumer: run() gives the observables in memory, FileOutput writes the
    same records. Physics: a capsule sedimenting in a quiescent unbounded fluid moves along the
    force at about the Stokes speed F/(6 pi eta R) and has no lateral drift (mirror symmetry)."""
    import math

    from validation.running.runner import FileOutput, run
    from validation.analysis.vm import summarize
    data = {"meta": {"name": "sed"}, "domain": {"walls": "none", "d": 60.0},
            "particle": {"kind": "capsule", "n_vertices": 42, "bead_radius": 0.2, "center": [5.0, 0.0, 0.0]},
            "external_force": {"F_g": -0.01}, "solver": {"kind": "bead", "dt": 0.5, "integrator": "heun"},
            "run": {"steps": 400}, "output": {"every": 10}, "device": "cpu"}
    scene = scene_from_dict(data)
    files = FileOutput(tmp_path, ["hdf5"], 10, None)
    traj = run(scene, operations=[files], out_dir=tmp_path)
    assert list(traj.step) == list(range(0, 401, 10))
    np.testing.assert_allclose(traj.time, 0.5 * traj.step)
    np.testing.assert_allclose(traj.x_over_d, traj.center_of_mass[:, 0] / 60.0)
    assert traj.t_dimensionless is None  # no imposed flow, no flow time scale
    with h5py.File(tmp_path / "run.h5") as f:
        np.testing.assert_array_equal(f["observables/center_of_mass/value"][:], traj.center_of_mass)
        np.testing.assert_array_equal(f["observables/volume_ratio/value"][:], traj.volume_ratio)
        assert f["particles/particle/box/edges"][:].tolist() == [0.0, 0.0, 0.0]
    out = summarize(traj, scene)
    stokes = -0.01 / (6 * math.pi * 1.0 * scene.particle.radius())
    assert 0.8 < out["vy"] / stokes < 1.2
    assert abs(out["vm"]) < 1e-3 * abs(out["vy"])
    assert abs(out["volume_drift"]) < 1e-2


def test_gpu_sized_scenes_are_flagged_before_they_run_on_the_cpu():
    """The paper's LBM comparison scene (1.2e6 nodes x 2e5 steps) is GPU-sized on a CPU; the quick
    bead scene is not; nothing is flagged on a GPU."""
    from pathlib import Path

    from validation.running.runner import gpu_sized_warning
    from validation.running.scene import load_scene
    root = Path(__file__).parent.parent / "scenes"
    big = load_scene(root / "fig7_lbm_capsule_surface_force.toml")
    msg = gpu_sized_warning(big, "cpu", big.run.steps)
    assert msg is not None and "GPU-sized" in msg and "2.4e+11 lattice updates" in msg
    assert gpu_sized_warning(big, "cuda:0", big.run.steps) is None
    quick = load_scene(root / "quick.toml")
    assert gpu_sized_warning(quick, "cpu", quick.run.steps) is None


def test_progress_prints_the_estimated_wall_time(capsys):
    import io

    from validation.running.runner import run
    stream = io.StringIO()
    scene = scene_from_dict({**RING, "run": {"steps": 400}})
    from validation.running.runner import Progress
    run(scene, operations=[Progress("ring", enabled=False, stream=stream)])
    text = stream.getvalue()
    assert "ms/step on cpu; estimated wall time" in text and "for 400 steps" in text


def test_unwritable_output_directory_is_a_clear_error_before_any_step(tmp_path, capsys):
    """An output directory that cannot be made (a file is in the way): exit 2 with the path named,
    before the first step (nothing else is written)."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    scene = tmp_path / "s.toml"
    scene.write_text('device = "cpu"\n[domain]\nwalls = "none"\n[particle]\nkind = "ring"\n'
                     '[solver]\nkind = "bead"\ndt = 0.1\n[run]\nsteps = 20\n')
    assert main(["run", str(scene), "--out", str(blocker / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "cannot write the outputs" in err and str(blocker) in err


def test_trajectory_append_grows_buffers_and_keeps_every_record():
    """Records appended one by one (past several buffer doublings) give exactly the arrays of the
    records, with their dtypes; an array replaced from outside is taken over; a pickled trajectory
    carries its arrays and not the growth buffers."""
    tr = Trajectory(scene={}, device="cpu", effects=[], units={})
    m = 70
    for s in range(m):
        tr.append(10 * s, 0.5 * s, {"center_of_mass": (np.array([s, -s, 2.0 * s]), "L"), "taylor_deformation": 0.01 * s,
                                    "volume_ratio": 1.0 + s})
    np.testing.assert_array_equal(tr.step, 10 * np.arange(m))
    assert tr.step.dtype == np.int64 and tr.time.dtype == np.float64 and tr.center_of_mass.shape == (m, 3)
    np.testing.assert_array_equal(tr.time, 0.5 * np.arange(m))
    np.testing.assert_array_equal(tr.center_of_mass[:, 1], -np.arange(m))
    np.testing.assert_array_equal(tr.taylor_deformation, 0.01 * np.arange(m))
    assert np.isnan(tr.inclination_angle).all() and len(tr.inclination_angle) == m  # absent: NaN
    tr.time = np.zeros(m)  # replaced from outside, then appended to
    tr.append(10 * m, 99.0, {"center_of_mass": np.ones(3)})
    assert len(tr.time) == m + 1 and tr.time[-1] == 99.0 and not tr.time[:m].any()
    back = pickle.loads(pickle.dumps(tr))
    assert "_bufs" not in back.__dict__
    np.testing.assert_array_equal(back.center_of_mass, tr.center_of_mass)
    np.testing.assert_array_equal(back.step, tr.step)
