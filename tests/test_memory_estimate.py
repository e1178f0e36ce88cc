"""The memory estimate of a scene (validation.running.memory) against what a run really allocates, and the
refusals built on it: ``lbib run`` refuses a scene larger than the free memory (exit 2, the numbers,
the biggest items, what to change) unless ``--try-anyway``; ``lbib check`` prints the estimate and
runs every limit ``lbib run`` runs before stepping (the int32-stride limit included); a run that
runs out of memory all the same leaves no partial output.

Reality is measured by wrapping Warp's CPU allocator: every allocation is counted (live bytes)
and reported to tracemalloc, which also traces numpy's buffers, so tracemalloc's peak is the peak
of Warp arrays and numpy arrays together."""
import copy
import ctypes
import gc
import json
import tracemalloc

import numpy as np
import pytest
import warp as wp

import validation.running.runner as runner
import validation.running.sims.bead as sims_bead
from validation.cli import main
from validation.running.memory import MOMENTS, human
from validation.running.solvers import estimate_memory
from validation.running.scene import scene_from_dict
from validation.running.solvers import assemble

_TRACK = ctypes.pythonapi.PyTraceMalloc_Track
_TRACK.argtypes = [ctypes.c_uint, ctypes.c_size_t, ctypes.c_size_t]
_UNTRACK = ctypes.pythonapi.PyTraceMalloc_Untrack
_UNTRACK.argtypes = [ctypes.c_uint, ctypes.c_size_t]
_DOMAIN = 0x5741  # tracemalloc domain of the Warp allocations


class CountingAllocator:
    """Warp's CPU allocator, counting the live bytes and reporting each block to tracemalloc;
    ``fail_after`` (an int) makes the allocation after that many more raise Warp's error."""

    def __init__(self, inner):
        self.inner = inner
        self.deallocate_requires_context_guard = inner.deallocate_requires_context_guard
        self.memory_kind = inner.memory_kind
        self.live = 0
        self.fail_after = None

    def allocate(self, size):
        if self.fail_after is not None:
            if self.fail_after == 0:
                raise RuntimeError(f"Failed to allocate {size} bytes on device 'cpu'")  # Warp's words
            self.fail_after -= 1
        ptr = self.inner.allocate(size)
        self.live += size
        _TRACK(_DOMAIN, ptr, size)
        return ptr

    def deallocate(self, ptr, size):
        _UNTRACK(_DOMAIN, ptr)
        self.live -= size
        self.inner.deallocate(ptr, size)


@pytest.fixture
def counting(monkeypatch):
    wp.init()
    cpu = wp.get_device("cpu")
    alloc = CountingAllocator(cpu.default_allocator)
    monkeypatch.setattr(cpu, "default_allocator", alloc)
    return alloc


def lbm(precision="float32", capsule=False, force="surface", **output):
    data = {"meta": {"name": "mem"}, "device": "cpu",
            "domain": {"walls": "two", "d": 12 if not capsule else 16, "length_y": 40, "length_z": 40},
            "flow": {"kind": "poiseuille", "u0": 0.01}, "solver": {"kind": "lbm", "precision": precision},
            "run": {"steps": 4}, "output": {"every": 2, "fields_every": 2, **output}}
    if capsule:
        data["particle"] = {"kind": "capsule", "n_vertices": 162, "shear_modulus": 0.01, "bending": 0.005,
                            "volume_modulus": 0.2, "area_modulus": 0.1, "center": [0.0, 20.0, 20.0]}
        data["external_force"] = {"F_g": -1e-3, "apply": force}
    return data


def lbm_several() -> dict:
    """Two capsules in an LBM channel under the interior force: one IBM box each."""
    data = lbm("float32", capsule=True, force="interior")
    cap = data.pop("particle")
    return data | {"particles": [cap | {"center": [-6.0, 10.0, 20.0]}, cap | {"center": [6.0, 30.0, 20.0]}]}


