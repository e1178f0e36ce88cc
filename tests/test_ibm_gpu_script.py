"""Smoke run of scripts/gpu_ibm_check.py at CI size on the CPU: every check of its tables (graph
vs plain launches, capsule at rest, Taylor D vs 25/12 Ca, Hasimoto radius, lattice drift) passes."""
import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_gpu_ibm_check_quick_on_cpu(capsys):
    spec = importlib.util.spec_from_file_location("gpu_ibm_check", os.path.join(ROOT, "scripts", "gpu_ibm_check.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    status = mod.main(["--quick", "--device", "cpu", "--no-pytest", "--no-wall"])
    out = capsys.readouterr().out
    assert "FAIL" not in out and out.count("PASS") >= 10, out
    assert status == 0
