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

from validation.running.io import H5MDWriter, wrap_into_box
from validation.running.io.h5md import AUTHOR_ENV, default_author
from validation.running.scene import scene_from_dict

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

    from validation.running.runner import run_scene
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
    from validation.running.runner import vtk_positions
    from validation.running.solvers import assemble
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
    from validation.analysis.vm import run_campaign_scene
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
    from validation.analysis.vm import run_campaign_batch
    dirs = [tmp_path / "runs" / "a", tmp_path / "runs" / "b"]
    out = run_campaign_batch([_bead_campaign_scene(0.05), _bead_campaign_scene(-0.2)], dirs, "cpu")
    assert not any(isinstance(r[0], BaseException) for r in out)
    for d, u0 in zip(dirs, (0.05, -0.2)):
        scene, _ = _stored_scene(d / "run.h5")
        assert scene["output"]["directory"] == str(d.absolute())
        assert scene["flow"]["u0"] == u0 and f"u0 = {u0:g}" in scene["meta"]["description"]


@pytest.mark.parametrize("batch", ["off", 2])
def test_campaign_runs_through_the_campaign_store_their_own_directory(tmp_path, batch):
    """Through run_campaign (the executor's call, one run per task or a batch of two): every run's
    run.h5 names its own run directory, its own u0 and the overrides that made its scene, not the
    base scene's output.directory and description; the campaign table states every column's unit
    (the measure declares all its fields), in the CSV's units line and on every HDF5 dataset."""
    from validation.campaigns import load_table, load_units, run_campaign
    text = f'''[campaign]
name = "truth"
measure = "validation.analysis.vm:measure_run"
base = "{BEAD_BASE}"
output = "{tmp_path / 'truth'}"
[profile.cpu]
"particle.n_vertices" = 42
"run.steps" = 200
"output.every" = 2
[sweep]
"flow.u0" = [0.05, -0.2]
'''
    path = tmp_path / "truth.toml"
    path.write_text(text)
    out = tmp_path / "truth"
    run_campaign(path, device="cpu", executor="local", batch=batch, progress=False, output=out)
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 2
    seen = set()
    for d in runs:
        scene, par = _stored_scene(d / "run.h5")
        assert Path(scene["output"]["directory"]) == d.absolute()
        u0 = scene["flow"]["u0"]
        seen.add(u0)
        assert f"u0 = {u0:g}" in scene["meta"]["description"] and "+0.5" not in scene["meta"]["description"]
        assert json.loads(par["overrides"]) == {"particle.n_vertices": 42, "run.steps": 200, "output.every": 2,
                                                "flow.u0": u0}
    assert seen == {0.05, -0.2}
    if batch == 2:
        assert {r["batch_size"] for r in load_table(out)} == {2}
    # the table's units: the CSV's first line and the HDF5 datasets say the same, every one declared
    lines = (out / "campaign.csv").read_text().splitlines()
    assert lines[0].startswith("# units: ")
    columns = lines[1].split(",")
    units = dict(zip(columns, lines[0][len("# units: "):].split(",")))
    assert len(units) == len(columns) and load_units(out) == units
    assert "unknown" not in units.values(), units
    assert (units["flow.u0"], units["vm"], units["vm_se"], units["x_mean"], units["x_mean_over_d"],
            units["theta_mean"], units["wall_seconds"], units["D_mean"], units["label"]) == (
        "L/T", "L/T", "L/T", "L", "1", "rad", "s", "1", "1")
    missing, names = _datasets_without_unit(out / "campaign.h5")
    assert not missing and "campaign" in names and "table/vm" in names
    with h5py.File(out / "campaign.h5") as f:
        assert "L = dx" in f["table"].attrs["unit_system"]


@pytest.mark.parametrize("runner", ["study", "separate"])
def test_the_other_campaign_measures_store_the_scene_that_ran(tmp_path, runner):
    """The accuracy study's and the separation designer's measures write run.h5 the same way: the
    run's own directory, a description of its own values, the campaign's overrides."""
    from validation.studies import accuracy as study
    from validation.studies.separate import measures as separate
    run_dir = tmp_path / "runs" / "u0=0.05-89abcdef"
    ov = {"flow.u0": 0.05, "particle.n_vertices": 42}
    if runner == "study":
        study._timed_run(_bead_campaign_scene(0.05), run_dir, "cpu", ov)
    else:
        separate._run_lean(_bead_campaign_scene(0.05), run_dir, "cpu", overrides=ov)
    scene, par = _stored_scene(run_dir / "run.h5")
    assert scene["output"]["directory"] == str(run_dir.absolute())
    assert scene["meta"]["description"].startswith(f"campaign run {run_dir.name}: bead model")
    assert "u0 = 0.05" in scene["meta"]["description"] and json.loads(par["overrides"]) == ov