def bead(kind):
    particle = {"kind": kind, "center": [10.0, 0.0, 0.0]} | ({"bead_radius": 0.25} if kind == "capsule" else {})
    return {"meta": {"name": "bead"}, "device": "cpu", "domain": {"walls": "two", "d": 60.0},
            "flow": {"kind": "poiseuille", "u0": 0.05}, "particle": particle, "external_force": {"F_g": -0.1},
            "solver": {"kind": "bead", "dt": 0.01, "integrator": "heun"}, "run": {"steps": 4},
            "output": {"every": 2}}


def several() -> dict:
    """Two capsules and a ring ([[particles]]) with a repulsion: each one's arrays, one state."""
    cap = {"kind": "capsule", "n_vertices": 162, "bead_radius": 0.25, "area_modulus": 0.1}
    data = {k: v for k, v in bead("capsule").items() if k != "particle"}
    return data | {"repulsion": {"strength": 0.1, "range": 0.6}, "particles": [
        cap | {"center": [-20.0, 0.0, 0.0]}, cap | {"center": [0.0, 0.0, 0.0]},
        {"kind": "ring", "bead_radius": 0.25, "center": [20.0, 0.0, 0.0]}]}


def held_estimate(est) -> int:
    """The estimate's device arrays held while stepping (allocated at assembly or the first step)."""
    return sum(i.nbytes for i in est.items if i.where == "device" and i.when in MOMENTS["stepping"])


def exercise(scene):
    """Assemble and step the way a run does: steps, a check with its last-good copy, field outputs
    at an even and an odd step (the two population buffers take turns)."""
    sim = assemble(scene, "cpu")
    sim.advance(2)
    sim.check()
    sim.mark_good()
    if scene.solver.kind == "lbm":
        sim.fields()
        sim.advance(1)
        sim.fields()
    return sim


# --------------------------------------------------------------------------------------------------
# 1. the estimate against the arrays a simulation holds
@pytest.mark.parametrize("data", [lbm("float64"), lbm("float16"), lbm("float32", capsule=True, force="interior"),
                                  lbm_several(), bead("ring"), bead("capsule"), several()],
                         ids=["lbm-float64", "lbm-float16", "lbm-capsule-interior", "lbm-several-interior", "bead-ring",
                              "bead-capsule", "bead-several"])
def test_estimate_equals_the_warp_arrays_a_simulation_holds(data, counting):
    scene = scene_from_dict(data)
    exercise(scene)  # once: kernels loaded, module-level caches filled
    gc.collect()
    before = counting.live
    sim = exercise(scene)
    held = counting.live - before
    want = held_estimate(estimate_memory(scene, "cpu"))
    assert held > 0 and abs(want - held) <= 0.01 * held + 8, (want, held)  # 8 B: a module-level cache
    del sim


def test_run_peak_is_the_estimated_peak(tmp_path, counting):
    """A whole ``lbib run`` (HDF5 and VTK fields every 2 steps, a checkpoint): tracemalloc's peak of
    Warp and numpy memory together is the estimate's peak within 3 % (the rest: Python objects)."""
    import pyvista  # noqa: F401 - loaded before the measurement, as a run that wrote VTK before

    for data in (lbm("float64", checkpoint_every=2), lbm("float32", capsule=True)):
        scene = scene_from_dict(data)
        runner.run_scene(scene, out_dir=tmp_path / "warm", progress=False)
        gc.collect()
        tracemalloc.start()
        try:
            start = tracemalloc.get_traced_memory()[0]
            runner.run_scene(scene, out_dir=tmp_path / "measured", progress=False)
            peak = tracemalloc.get_traced_memory()[1] - start
        finally:
            tracemalloc.stop()
        est = estimate_memory(scene, "cpu")
        assert abs(est.peak() - peak) <= 0.03 * peak, (human(est.peak()), human(peak))
        assert est.peak() == est.moment("VTK output")  # the VTK volume's copies come on top of everything


