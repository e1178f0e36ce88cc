"""Outputs that open together and tell the truth: the LBM membrane's VTK is wrapped into the periodic
box of the fluid's .vti (run.h5 keeps the unwrapped trajectory), a campaign run's run.h5 stores the
scene that ran (its real output directory, a description that names its own values), the H5MD
author comes from the environment, and every dataset of run.h5 carries a unit."""
import json
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from validation.io import H5MDWriter, wrap_into_box
from validation.io.h5md import AUTHOR_ENV, default_author
from validation.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
BEAD_BASE = ROOT / "scenes" / "fig5b_capsule_walls_antiparallel.toml"


# --------------------------------------------------------------------------------------------------
def test_wrap_into_box_shifts_the_whole_particle_by_box_lengths():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3)) + [3.0, 165.0, -40.0]  # centroid far outside y and z
    lower, edges = [-8.0, 0.0, 0.0], [16.0, 28.0, 28.0]
    out = wrap_into_box(pts, lower, edges, ["none", "periodic", "periodic"])
    c = out.mean(axis=0)
    assert 0.0 <= c[1] < 28.0 and 0.0 <= c[2] < 28.0
    shift = pts - out
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0], shift.shape), atol=1e-12)  # one rigid shift: the mesh stays connected
    np.testing.assert_allclose(shift[0] / [1.0, 28.0, 28.0], np.round(shift[0] / [1.0, 28.0, 28.0]), atol=1e-12)
    assert shift[0, 0] == 0.0  # x not periodic (walls): unchanged
    # x periodic (no walls) wraps too; a particle inside is left alone; the input is not modified
    out_x = wrap_into_box(pts + [20.0, 0, 0], lower, edges, [True, True, True])
    assert -8.0 <= out_x.mean(axis=0)[0] < 8.0
    inside = rng.random((10, 3)) * 5 + 1
    np.testing.assert_array_equal(wrap_into_box(inside, lower, edges, [True] * 3), inside)
    assert pts.mean(axis=0)[1] > 160


def _moving_lbm_capsule():
    """A tiny LBM capsule in linear shear, off-centre at x = 4 (moves along +y at ~gammadot x =
    0.04), starting just below the periodic face y = 16: it crosses the face within the run."""
    return scene_from_dict({
        "meta": {"name": "wrap"}, "domain": {"walls": "two", "d": 8, "length_y": 16, "length_z": 16},
        "flow": {"kind": "shear", "gammadot": 0.01},
        "particle": {"kind": "capsule", "n_vertices": 42, "edge_length": 1.0, "shear_modulus": 0.05,
                     "bending": 0.01, "volume_modulus": 0.2, "center": [4.0, 15.2, 8.0]},
        "solver": {"kind": "lbm", "tau": 1.0, "delta": "4pt", "precision": "float64", "init": "equilibrium"},
        "run": {"steps": 60}, "output": {"every": 30, "fields_every": 30, "formats": ["hdf5", "vtk"]},
        "device": "cpu"})


def test_lbm_membrane_vtp_is_wrapped_into_the_fluid_box_and_hdf5_keeps_it_unwrapped(tmp_path):
    import pyvista as pv

    from validation.runner import run_scene
    scene = _moving_lbm_capsule()
    res = run_scene(scene, out_dir=tmp_path, progress=False)
    with h5py.File(res.h5) as f:
        pos = f["particles/particle/position/value"][:]
        steps = f["particles/particle/position/step"][:].tolist()
    assert steps == [0, 30, 60]
    y_last = pos[-1].mean(axis=0)[1]
    assert y_last > 16.0, y_last  # unwrapped in HDF5: beyond the periodic face
    fluid = pv.read(tmp_path / "vtk" / "fluid_00000060.vti")
    lo, hi = np.array(fluid.bounds).reshape(3, 2).T  # node centres 0.5 .. 15.5 (y, z)
    mesh = pv.read(tmp_path / "vtk" / "particle_00000060.vtp")
    c = np.asarray(mesh.points).mean(axis=0)
    assert np.all(c >= lo - 0.5) and np.all(c <= hi + 0.5), (c, lo, hi)  # inside the box of cells
    assert 0.0 <= c[1] < 16.0
    # the same mesh, shifted by one box length along y only (connected, same shape)
    shift = pos[-1] - np.asarray(mesh.points)
    np.testing.assert_allclose(shift, np.tile([0.0, 16.0, 0.0], (len(shift), 1)), atol=1e-9)
    assert mesh.n_cells == 80