def test_run_scene_stores_the_real_output_directory_and_steps(tmp_path):
    from validation.running.runner import run_scene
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
    """The dataset paths without a unit attribute, and every dataset path: each name a dataset has,
    so the step and time that elements of one clock share (hard links) are listed under each."""
    missing, n = [], []

    def walk(group, prefix):
        for key, obj in group.items():
            name = f"{prefix}{key}"
            if isinstance(obj, h5py.Group):
                walk(obj, name + "/")
                continue
            n.append(name)
            unit = obj.attrs.get("unit")
            if isinstance(unit, bytes):
                unit = unit.decode()
            if not unit:
                missing.append(name)

    with h5py.File(path) as f:
        walk(f, "")
    return missing, n


@pytest.mark.parametrize("solver", ["bead", "lbm"])
def test_every_dataset_of_run_h5_has_a_unit(tmp_path, solver):
    from validation.running.runner import run_scene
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
    from validation.analysis.vm import run_campaign_scene
    run_campaign_scene(_bead_campaign_scene(0.05), tmp_path / "r", "cpu", overrides={"flow.u0": 0.05})
    missing, names = _datasets_without_unit(tmp_path / "r" / "run.h5")
    assert not missing, missing
    assert "parameters/overrides" in names


# --------------------------------------------------------------------------------------------------
def test_every_scene_key_has_a_unit():
    """validation.running.units knows the unit of every key of the scene schema (ring and capsule alike), so
    a table can state the unit of whatever a campaign sweeps; a list index has its list's unit."""
    import typing

    from pydantic import BaseModel

    from validation.running import scene as schema
    from validation.running.units import SCENE_KEY_UNITS, UNKNOWN, scene_key_unit

    def models(annotation):
        found = [annotation] if isinstance(annotation, type) and issubclass(annotation, BaseModel) else []
        for arg in typing.get_args(annotation):
            found += models(arg)
        return found

    keys = set()

    def walk(model, prefix):
        for name, field in model.model_fields.items():
            subs = models(field.annotation)
            for sub in subs:
                walk(sub, f"{prefix}{name}.")
            if not subs:
                keys.add(prefix + name)

    walk(schema.Scene, "")
    assert {"particle.shear_modulus", "particle.spring_k", "solver.tau", "solver.eta"} <= keys  # both unions walked
    assert keys <= set(SCENE_KEY_UNITS), sorted(keys - set(SCENE_KEY_UNITS))
    assert scene_key_unit("particle.center.0") == "L" and scene_key_unit("flow.u0") == "L/T"
    assert scene_key_unit("domain.dd") == UNKNOWN


def _comparison_rows(specs):
    """Synthetic table rows of the comparison campaign: at the set x_over_d the measured x_mean / d
    is 0.01 larger; the heavy (F_g < 0) run's total drift -1e-6 (x - 0.5) has its stable zero at
    0.5, between the samples at 0.41 and 0.61; v_odd = 2e-7 x."""
    rows = []
    for s in specs:
        x, F = s.sweep["x_over_d"], float(s.scene["external_force"]["F_g"])
        xm = x + 0.01
        v = -1e-6 * (xm - 0.5) if F < 0 else -1e-6 * (xm - 0.5) - 4e-7 * xm
        rows.append({"run_id": s.run_id, "label": s.label, "variant": s.variant, "x_over_d": x,
                     "force_sign": s.sweep["force_sign"], "F_g": F, "status": "ok", "vm": v, "vm_se": 1e-9,
                     "x_mean_over_d": xm, "D_mean": 0.05, "Ca_local": -0.1 * xm, "vm_leading": 2e-7 * xm,
                     "wall_seconds": 1.0})
    return rows