def test_bead_preflight_is_the_estimated_transient(counting):
    """The bead preflight (the Lanczos check of the mobility, on the CPU) is the bead model's peak:
    the estimate's item within 10 % of tracemalloc's peak of it (capsule N = 642: 3N x 80 basis)."""
    scene = scene_from_dict(bead("capsule"))
    sims_bead.preflight(scene)  # kernels loaded
    sims_bead._PREFLIGHT.clear()
    tracemalloc.start()
    try:
        start = tracemalloc.get_traced_memory()[0]
        sims_bead.preflight(scene)
        peak = tracemalloc.get_traced_memory()[1] - start
    finally:
        tracemalloc.stop()
    item = next(i for i in estimate_memory(scene, "cpu").items if i.name.startswith("preflight"))
    assert abs(item.nbytes - peak) <= 0.1 * peak, (item.nbytes, peak)


def test_estimate_scales_linearly_with_the_nodes():
    """Per node, float32 without a particle: populations 2 x 19 x 4, rho and u 16, the last good
    copy 76, VTK's copies (4 + 12) + 12: 272 B at the peak; doubling the nodes adds as much again."""
    def peak(length_y):
        data = lbm("float32")
        data["domain"].update(d=20, length_y=length_y, length_z=100)
        return estimate_memory(scene_from_dict(data), "cpu").peak()

    p1, p2, p4 = peak(100), peak(200), peak(400)
    assert p4 - p2 == 2 * (p2 - p1)
    assert p2 - p1 == 272 * 40 * 100 * 100


def test_cuda_estimate_splits_device_and_host():
    """On CUDA the populations are device memory, the field copies for the writers host memory."""
    est = estimate_memory(scene_from_dict(lbm("float32")), "cuda:0")
    n = 24 * 40 * 40
    needs = est.needs()
    assert set(needs) == {"device", "host"}
    # populations, rho and u, last good, watch buffer; the run loop's frame: the staged state
    assert needs["device"] == (152 + 16 + 76) * n + 2560 + 76 * n
    assert needs["host"] >= (16 + 28) * n  # fields copied to the host, VTK's copies


