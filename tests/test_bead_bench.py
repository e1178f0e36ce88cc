"""The benchmark runs (smoke test with tiny step counts) and its table has one row per case."""
from bead_model.bench import QUICK_CASES, BenchCase, format_table, run_bead_benchmark


def test_benchmark_smoke(device):
    cases = [BenchCase("ring", 16, "two", "heun", 4), BenchCase("capsule", 162, "none", "euler", 2)]
    rows = run_bead_benchmark(device, cases, warmup=2)
    assert len(rows) == len(cases) * (2 if device.startswith("cuda") else 1)
    for r in rows:
        assert r["us_per_step"] > 0 and r["steps_per_s"] > 0
    table = format_table(rows).splitlines()
    assert len(table) == 2 + len(rows) and table[2].startswith("| ring | 16 | two | heun |")
    assert {(c.particle, c.walls, c.integrator) for c in QUICK_CASES} == {
        (p, w, i) for p in ["ring", "capsule"] for w in ["none", "two"] for i in ["euler", "heun"]}
