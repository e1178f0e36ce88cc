"""The fluid benchmark runs end to end and its bookkeeping is consistent (smoke test of the tool)."""
import os

import pytest

from lbib import bench


def test_benchmark_rows_and_table(tmp_path):
    """Rows report 2 * 19 * sizeof(float) bytes per cell and step (152 B in float32, 304 B in
    float64), MLUPS = cells * steps / seconds / 1e6, bandwidth = MLUPS * bytes, and the fraction of
    the measured copy bandwidth; main() writes the markdown table to the requested file."""
    rows = bench.run_fluid_benchmark("cpu", sizes=(8,), precisions=("float32", "float64"), steps=4)
    assert [r["bytes_per_cell"] for r in rows] == [152, 304]
    for r in rows:
        assert r["cells"] == 512 and r["steps"] == 4 and r["seconds"] > 0
        assert r["mlups"] == pytest.approx(r["cells"] * r["steps"] / r["seconds"] / 1e6)
        assert r["bandwidth_GBs"] == pytest.approx(r["mlups"] * 1e6 * r["bytes_per_cell"] / 1e9)
        assert r["roofline_fraction"] == pytest.approx(r["bandwidth_GBs"] / r["copy_bandwidth_GBs"])
        assert r["copy_bandwidth_GBs"] > 0.1  # any real machine copies faster than 100 MB/s
    table = bench.format_table(rows)
    assert table.count("\n") == 4 and "| 8^3 | float64 |" in table
    out = tmp_path / "fluid.md"
    assert bench.main(["--device", "cpu", "--sizes", "8", "--precisions", "float32", "--steps", "2", "--out", str(out)]) == 0
    text = out.read_text()
    assert "Copy bandwidth" in text and "| 8^3 | float32 |" in text
    assert os.path.getsize(out) > 200


def test_float16_row_and_default_precisions():
    """Precision "float16" (float16 storage, float32 arithmetic) is a row of its own with the
    roofline at 2 x 19 x 2 = 76 B per cell and step, and the default precisions (what
    ``lbib bench fluid`` runs) include it."""
    assert "float16" in bench.DEFAULT_PRECISIONS
    (row,) = bench.run_fluid_benchmark("cpu", sizes=(8,), precisions=("float16",), steps=2, copy_bandwidth=1e9)
    assert row["precision"] == "float16" and row["bytes_per_cell"] == 76
    assert row["bandwidth_GBs"] == pytest.approx(row["mlups"] * 1e6 * 76 / 1e9)
    assert "| 8^3 | float16 |" in bench.format_table([row])


def test_coupled_rows_and_profile_include_the_overlapped_step():
    """The coupled benchmark and the kernel profile time the overlapped fused step beside the serial
    one; its profile lists the region and bulk launches of the fluid kernel, the bulk in the CPU's
    early-exit form (CPU smoke run)."""
    from lbib import bench

    rows = bench.run_coupled_benchmark("cpu", shape=(24, 20, 22), n_vertices=42, modes=("surface",), steps=2,
                                       repeats=1)
    cases = [r["case"] for r in rows]
    assert "coupled, surface force, fused, overlapped" in cases and "coupled, surface force, fused" in cases
    assert all(r["us_per_step"] > 0 for r in rows)
    prof = bench.profile_coupled_kernels("cpu", modes=("surface",), fused_options=(True,), calls=2, repeats=1,
                                         shape=(24, 20, 22), n_vertices=42)
    over = [r["kernel"] for r in prof if r["case"] == "surface, fused, overlapped"]
    assert over[2] == "stream_collide_ibm_box_region" and over[-1] == "stream_collide_ibm_box_bulk_early_exit"
    assert "stream_collide_ibm_box" in [r["kernel"] for r in prof if r["case"] == "surface, fused"]


def test_the_coupled_variants_time_both_bounding_box_reductions(monkeypatch):
    """On a CUDA device the coupled rows include the overlapped step with each explicit
    ``bbox_reduce`` besides the default "auto" (rows with the boxes reduced per vertex and per
    block), next to the region rows; their case names say so; with a base "block", the other one. On the CPU (smoke run, a block is one thread) the default rows only, and a base
    configuration with ``bbox_reduce="block"`` reaches the solver (its rows' case names)."""
    from lbib.launch import LaunchConfig

    class Cuda:  # what _variants reads of a device
        is_cuda = True
        sm_count = 132

    cpu = [bench._variant_label(v) for v in bench._variants("cpu", (True, False), (False, True))]
    assert cpu == ["fused", "fused, overlapped", "reference"]
    monkeypatch.setattr(bench.wp, "get_device", lambda device: Cuda())
    cuda = [bench._variant_label(v) for v in bench._variants("cuda:0", (True, False), (False, True))]
    assert cuda == ["fused", "fused, overlapped", "fused, overlapped, region blocks of 256",
                    "fused, overlapped, region grid of 132 blocks", "fused, overlapped, bbox atomics per vertex",
                    "fused, overlapped, bbox reduced per block", "reference"]
    block = bench._variants("cuda:0", (True,), (True,), base=LaunchConfig(bbox_reduce="block"))
    assert [v.bbox_reduce for v in block] == ["block", "block", "block", "atomic"]
    monkeypatch.undo()
    rows = bench.run_coupled_benchmark("cpu", shape=(24, 20, 22), n_vertices=42, modes=("surface",), steps=2,
                                       repeats=1, fused_options=(True,), overlap_options=(False,),
                                       launch=LaunchConfig(bbox_reduce="block"))
    coupled = [r["case"] for r in rows if r["ratio"] is not None]
    assert coupled == ["coupled, surface force, fused, bbox reduced per block"]