def test_bead_model_vtk_positions_are_unwrapped():
    from validation.runner import vtk_positions
    from validation.sims import assemble
    d = tomllib.loads(BEAD_BASE.read_text())
    d["particle"]["n_vertices"] = 42
    d["particle"]["center"] = [30.0, 500.0, -300.0]
    sim = assemble(scene_from_dict(d), "cpu")
    np.testing.assert_array_equal(vtk_positions(sim), sim.positions())


# --------------------------------------------------------------------------------------------------
def _bead_campaign_scene(u0, steps=60):
    d = tomllib.loads(BEAD_BASE.read_text())
    assert "u0 = +0.5" in d["meta"]["description"]  # the base's description names the base's u0
    d["particle"]["n_vertices"] = 42
    d["flow"]["u0"] = u0
    d["run"]["steps"], d["output"]["every"] = steps, 20
    d["solver"]["dt"] = 0.2
    return d


def _stored_scene(path):
    with h5py.File(path) as f:
        par = f["parameters"]
        return json.loads(par["scene"][()]), {k: par[k][()] for k in par}


def test_campaign_run_h5_stores_the_scene_that_ran(tmp_path):
    from validation.vm import run_campaign_scene
    run_dir = tmp_path / "runs" / "u0=0.05-0123abcd"
    traj, sc, _ = run_campaign_scene(_bead_campaign_scene(0.05), run_dir, "cpu", overrides={"flow.u0": 0.05})
    scene, par = _stored_scene(run_dir / "run.h5")
    assert scene["output"]["directory"] == str(run_dir.absolute())
    assert scene["flow"]["u0"] == 0.05 and scene["run"]["steps"] == 60
    desc = scene["meta"]["description"]
    assert "u0 = 0.05" in desc and "u0 = 0.5" not in desc and "+0.5" not in desc
    assert run_dir.name in desc and "d = 60" in desc
    assert json.loads(par["overrides"]) == {"flow.u0": 0.05}
    base = json.loads(par["base_description"])
    assert "u0 = +0.5" in base["text"] and "base scene" in base["note"]
    assert json.loads(par["campaign_run"]) == run_dir.name
    assert traj.scene["output"]["directory"] == str(run_dir.absolute())
    assert sc.meta.description == desc


def test_campaign_batch_runs_store_each_members_scene(tmp_path):
    from validation.vm import run_campaign_batch
    dirs = [tmp_path / "runs" / "a", tmp_path / "runs" / "b"]
    out = run_campaign_batch([_bead_campaign_scene(0.05), _bead_campaign_scene(-0.2)], dirs, "cpu")
    assert not any(isinstance(r[0], BaseException) for r in out)
    for d, u0 in zip(dirs, (0.05, -0.2)):
        scene, _ = _stored_scene(d / "run.h5")
        assert scene["output"]["directory"] == str(d.absolute())
        assert scene["flow"]["u0"] == u0 and f"u0 = {u0:g}" in scene["meta"]["description"]


def test_campaign_runs_through_the_campaign_store_their_own_directory(tmp_path):
    """Through run_campaign (the executor's call): every run's run.h5 names its own run directory
    and its own u0, not the base scene's output.directory and description."""
    from validation.campaigns import run_campaign
    text = f'''[campaign]
name = "truth"
measure = "validation.vm:measure_run"
base = "{BEAD_BASE}"
output = "{tmp_path / 'truth'}"
[profile.cpu]
"particle.n_vertices" = 42
"run.steps" = 200
"output.every" = 10
[sweep]
"flow.u0" = [0.05, -0.2]
'''
    path = tmp_path / "truth.toml"
    path.write_text(text)
    run_campaign(path, device="cpu", executor="local", batch="off", progress=False, output=tmp_path / "truth")
    runs = sorted((tmp_path / "truth" / "runs").iterdir())
    assert len(runs) == 2
    seen = set()
    for d in runs:
        scene, _ = _stored_scene(d / "run.h5")
        assert Path(scene["output"]["directory"]) == d.absolute()
        u0 = scene["flow"]["u0"]
        seen.add(u0)
        assert f"u0 = {u0:g}" in scene["meta"]["description"] and "+0.5" not in scene["meta"]["description"]
    assert seen == {0.05, -0.2}


