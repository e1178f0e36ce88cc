"""The time caps of the device scripts (scripts/timed_step.sh, sourced by gpu_checks.sh, gpu_perf.sh
and peers/run_peers.sh): a device call has a hard limit, so every step must get at most what is left
before the caller's deadline, be cut off there, and leave its log and exit status behind."""
import os
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HELPER = os.path.join(ROOT, "scripts", "timed_step.sh")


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


@pytest.mark.parametrize("script", ["gpu_checks.sh", "gpu_perf.sh", os.path.join("peers", "run_peers.sh")])
def test_device_scripts_source_the_helper(script):
    path = os.path.join(ROOT, "scripts", script)
    text = open(path).read()
    assert "timed_step.sh" in text and subprocess.run(["bash", "-n", path]).returncode == 0


def test_gpu_checks_runs_its_step_loop_without_a_gpu(tmp_path):
    """An unknown step is reported and timed; the loop's budget comes from the helper."""
    env = dict(os.environ, GPU_CHECKS="nosuchstep", GPU_SECONDS="60", OUT=str(tmp_path))
    r = subprocess.run(["bash", os.path.join("scripts", "gpu_checks.sh")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=60)
    assert "unknown step nosuchstep" in r.stdout
    assert "== nosuchstep took 0 s, " in (tmp_path / "steps.txt").read_text()
