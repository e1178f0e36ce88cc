"""The peer benchmarks of benchmarks/ (benchmarks/README.md). benchmarks/run_peers.sh runs inside a
time budget (PEERS_SECONDS) through benchmarks/timed_step.sh: every step must get at most what is left
before the run's deadline, be cut off there, and leave its log and exit status behind. Each peer's
bench writes its table even where the peer is not installed (FAILED rows naming the import error)."""
import importlib.util
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = os.path.join(ROOT, "benchmarks")
HELPER = os.path.join(BENCHMARKS, "timed_step.sh")


def bash(script, tmp_path, **env):
    run_env = dict(os.environ, **{k: str(v) for k, v in env.items()})
    return subprocess.run(["bash", "-c", f'source "{HELPER}"\n' + script], cwd=tmp_path, env=run_env,
                          capture_output=True, text=True, timeout=60)


def test_capped_is_the_smaller_of_wish_and_time_left(tmp_path):
    r = bash('deadline=$((SECONDS + 100)); capped 30; capped 500; deadline=$((SECONDS - 5)); capped 30',
             tmp_path)
    first, second, third = (int(v) for v in r.stdout.split())
    assert first == 30 and 98 <= second <= 100 and third <= -5


def test_timed_step_logs_and_returns_the_exit_status(tmp_path):
    r = bash('deadline=$((SECONDS + 100)); timed_step probe 20 log.txt bash -c "echo out; echo err >&2; exit 3"; '
             'echo "rc=$?"', tmp_path)
    log = (tmp_path / "log.txt").read_text()
    assert r.stdout.strip().endswith("rc=3")
    assert "=== probe (limit 20 s)" in log and "out\nerr\n" in log and "--- probe: rc=3 in" in log


def test_timed_step_cuts_a_step_off_at_the_deadline(tmp_path):
    r = bash('deadline=$((SECONDS + 2)); timed_step slow 50 log.txt sleep 30; echo "rc=$?"', tmp_path,
             TIMED_MIN=0)
    assert "rc=124" in r.stdout and "(limit 2 s)" in r.stdout and "(TIMEOUT)" in r.stdout


def test_timed_step_skips_when_no_time_is_left(tmp_path):
    r = bash('deadline=$((SECONDS + 4)); timed_step late 50 log.txt touch ran; echo "rc=$?"', tmp_path)
    assert "late: SKIPPED" in r.stdout and "rc=0" in r.stdout and not (tmp_path / "ran").exists()


@pytest.mark.parametrize("script", ["run_peers.sh", "stage_peers.sh"])
def test_shell_scripts_parse(script):
    path = os.path.join(BENCHMARKS, script)
    assert subprocess.run(["bash", "-n", path]).returncode == 0
    assert script != "run_peers.sh" or "timed_step.sh" in open(path).read()


@pytest.mark.parametrize("bench,module", [("lbmpy_bench.py", "pystencils"), ("xlb_bench.py", "xlb")])
def test_bench_without_its_peer_writes_failed_rows(tmp_path, bench, module):
    """Where the peer is missing, the supervising process still writes the table: one FAILED row
    per planned case with the import error, and exit status 1."""
    if importlib.util.find_spec(module) is not None:
        pytest.skip(f"{module} is installed here")
    out = tmp_path / "peer.md"
    r = subprocess.run([sys.executable, os.path.join(BENCHMARKS, bench), "--device", "cpu", "--shapes", "8x8x8",
                        "--seconds", "60", "--out", str(out)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    text = out.read_text()
    assert r.returncode == 1 and "| 8^3 |" in text and "FAILED: import" in text and "ModuleNotFoundError" in text