def test_run_scene_stores_the_real_output_directory_and_steps(tmp_path):
    from validation.runner import run_scene
    d = _bead_campaign_scene(0.05)
    d["output"]["formats"] = ["hdf5"]
    res = run_scene(scene_from_dict(d), out_dir=tmp_path / "elsewhere", steps=40, progress=False)
    scene, _ = _stored_scene(res.h5)
    assert scene["output"]["directory"] == str((tmp_path / "elsewhere").absolute())
    assert scene["run"]["steps"] == 40


# --------------------------------------------------------------------------------------------------
def test_author_comes_from_the_environment_else_the_login_name(tmp_path, monkeypatch):
    import getpass

    monkeypatch.setenv(AUTHOR_ENV, "Ada Lovelace")
    with H5MDWriter(tmp_path / "a.h5") as w:
        pass
    with h5py.File(tmp_path / "a.h5") as f:
        assert f["h5md/author"].attrs["name"] == "Ada Lovelace"
    monkeypatch.delenv(AUTHOR_ENV)
    monkeypatch.setattr(getpass, "getuser", lambda: "alogin")
    assert default_author() == "alogin"
    with H5MDWriter(tmp_path / "b.h5") as w:
        pass
    with h5py.File(tmp_path / "b.h5") as f:
        assert f["h5md/author"].attrs["name"] == "alogin"
    monkeypatch.setattr(getpass, "getuser", lambda: (_ for _ in ()).throw(OSError("no user")))
    assert default_author() == "unknown"
    with H5MDWriter(tmp_path / "c.h5", author="Explicit Name") as w:
        pass
    with h5py.File(tmp_path / "c.h5") as f:
        assert f["h5md/author"].attrs["name"] == "Explicit Name"
    assert w.path.name == "c.h5"


def _datasets_without_unit(path):
    missing = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            unit = obj.attrs.get("unit")
            if isinstance(unit, bytes):
                unit = unit.decode()
            if not unit:
                missing.append(name)

    with h5py.File(path) as f:
        f.visititems(visit)
        n = []
        f.visititems(lambda name, obj: n.append(name) if isinstance(obj, h5py.Dataset) else None)
    return missing, n


@pytest.mark.parametrize("solver", ["bead", "lbm"])
def test_every_dataset_of_run_h5_has_a_unit(tmp_path, solver):
    from validation.runner import run_scene
    if solver == "lbm":
        scene = _moving_lbm_capsule()
    else:
        d = _bead_campaign_scene(0.05, steps=40)
        d["output"]["formats"] = ["hdf5"]
        scene = scene_from_dict(d)
    res = run_scene(scene, out_dir=tmp_path, progress=False, steps=30)
    missing, names = _datasets_without_unit(res.h5)
    assert not missing, missing
    assert "particles/particle/box/edges" in names and "particles/particle/position/step" in names
    with h5py.File(res.h5) as f:
        assert f["observables/taylor_deformation/value"].attrs["unit"] == "1"
        assert f["observables/volume_ratio/value"].attrs["unit"] == "1"
        assert f["particles/particle/position/step"].attrs["unit"] == "1"
        assert f["particles/particle/box/edges"].attrs["unit"] == ("dx" if solver == "lbm" else "L")
        assert f["observables/inclination_angle/value"].attrs["unit"] == "rad"
        if solver == "lbm":
            assert "observables/fluid/rho/value" in f


def test_campaign_run_h5_every_dataset_has_a_unit(tmp_path):
    from validation.vm import run_campaign_scene
    run_campaign_scene(_bead_campaign_scene(0.05), tmp_path / "r", "cpu", overrides={"flow.u0": 0.05})
    missing, names = _datasets_without_unit(tmp_path / "r" / "run.h5")
    assert not missing, missing
    assert "parameters/overrides" in names
