"""A campaign that dies cleanly (docs/reliability.md, "Faults"):

- its parent SIGKILLed (only the parent, as ``kill -9 PID`` does): every worker and multiprocessing's
  resource_tracker is gone within seconds, none re-parented to PID 1 keeps running;
- Ctrl-C (SIGINT to the process group, as a terminal sends it, or to the parent alone): the queue
  stops at once, the running runs are stopped, one line on stderr says how to resume, exit code 130,
  no traceback, no queued run started after the signal, the finished runs are kept (a rerun skips
  them);
- a second campaign on an output folder in use is refused at once (exit code 2, one line naming the
  pid that holds it) and runs once the folder is free.

The measures are the fixtures of tests/campaign_fixtures.py (``CAMPAIGN_FIXTURE_SLEEP`` keeps the
workers busy; each start is logged in ``<output>/executions.log``). Process trees are read from
/proc (Linux); elsewhere the process tests are skipped.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from campaign_fixtures import PLUGINS, executions, write_campaign
from validation.campaigns import load_campaign, run_campaign

TESTS = Path(__file__).resolve().parent
SWEEP = '[sweep]\nx_over_d = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n'
PROC = Path("/proc/self/task")
needs_proc = pytest.mark.skipif(not PROC.is_dir(), reason="reads process trees from /proc (Linux)")


@pytest.fixture(autouse=True)
def _env(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("SOFTMIGRATION_PLUGINS", ",".join(PLUGINS))
    monkeypatch.delenv("CAMPAIGN_FIXTURE_SLEEP", raising=False)


def _cli(path, *extra):
    return [sys.executable, "-m", "validation", "campaign", str(path), "--device", "cpu", "--no-progress", *extra]


def _start_time(pid: int) -> str | None:
    """Field 22 of /proc/PID/stat (start time; tells a reused pid apart), None if gone or a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return None if fields[0] in ("Z", "X") else fields[19]


def _descendants(pid: int) -> dict[int, str]:
    """{pid: start time} of every live descendant of ``pid`` (children of all its threads)."""
    found, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for children in Path(f"/proc/{p}/task").glob("*/children"):
            try:
                kids = [int(c) for c in children.read_text().split()]
            except OSError:
                continue
            for c in kids:
                st = _start_time(c)
                if st is not None and c not in found:
                    found[c] = st
                    todo.append(c)
    return found


def _survivors(procs: dict[int, str]) -> dict[int, str]:
    return {p: st for p, st in procs.items() if _start_time(p) == st}


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:160]
    except OSError:
        return "?"