def test_comparison_h5_stores_the_scene_of_its_run_the_overrides_and_units(tmp_path):
    """campaign_report on the main job's campaign (synthetic rows, no run): comparison.h5 stores
    the resolved scene of the run its analytic curves are drawn for (its real run directory under
    --out, a description generated from its values, the overrides that made it), the comparison's
    own directory, and a unit on every dataset; comparison.csv states the same units; the set and
    the measured positions are two columns; the printed table has a units row, a legend line and
    the samples that bracket the interpolated x_eq."""
    import io
    from types import SimpleNamespace

    from validation.campaigns import load_campaign
    from validation.analysis.reports import campaign_report
    camp = load_campaign(ROOT / "campaigns" / "comparison_quick.toml")
    out = tmp_path / "cmp"
    out.mkdir()
    specs = camp.expand("cpu", out)
    stream = io.StringIO()
    res = campaign_report(camp, SimpleNamespace(rows=_comparison_rows(specs), output_dir=out), "cpu", stream=stream)
    first = next(s for s in specs if s.scene["particle"]["kind"] == "capsule")
    with h5py.File(out / "comparison.h5") as f:
        par = {k: json.loads(f["parameters"][k][()]) for k in f["parameters"]}
        cols = {k: (f["comparison"][k][()], f["comparison"][k].attrs["unit"]) for k in f["comparison"]}
    missing, _ = _datasets_without_unit(out / "comparison.h5")
    assert not missing, missing
    scene = par["scene"]
    assert Path(scene["output"]["directory"]) == first.run_dir.absolute() and first.run_dir.parent == out / "runs"
    base = tomllib.loads((ROOT / "scenes" / "fig7_lbm_capsule_surface_force.toml").read_text())
    assert scene["meta"]["description"] != base["meta"]["description"]
    desc = scene["meta"]["description"]
    assert first.run_dir.name in desc and "d = 20" in desc and "u0 = 0.02" in desc and "F_g = -0.006" in desc
    assert "d = 60" not in desc and par["base_description"]["text"] == base["meta"]["description"]
    assert scene["domain"]["d"] == 20 and scene["particle"]["center"][0] == pytest.approx(0.2 * 20)
    assert par["overrides"] == first.overrides and par["overrides"]["x_over_d"] == 0.2
    assert par["overrides"]["domain.d"] == 20 and par["overrides"]["external_force.apply"] == "surface"
    assert par["output_directory"] == str(out.absolute())
    # two positions, two names: the set one (the sweep key) and the measured one
    np.testing.assert_allclose(cols["x_over_d"][0][:3], [0.2, 0.4, 0.6])
    np.testing.assert_allclose(cols["x_mean_over_d"][0][:3], [0.21, 0.41, 0.61])
    assert {k: u for k, (_, u) in cols.items() if k in ("x_over_d", "x_mean_over_d", "v_odd", "F", "variant",
                                                        "wall_seconds", "D_mean")} == {
        "x_over_d": "1", "x_mean_over_d": "1", "v_odd": "L/T", "F": "F", "variant": "1", "wall_seconds": "s",
        "D_mean": "1"}
    lines = (out / "comparison.csv").read_text().splitlines()
    units = dict(zip(lines[1].split(","), lines[0][len("# units: "):].split(",")))
    assert units == {k: u for k, (_, u) in cols.items()} and "unknown" not in units.values()
    np.testing.assert_allclose([p["v_odd"] for p in res["pairs"][:3]], [2e-7 * x for x in (0.21, 0.41, 0.61)])
    printed = stream.getvalue().splitlines()
    i = next(k for k, ln in enumerate(printed) if ln.startswith("variant"))
    assert printed[i].split() == ["variant", "x/d", "Ca", "D", "v_odd", "+-", "v_even", "leading", "odd/lead",
                                      "v_odd@x", "+-"]
    assert printed[i + 1].split() == ["[1]", "[1]", "[1]", "[L/T]", "[L/T]", "[L/T]", "[L/T]", "[1]", "[L/T]", "[L/T]"]
    legend = printed[i + 3 + 9 + 1]
    assert legend.startswith("x/d: measured mean x_c/d of the pair;") and "L/T: the scene's velocity unit" in legend
    eq = [ln for ln in printed if ln.startswith("stable position of the heavy particle (lbm_surface)")]
    assert len(eq) == 1 and eq[0].startswith("stable position of the heavy particle (lbm_surface): x_eq/d = 0.500, "
                                             "between the samples at 0.410 and 0.610 (linear interpolation; +- ")
    assert eq[0].endswith(" from the drifts' errors alone)")


def test_comparison_report_of_a_bare_scene_stores_its_own_directory(tmp_path):
    """comparison_report given a scene dict and no run: the stored scene's output directory is the
    comparison's own, its description generated from its values (the given one kept apart)."""
    import io

    from validation.analysis.reports import comparison_report
    camp_scene = tomllib.loads((ROOT / "scenes" / "fig7_lbm_capsule_surface_force.toml").read_text())
    rows = [{"variant": "a", "x_over_d": 0.4, "force_sign": sgn, "F_g": sgn * 1e-4, "status": "ok", "vm": -1e-7 * sgn,
             "vm_se": 1e-9, "x_mean_over_d": 0.4, "D_mean": 0.1, "Ca_local": -0.05, "wall_seconds": 1.0}
            for sgn in (-1, 1)]
    comparison_report(tmp_path, rows, ["x_over_d", "force_sign"], camp_scene, stream=io.StringIO())
    with h5py.File(tmp_path / "comparison.h5") as f:
        scene = json.loads(f["parameters/scene"][()])
        base = json.loads(f["parameters/base_description"][()])
    assert scene["output"]["directory"] == str(tmp_path.absolute())
    assert scene["meta"]["description"].startswith("the analytic curves' scene: lbm model; capsule N = 642")
    assert base["text"] == camp_scene["meta"]["description"]
