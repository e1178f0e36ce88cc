"""Writers round-trip: what is read back (pyvista, meshio, h5py) is what was written, and an
interrupted write leaves no file under the final name."""
import json
import xml.etree.ElementTree as ET

import h5py
import meshio
import numpy as np
import pytest
import pyvista as pv

from validation.running.io import H5MDWriter, PVDCollection, atomic_path, write_membrane_vtp, write_ring_vtp, write_vti


def test_vti_roundtrip_origin_spacing_and_index_order(tmp_path):
    rng = np.random.default_rng(1)
    nx, ny, nz = 5, 4, 3
    rho = rng.random((nx, ny, nz))
    u = rng.random((nx, ny, nz, 3)).astype(np.float32)
    origin = (-2.5, 0.5, 0.5)
    path = write_vti(tmp_path / "f.vti", {"rho": rho, "u": u}, origin=origin, spacing=1.0)
    g = pv.read(path)
    assert g.dimensions == (nx, ny, nz)
    np.testing.assert_allclose(g.origin, origin)
    np.testing.assert_allclose(g.spacing, (1, 1, 1))
    # every node's value must sit at that node's paper-frame position
    pts = np.asarray(g.points)
    i, j, k = 3, 1, 2
    idx = np.where(np.all(np.isclose(pts, np.array(origin) + (i, j, k)), axis=1))[0]
    assert len(idx) == 1
    assert g.point_data["rho"][idx[0]] == pytest.approx(rho[i, j, k])
    np.testing.assert_array_equal(g.point_data["u"][idx[0]], u[i, j, k])
    assert g.point_data["u"].dtype == np.float32


def test_vti_rejects_mismatched_fields(tmp_path):
    with pytest.raises(ValueError, match="'b'"):
        write_vti(tmp_path / "x.vti", {"a": np.zeros((2, 2, 2)), "b": np.zeros((3, 2, 2))}, origin=(0, 0, 0))
    assert not (tmp_path / "x.vti").exists()


def test_membrane_vtp_roundtrip(tmp_path):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=1)
    f = np.random.default_rng(2).random((len(m.vertices), 3))
    path = write_membrane_vtp(tmp_path / "m.vtp", m.vertices * 3.0, m.faces, {"force": f})
    back = pv.read(path)
    np.testing.assert_allclose(back.points, m.vertices * 3.0)
    assert back.is_all_triangles
    np.testing.assert_array_equal(back.faces.reshape(-1, 4)[:, 1:], m.faces)
    np.testing.assert_allclose(back.point_data["force"], f)
    # the same surface through meshio (converted by pyvista to an unstructured grid file)
    ug = tmp_path / "m.vtu"
    back.cast_to_unstructured_grid().save(ug)
    mm = meshio.read(ug)
    np.testing.assert_array_equal(mm.cells_dict["triangle"], m.faces)


def test_ring_vtp_is_one_closed_polyline(tmp_path):
    n = 7
    t = 2 * np.pi * np.arange(n) / n
    x = np.stack([np.cos(t), np.sin(t), np.zeros(n)], axis=1)
    path = write_ring_vtp(tmp_path / "r.vtp", x, {"id": np.arange(n)})
    back = pv.read(path)
    assert back.n_lines == 1
    line = back.lines
    assert line[0] == n + 1 and line[1] == line[-1] == 0  # closed: returns to bead 0
    np.testing.assert_allclose(back.points, x)


def test_pvd_lists_frames_with_times(tmp_path):
    col = PVDCollection(tmp_path / "series.pvd")
    for s in range(3):
        p = write_ring_vtp(tmp_path / f"r_{s}.vtp", np.eye(3) * (s + 1))
        col.add(time=0.5 * s, file=p)
    root = ET.parse(tmp_path / "series.pvd").getroot()
    ds = root.findall("./Collection/DataSet")
    assert [float(d.get("timestep")) for d in ds] == [0.0, 0.5, 1.0]
    assert [d.get("file") for d in ds] == ["r_0.vtp", "r_1.vtp", "r_2.vtp"]
    # ParaView's reader: the time series opens
    reader = pv.get_reader(str(tmp_path / "series.pvd"))
    assert list(reader.time_values) == [0.0, 0.5, 1.0]


