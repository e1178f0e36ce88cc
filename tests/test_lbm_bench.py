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
    one; its profile lists the region and bulk launches of the fluid kernel (CPU smoke run)."""
    from lbib import bench

    rows = bench.run_coupled_benchmark("cpu", shape=(24, 20, 22), n_vertices=42, modes=("surface",), steps=2,
                                       repeats=1)
    cases = [r["case"] for r in rows]
    assert "coupled, surface force, fused, overlapped" in cases and "coupled, surface force, fused" in cases
    assert all(r["us_per_step"] > 0 for r in rows)
    prof = bench.profile_coupled_kernels("cpu", modes=("surface",), fused_options=(True,), calls=2, repeats=1,
                                         shape=(24, 20, 22), n_vertices=42)
    over = [r["kernel"] for r in prof if r["case"] == "surface, fused, overlapped"]
    assert over[2] == "stream_collide_ibm_box_region" and over[-1] == "stream_collide_ibm_box_bulk"
    assert "stream_collide_ibm_box" in [r["kernel"] for r in prof if r["case"] == "surface, fused"]