def test_particle_cases_quick_rows_and_cli(tmp_path):
    """The ``--quick`` particle cases (a 162-vertex red blood cell, two 42-vertex capsules in one
    group, 24x20x22) give fluid rows and coupled rows with finite ratios above 1 (the coupled step
    does the fluid step and more), each row with its particle count and vertex total; the full
    cases hold 1 x 2562 and 10 x 642 vertices in the comparison lattice; the CLI prints their table."""
    import math

    from lbib import bench_cases

    full = [bench_cases.get_case(n) for n in ("rbc2562", "capsules10x642")]
    assert [(c.shape, c.count, c.total_vertices) for c in full] == [((120, 100, 100), 1, 2562),
                                                                    ((120, 100, 100), 10, 6420)]
    cases = [bench_cases.quick_case(c) for c in full]
    rows = bench.run_coupled_benchmark("cpu", particles=cases, modes=("surface", "interior"), fused_options=(True,),
                                       overlap_options=(False,), steps=8, repeats=3)
    assert [r["case"] for r in rows if r["ratio"] is None] == ["fluid", "fluid + dense force field"]
    coupled = {r["case"]: r for r in rows if r["ratio"] is not None}
    expect = {"1 RBC x 162": (1, 162), "2 capsules x 42": (2, 84)}
    for title, (count, vertices) in expect.items():
        for mode in ("surface", "interior"):
            r = coupled.pop(f"coupled, {title}, {mode} force, fused")
            assert (r["particles"], r["vertices"], r["label"]) == (count, vertices, "24x20x22")
            assert math.isfinite(r["ratio"]) and r["ratio"] > 1.0
    assert not coupled
    out = tmp_path / "cases.md"
    assert bench.main(["--device", "cpu", "--sizes", "8", "--precisions", "float32", "--steps", "2", "--quick",
                       "--particles", "rbc2562", "capsules10x642", "--out", str(out)]) == 0
    text = out.read_text()
    assert "`capsules10x642`: 2 capsules x 42 vertices (84 in all) in 24x20x22" in text
    assert "| coupled, 1 RBC x 162, interior force, reference | 24x20x22 |" in text


def test_particle_cases_refuse_bad_input():
    """An unknown case is refused naming the key; a cell that does not fit the lattice is refused
    before any step; --particles with --no-coupled is a usage error."""
    from lbib import bench_cases

    with pytest.raises(ValueError, match="particles must be among"):
        bench_cases.get_case("rbc9999")
    tight = bench_cases.ParticleCase("tight", (12, 8, 8), "rbc", 162, 1)
    with pytest.raises(ValueError, match="particles='tight'"):
        bench_cases.build_case(tight, None, "cpu")
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--particles", "rbc2562", "--no-coupled"])


def test_full_particle_cases_geometry():
    """The full cases as built: the cell's mesh has mean edge 1 lattice spacing (R = 11.31) and no
    edge beyond the 4-point kernel's reach; the two, five and ten capsules' centres are at least 2 R + 4 apart,
    every vertex at least 4 nodes from the walls, and the IBM keeps one box per capsule (the
    solver's default 3 R + 4: no max_extent passed)."""
    import numpy as np

    from bead_model.particles.mesh_check import edge_lengths
    from lbib import bench_cases
    from lbib.ibm.delta import max_membrane_edge

    x, tri, radius = bench_cases.rbc_reference(2562)
    length = edge_lengths(x, tri)[1]
    assert np.mean(length) == pytest.approx(1.0, rel=1e-12) and radius == pytest.approx(11.312, abs=1e-3)
    assert length.max() < max_membrane_edge("peskin")
    for name, count in (("capsules2x642", 2), ("capsules5x642", 5), ("capsules10x642", 10)):
        group, pos = bench_cases.build_case(bench_cases.get_case(name), None, "cpu")
        assert len(group.members) == count
        centers = pos.reshape(count, 642, 3).mean(axis=1)
        r = group.members[0].radius
        gaps = np.linalg.norm(centers[:, None] - centers[None], axis=-1)[np.triu_indices(count, 1)]
        assert gaps.min() >= 2 * r + 4 - 1e-9
        assert np.abs(pos[:, 0]).max() <= 60 - 4  # walls at x = +-60