# --------------------------------------------------------------------------------------------------
# 2. lbib check and lbib run
def _write(tmp_path, data, name="s.toml"):
    lines = []

    def emit(prefix, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {json.dumps(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}" if prefix else k, v)

    emit("", data)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _small_memory(monkeypatch, nbytes):
    monkeypatch.setattr(runner, "available_memory", lambda device: {"memory": (nbytes, "MemAvailable (test)")})


def test_run_refuses_a_scene_larger_than_the_free_memory(tmp_path, capsys, monkeypatch):
    scene = _write(tmp_path, lbm("float64"))
    need = estimate_memory(scene_from_dict(lbm("float64")), "cpu").peak()
    _small_memory(monkeypatch, need // 2)
    out = tmp_path / "o"
    assert main(["run", str(scene), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"needs about {human(need)}" in err and f"{human(need // 2)} available (MemAvailable (test))" in err
    assert "LBM populations" in err and "fewer lattice nodes (24 x 40 x 40 = 38,400 now" in err
    assert 'solver.precision = "float32"' in err and "--try-anyway" in err
    assert not out.exists()  # refused before any output folder


def test_try_anyway_runs_it(tmp_path, capsys, monkeypatch):
    scene = _write(tmp_path, lbm("float32"))
    _small_memory(monkeypatch, 1)
    out = tmp_path / "o"
    assert main(["run", str(scene), "--out", str(out), "--no-progress", "--try-anyway"]) == 0
    assert (out / "run.h5").is_file() and (out / "vtk" / "series.pvd").is_file()


def test_check_prints_the_estimate(tmp_path, capsys):
    scene = _write(tmp_path, lbm("float32", capsule=True))
    assert main(["check", str(scene)]) == 0
    text = capsys.readouterr().out
    est = estimate_memory(scene_from_dict(lbm("float32", capsule=True)), "cpu")
    assert f"memory (estimated peak on cpu): {human(est.peak())} of " in text
    for name in ("LBM populations", "force field", "last good state (watchdog copy)", "VTK volume copies",
                 "IBM box", "particle mesh and terms"):
        assert f"  {name} " in text, name
    assert main(["check", "--json", str(scene)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["memory"]["needs"] == {"memory": est.peak()} and data["memory"]["fits"] is True
    assert {i["name"] for i in data["memory"]["items"]} >= {"LBM populations", "IBM box"}


def test_check_refuses_what_run_refuses_at_int32_strides(tmp_path, capsys, monkeypatch):
    """101 M float64 nodes fit a large memory but not Warp's int32 strides (at most 89,478,485):
    ``lbib check`` refuses it with the key named, as ``lbib run`` does before stepping."""
    data = lbm("float64")
    data["domain"].update(d=250, length_y=450, length_z=450)
    scene = _write(tmp_path, data)
    _small_memory(monkeypatch, 2**50)
    assert main(["check", str(scene)]) == 2
    err = capsys.readouterr().err
    assert "domain = [500, 450, 450]: nx*ny*nz = 101,250,000 lattice nodes" in err
    assert "int32 array strides (at most 89,478,485 nodes" in err
    assert main(["run", str(scene), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "int32 array strides" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["check", "run"])
def test_a_2000_cubed_lattice_is_refused_for_its_memory(tmp_path, capsys, command):
    """8e9 nodes: 1.1 TiB of float32 populations alone, refused for that (with this machine's real
    free memory) before the int32 strides are looked at."""
    data = lbm("float32")
    data["domain"].update(d=1000, length_y=2000, length_z=2000)
    scene = _write(tmp_path, data)
    out = tmp_path / "o"
    assert main([command, str(scene)] + (["--out", str(out)] if command == "run" else [])) == 2
    err = capsys.readouterr().err
    assert "needs about 1." in err and "TiB of memory on cpu" in err and "LBM populations 1.11 TiB" in err
    assert "fewer lattice nodes (2000 x 2000 x 2000 = 8,000,000,000 now" in err
    assert "int32" not in err and not out.exists()


# --------------------------------------------------------------------------------------------------
# 3. a run that runs out of memory all the same
@pytest.mark.parametrize("failure", ["numpy", "warp"])
def test_out_of_memory_mid_run_leaves_no_partial_output(tmp_path, capsys, monkeypatch, counting, failure):
    """The second field output fails to allocate (numpy's ArrayMemoryError in the VTK writer, or
    Warp's "Failed to allocate" at the next device allocation): exit 2, one message naming the
    failure and what to change; of the output folder only what was there before remains."""
    data = lbm("float32")
    data["run"]["steps"] = 6
    scene = _write(tmp_path, data)
    out = tmp_path / "o"
    (out / "vtk").mkdir(parents=True)
    (out / "notes.txt").write_text("kept\n")
    (out / "vtk" / "old.vti").write_text("kept\n")
    calls = []
    write_vti = runner.write_vti

    def failing_write_vti(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            if failure == "numpy":
                np.empty(1 << 62, dtype=np.uint8)  # numpy's own _ArrayMemoryError
            counting.fail_after = 0  # the next Warp allocation fails
        return write_vti(*args, **kwargs)

    monkeypatch.setattr(runner, "write_vti", failing_write_vti)
    assert main(["run", str(scene), "--out", str(out), "--no-progress", "--try-anyway"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "ran out of memory (" in err and ("Unable to allocate" in err or "Failed to allocate" in err)
    assert f"the partial outputs of this run were removed from {out}" in err and "To fit: fewer lattice nodes" in err
    assert calls and sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == \
        ["notes.txt", "vtk", "vtk/old.vti"]


def test_out_of_memory_in_a_new_folder_leaves_no_folder(tmp_path, capsys, monkeypatch, counting):
    scene = _write(tmp_path, lbm("float32"))
    out = tmp_path / "new"
    monkeypatch.setattr(runner, "write_vti", lambda *a, **k: np.empty(1 << 62, dtype=np.uint8))
    assert main(["run", str(scene), "--out", str(out), "--no-progress"]) == 2
    assert "ran out of memory" in capsys.readouterr().err and not out.exists()