def _wait_for(cond, proc, log, timeout=90.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, f"campaign exited early ({proc.returncode}):\n{log.read_text()}"
        assert time.monotonic() < deadline, f"{what} not reached in {timeout} s:\n{log.read_text()}"
        time.sleep(0.02)


# --------------------------------------------------------------------------------------------------
# 1. the parent dies: its workers follow within seconds
@needs_proc
@pytest.mark.parametrize("executor", ["processes", "dask"])
def test_sigkill_of_the_parent_takes_every_worker_with_it(tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    path = write_campaign(tmp_path, SWEEP)
    out = tmp_path / "out"
    log = tmp_path / "child.log"
    env = dict(os.environ, CAMPAIGN_FIXTURE_SLEEP="60")  # no run finishes: the workers are busy
    with open(log, "w") as fh:
        proc = subprocess.Popen(_cli(path, "--executor", executor, "--workers", "2"), env=env, stdout=fh,
                                stderr=subprocess.STDOUT, start_new_session=True)
    tree = {}
    try:
        _wait_for(lambda: len(executions(out)) >= 2, proc, log, what="two runs started")
        tree = _descendants(proc.pid)
        assert len(tree) >= 2, {p: _cmdline(p) for p in tree}  # the two workers (and helpers)
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, as `kill -9 $!`: not its process group
        proc.wait()
        t0 = time.monotonic()
        while _survivors(tree) and time.monotonic() - t0 < 10.0:
            time.sleep(0.05)
        gone_after = time.monotonic() - t0
        left = _survivors(tree)
        print(f"\n{executor}: {len(tree)} descendant process(es) gone {gone_after:.2f} s after the parent's SIGKILL")
        assert not left, f"still running {gone_after:.1f} s after the parent died: " + \
            "; ".join(f"{p}: {_cmdline(p)}" for p in left)
    finally:
        for p in _survivors(tree):  # never leave orphans behind, whatever failed
            os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # what the killed workers had started is not under a final name: no result.json, half or whole
    assert not list(out.glob("runs/*/result.json"))
    resumed = run_campaign(path, device="cpu", executor="local", progress=False)
    assert (resumed.n_done, resumed.n_failed) == (6, 0)


# --------------------------------------------------------------------------------------------------
# 2. Ctrl-C: stop the queue and the running runs, one line, exit code 130
@needs_proc
@pytest.mark.parametrize("target", ["group", "parent"])
def test_ctrl_c_stops_at_once_with_one_line_and_exit_130(tmp_path, target):
    path = write_campaign(tmp_path, SWEEP)
    out = tmp_path / "out"
    log, err = tmp_path / "child.log", tmp_path / "child.err"
    env = dict(os.environ, CAMPAIGN_FIXTURE_SLEEP="3")
    with open(log, "w") as fo, open(err, "w") as fe:
        proc = subprocess.Popen(_cli(path, "--executor", "processes", "--workers", "2"), env=env, stdout=fo,
                                stderr=fe, start_new_session=True)
    tree = {}
    try:
        # the first run finished and both workers are busy with the next ones (the next start is ~3 s away)
        done = lambda: list(out.glob("runs/*/result.json"))  # noqa: E731
        _wait_for(lambda: done() and len(executions(out)) >= len(done()) + 2, proc, log,
                  what="a run finished and two running")
        tree = _descendants(proc.pid)
        started = executions(out)
        t0 = time.monotonic()
        if target == "group":
            os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        else:
            os.kill(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=30)
        took = time.monotonic() - t0
        t1 = time.monotonic()
        while _survivors(tree) and time.monotonic() - t1 < 5.0:
            time.sleep(0.05)
        workers_gone = time.monotonic() - t0
        left = _survivors(tree)
    finally:
        for p in _survivors(tree):
            os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = err.read_text()
    print(f"\nSIGINT to the {target}: exit {rc} after {took:.2f} s, workers gone after {workers_gone:.2f} s")
    assert rc == 130, stderr + log.read_text()
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    finished = {p.parent.name: p.read_bytes() for p in out.glob("runs/*/result.json")}
    n = len(finished)
    assert lines[0] == (f"interrupted: {n} run(s) finished, {6 - n} not run (the running ones were stopped); "
                        "run the same command again to resume"), lines[0]
    assert took < 10.0, took
    assert not left, [_cmdline(p) for p in left]
    assert executions(out) == started                                       # no queued run started
    assert 1 <= n < 6
    for data in finished.values():
        assert json.loads(data)["status"] == "ok"
    resumed = run_campaign(path, device="cpu", executor="local", progress=False)
    assert (resumed.n_skipped, resumed.n_done, resumed.n_failed) == (n, 6 - n, 0)
    log_after = executions(out)
    for name, data in finished.items():
        assert log_after.count(name) == 1                                   # never redone
        assert (out / "runs" / name / "result.json").read_bytes() == data
    assert set(log_after) == {s.run_dir.name for s in load_campaign(path).expand("cpu")}


# --------------------------------------------------------------------------------------------------
# 3. one campaign per output folder
def test_an_output_folder_in_use_is_refused_with_the_holders_pid(tmp_path):
    from validation.campaigns import OutputFolderInUse, output_folder_lock

    path = write_campaign(tmp_path, '[sweep]\nx_over_d = [0.25, 0.5]\n')
    out = tmp_path / "out"
    out.mkdir()
    with output_folder_lock(out):  # this test process holds the folder
        t0 = time.monotonic()
        p = subprocess.run(_cli(path, "--executor", "local"), capture_output=True, text=True, timeout=120)
        took = time.monotonic() - t0
        assert p.returncode == 2, p.stdout + p.stderr
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert lines[0].startswith(f"error: output folder {out} is in use by campaign pid {os.getpid()} (started "), lines[0]
        assert lines[0].endswith("): wait for it or use another --out"), lines[0]
        assert executions(out) == [] and not (out / "campaign.json").exists()  # refused before anything
        with pytest.raises(OutputFolderInUse, match=f"pid {os.getpid()}"):      # the Python API too
            run_campaign(path, device="cpu", executor="local", progress=False)
        print(f"\nrefused in {took:.2f} s (a whole interpreter start)")
    p = subprocess.run(_cli(path, "--executor", "local"), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert sorted(executions(out)) == sorted(s.run_dir.name for s in load_campaign(path).expand("cpu"))
    with output_folder_lock(out):  # released by the campaign that ran
        pass


def test_the_lock_is_released_when_a_campaign_fails_or_is_interrupted(tmp_path, monkeypatch):
    import validation.campaigns.run as run_module
    from validation.campaigns import output_folder_lock

    path = write_campaign(tmp_path, '[sweep]\nx_over_d = [0.25]\n', extra='report = "campaign_fixtures:report_failing"')
    assert run_campaign(path, device="cpu", executor="local", progress=False).report_error
    with output_folder_lock(tmp_path / "out"):
        pass

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(run_module, "_status", interrupt)  # Ctrl-C while the lock is held
    with pytest.raises(KeyboardInterrupt):
        run_campaign(path, device="cpu", executor="local", progress=False)
    with output_folder_lock(tmp_path / "out"):
        pass


@needs_proc
def test_the_portable_fallback_alone_ends_an_orphaned_worker(tmp_path):
    """Without prctl (sys.platform not linux), the polling thread ends a worker whose parent died
    within about PARENT_POLL = 0.5 s."""
    ready = tmp_path / "ready"
    worker = ("import os, sys, time; from validation.campaigns.executors import die_with_parent; "
              "sys.platform, linux = 'other', sys.platform; die_with_parent(os.getppid()); sys.platform = linux; "
              f"open({str(ready)!r}, 'w').write(str(os.getpid())); time.sleep(60)")
    middle = ("import subprocess, sys, time, os; "
              f"subprocess.Popen([sys.executable, '-c', {worker!r}]); "
              f"[time.sleep(0.02) for _ in range(3000) if not os.path.exists({str(ready)!r})]; os._exit(0)")
    subprocess.run([sys.executable, "-c", middle], timeout=120, check=True)
    t0 = time.monotonic()
    pid = int(ready.read_text())
    st = _start_time(pid)
    try:
        while _start_time(pid) == st and st is not None and time.monotonic() - t0 < 5.0:
            time.sleep(0.02)
        took = time.monotonic() - t0
        print(f"\norphaned worker gone {took:.2f} s after its parent exited (poll thread only)")
        assert _start_time(pid) != st or st is None, "the orphan outlived its parent by 5 s"
        assert took < 2.0
    finally:
        if st is not None and _start_time(pid) == st:
            os.kill(pid, signal.SIGKILL)