def test_h5md_layout_units_and_parameters(tmp_path):
    scene = {"meta": {"name": "x"}, "solver": {"kind": "bead"}}
    units = {"system": "bead", "length": "l", "time": "t", "velocity": "l/t", "force": "f"}
    w = H5MDWriter(tmp_path / "run.h5", scene=scene, effects=["solver:bead", "springs"], units=units)
    w.set_box("ring", edges=[np.nan, np.nan, np.nan], boundary=["none"] * 3)
    pos = [np.random.default_rng(s).random((4, 3)) for s in range(3)]
    for s in range(3):
        w.append_particles("ring", step=10 * s, time=0.1 * s, position=pos[s])
        w.append_observable("center_of_mass", 10 * s, 0.1 * s, pos[s].mean(0), unit="l")
    w.set_connectivity("ring_bonds", [[0, 1], [1, 2], [2, 3], [3, 0]], "ring")
    assert not (tmp_path / "run.h5").exists()  # under its temporary name until closed
    w.close()
    with h5py.File(tmp_path / "run.h5", "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        g = f["particles/ring/position"]
        np.testing.assert_array_equal(g["step"][:], [0, 10, 20])
        np.testing.assert_allclose(g["time"][:], [0.0, 0.1, 0.2])
        np.testing.assert_allclose(g["value"][:], np.stack(pos))
        assert g["value"].attrs["unit"] == "l" and g["time"].attrs["unit"] == "t"
        assert f["observables/center_of_mass/value"].shape == (3, 3)
        assert json.loads(f["parameters/scene"][()]) == scene
        assert [e.decode() for e in f["parameters/effects"][:]] == ["solver:bead", "springs"]
        assert f["parameters"].attrs["unit_system"] == "bead"
        assert f["connectivity/ring_bonds"].attrs["particles_group"] == "ring"
        assert list(f["particles/ring/box"].attrs["boundary"]) == ["none"] * 3


@pytest.mark.parametrize("buffer_bytes", [1 << 18, 40])
def test_h5md_elements_of_one_clock_share_one_step_and_time(tmp_path, monkeypatch, buffer_bytes):
    """Elements on one clock: their step and time are one pair of datasets (hard links), holding
    every step once, whether the blocks are written at the close or many times on the way (a
    40-byte buffer); an element that joins the clock late, and one on no clock, keep their own; a
    sample at another step than the clock's raises."""
    monkeypatch.setattr(H5MDWriter, "BUFFER_BYTES", buffer_bytes)
    w = H5MDWriter(tmp_path / "run.h5", units={"time": "t", "length": "l"})
    rng = np.random.default_rng(3)
    pos, e, late, own = [], [], [], []
    for s in range(11):
        pos.append(rng.random((4, 3)))
        e.append(float(s) ** 2)
        w.append_particles("p", 5 * s, 0.5 * s, pos[-1], clock="records")
        w.append_observable("e", 5 * s, 0.5 * s, e[-1], clock="records")
        if s >= 2:
            late.append(-float(s))
            w.append_observable("late", 5 * s, 0.5 * s, late[-1], clock="records")
        if s % 2 == 0:
            own.append(float(s))
            w.append_observable("own", 5 * s, 0.5 * s, own[-1])
    w.close()
    bad = H5MDWriter(tmp_path / "bad.h5")
    bad.append_observable("a", 0, 0.0, 1.0, clock="records")
    bad.append_observable("b", 0, 0.0, 1.0, clock="records")
    bad.append_observable("a", 10, 1.0, 1.0, clock="records")  # the clock's second sample: step 10
    with pytest.raises(ValueError, match="observables/b: sample 1 at step 20.*clock 'records' is at step 10"):
        bad.append_observable("b", 20, 2.0, 1.0, clock="records")
    bad.abort()
    with h5py.File(tmp_path / "run.h5", "r") as f:
        p, o = f["particles/p/position"], f["observables"]
        assert o["e/step"] == p["step"] and o["e/time"] == p["time"]  # the same dataset objects
        assert o["late/step"] != p["step"] and o["own/step"] != p["step"]
        np.testing.assert_array_equal(p["step"][:], 5 * np.arange(11))
        np.testing.assert_allclose(p["time"][:], 0.5 * np.arange(11))
        np.testing.assert_allclose(p["value"][:], np.stack(pos))
        np.testing.assert_array_equal(o["e/value"][:], e)
        np.testing.assert_array_equal(o["late/step"][:], 5 * np.arange(2, 11))
        np.testing.assert_array_equal(o["late/value"][:], late)
        np.testing.assert_array_equal(o["own/step"][:], 5 * np.arange(0, 11, 2))
        np.testing.assert_array_equal(o["own/value"][:], own)
        assert p["time"].attrs["unit"] == "t" and o["e/time"].attrs["unit"] == "t"


def test_h5md_interrupted_run_leaves_no_final_file(tmp_path):
    with pytest.raises(RuntimeError):
        with H5MDWriter(tmp_path / "run.h5") as w:
            w.append_observable("e", 0, 0.0, 1.0)
            raise RuntimeError("killed")
    assert not (tmp_path / "run.h5").exists()
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_interrupted_before_rename(tmp_path):
    target = tmp_path / "a.vti"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []
    # an existing complete file is never replaced by a partial one
    target.write_text("complete")
    with pytest.raises(OSError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise OSError("disk full")
    assert target.read_text() == "complete"
