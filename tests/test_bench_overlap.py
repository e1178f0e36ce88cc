"""The overlap probe (lbib.bench_overlap): its figures of merit on step times with a known answer,
and a CPU smoke run of the command (every variant runs and is reported; bad arguments refused)."""
import pytest

from lbib import bench_overlap


def test_overlap_summary_on_known_times():
    """serial 30 us with a 10 us fluid step: a 20 us chain. k = 2: fluid 11 (1 us for the cut),
    overlap 16 -> 5 us exposed, 75 % hidden; k = 1: overlap = fluid + chain -> nothing hidden;
    k = 3: overlap = fluid -> all hidden."""
    rows = bench_overlap.overlap_summary(30.0, {1: 10.0, 2: 11.0, 3: 12.0}, {1: 30.0, 2: 16.0, 3: 12.0}, box=3.0)
    by_k = {r["k"]: r for r in rows}
    assert [r["k"] for r in rows] == [1, 2, 3]
    assert all(r["chain_us"] == 20.0 for r in rows)
    assert by_k[1]["hidden"] == pytest.approx(0.0) and by_k[1]["cost_us"] == 0.0
    assert by_k[2]["exposed_us"] == pytest.approx(5.0) and by_k[2]["hidden"] == pytest.approx(0.75)
    assert by_k[2]["cost_us"] == pytest.approx(1.0)
    assert by_k[3]["hidden"] == pytest.approx(1.0)
    # the design's step: overlap + box launch, against the serial step
    assert by_k[2]["projected_us"] == pytest.approx(19.0) and by_k[2]["gain_us"] == pytest.approx(11.0)
    assert by_k[1]["gain_us"] == pytest.approx(-3.0)
    # no chain to hide (serial no slower than the fluid step): no fraction
    assert bench_overlap.overlap_summary(10.0, {1: 10.0}, {1: 10.0})[0]["hidden"] is None


def test_probe_runs_on_the_cpu(tmp_path):
    out = tmp_path / "overlap.md"
    assert bench_overlap.main(["--device", "cpu", "--shape", "24x20x20", "--vertices", "42", "--chunks", "1", "2",
                               "--reps", "2", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| 24x20x20 | 1 |" in text and "| 24x20x20 | 2 |" in text and "timing noise" in text
    # the step's overhead split into K3's IBM mode and the particle kernels, and K3 beside the chain
    assert "K3 alone (IBM mode)" in text and "of K1, K2, K4" in text and "K3 beside the chain" in text
    assert "at high priority" in text and "twice the lattice" in text


@pytest.mark.parametrize("bad", [["--chunks", "0"], ["--reps", "1"], ["--shape", "23x20x20"], ["--shape", "2x2"]])
def test_probe_refuses_bad_arguments(tmp_path, bad):
    with pytest.raises(SystemExit) as exc:
        bench_overlap.main(["--device", "cpu", "--out", str(tmp_path / "x.md")] + bad)
    assert exc.value.code == 2


def test_probe_refuses_more_chunks_than_planes():
    with pytest.raises(ValueError, match="nz = 2"):
        bench_overlap.run_overlap_probe("cpu", (24, 20, 2), 42, chunks=(1, 3))


def test_lbib_bench_dispatches_every_registered_benchmark(tmp_path, capsys):
    """``lbib bench WHAT``: every name of the registry reaches its module's command line (``--help``
    exits 0 with that module's usage), and the overlap probe runs through it."""
    from validation import cli

    assert set(cli.BENCHES) == {"fluid", "bead", "bead-batch", "watchdog", "overlap"}
    for what, module in cli.BENCHES.items():
        with pytest.raises(SystemExit) as exc:
            cli.main(["bench", what, "--help"])
        usage = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("usage:"))
        assert exc.value.code == 0 and f"-m {module} " in usage, (what, usage)
    out = tmp_path / "o.md"
    assert cli.main(["bench", "overlap", "--device", "cpu", "--shape", "24x20x20", "--vertices", "42",
                     "--chunks", "1", "--reps", "2", "--out", str(out)]) == 0
    assert "| 24x20x20 | 1 |" in out.read_text()
