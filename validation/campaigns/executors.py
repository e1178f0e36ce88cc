"""Running the runs: :func:`execute_run` (one run in this process, its ``result.json`` written by
the process that ran it), :func:`read_result`, and the executors that spread runs over processes
or a dask cluster (:data:`EXECUTORS`, :func:`default_executor`).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import copy
import ctypes
import importlib
import inspect
import json
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

from ..running.io.atomic import storage_full, storage_full_message, write_text_atomic
from . import hooks
from .spec import ExecutorUnavailable, RunSpec
from .tables import RESERVED_FIELDS

RESULT_FILE = "result.json"


# --------------------------------------------------------------------------------------------------
# the worker side: one run, its result.json written by the process that ran it
def _write_json_atomic(path: Path, obj: Any) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def _check_result(result: Any, spec: RunSpec) -> dict:
    if not isinstance(result, dict):
        raise TypeError(f"measure returned {type(result).__name__}, expected a dict of scalars")
    out = {}
    for key, value in result.items():
        if not isinstance(key, str) or not key or "/" in key:
            raise ValueError(f"result field name {key!r}: a non-empty str without '/'")
        if key in RESERVED_FIELDS or key in spec.sweep:
            raise ValueError(f"result field {key!r} collides with a table column")
        if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
            value = value.item()  # numpy scalar
        if not isinstance(value, (str, bool, int, float)):
            raise TypeError(f"result field {key!r} = {value!r}: expected str, int, float or bool")
        out[key] = value
    return out


def _record(spec: RunSpec, **fields) -> dict:
    rec = {"run_id": spec.run_id, "label": spec.label, "variant": spec.variant, "index": spec.index,
           "sweep": spec.sweep, "measure": spec.measure, "result": {}, "wall_seconds": 0.0,
           "device": spec.device, "host": socket.gethostname(), "pid": os.getpid(),
           "status": "ok", "error": "", "traceback": "",
           "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    rec.update(fields)
    return rec


def _traceback_tail(limit_lines: int = 25, limit_chars: int = 4000) -> str:
    tail = "".join(traceback.format_exc().splitlines(keepends=True)[-limit_lines:])
    return tail[-limit_chars:]


def _fresh_run_dir(spec: RunSpec) -> Path:
    """Wipe and recreate the run's directory (a killed run's leftovers go); returns it."""
    run_dir = Path(spec.run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    return run_dir


def _outputs(run_dir: Path) -> dict[str, int]:
    """{path relative to ``run_dir``: size in bytes} of every file the measure left there (the
    ``outputs`` of a finished run's record: a resume reruns the run if one is gone or changed size)."""
    return {p.relative_to(run_dir).as_posix(): p.stat().st_size for p in sorted(run_dir.rglob("*"))
            if p.is_file() and p.name != RESULT_FILE}


def _storage_fault(spec: RunSpec, full: OSError, wall_seconds: float = 0.0) -> dict:
    """The record of a run that found the storage full: status "failed" with the message naming
    the file (:func:`~validation.running.io.atomic.storage_full_message`), ``kept`` False: no result.json is
    written (nothing to write it with), the run's directory is removed (its files may be half
    written, and the space is needed), so the next invocation reruns it."""
    shutil.rmtree(spec.run_dir, ignore_errors=True)
    return _record(spec, wall_seconds=wall_seconds, status="failed", kept=False,
                   error=f"{storage_full_message(full, spec.run_dir)}: not kept, it reruns on the next invocation")


def _keep(spec: RunSpec, rec: dict) -> dict:
    """Write ``rec`` as the run's ``result.json`` (atomically) and return it; a full storage
    instead returns :func:`_storage_fault`'s record (the half-written temporary is already gone)."""
    try:
        _write_json_atomic(Path(spec.run_dir) / RESULT_FILE, rec)
    except OSError as exc:
        full = storage_full(exc)
        if full is None:
            raise
        return _storage_fault(spec, full, rec["wall_seconds"])
    return rec


def execute_run(spec: RunSpec) -> dict:
    """Run one spec in this process: wipe and recreate ``run_dir``, call the measure, write
    ``result.json`` atomically (status "ok" with the ``outputs`` the measure left, or "failed"
    with the error and a traceback tail), and return the record. The measure is resolved through
    the registry with the spec's plugins (:mod:`.hooks`): an unregistered one fails the run and is
    never imported; it gets ``overrides=spec.overrides`` when it takes that keyword. A full storage
    (in the measure or in result.json) writes nothing and returns :func:`_storage_fault`'s record.
    Never raises for a failing measure."""
    run_dir = _fresh_run_dir(spec)
    t0 = time.perf_counter()
    try:
        _, measure = hooks.load("measure", spec.measure, spec.plugins)
        extra = {"overrides": dict(spec.overrides)} if _takes(measure, "overrides") else {}
        result = _check_result(measure(copy.deepcopy(spec.scene), run_dir, spec.device, **extra), spec)
        rec = _record(spec, result=result, wall_seconds=time.perf_counter() - t0, outputs=_outputs(run_dir))
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        full = storage_full(exc)
        if full is not None:
            return _storage_fault(spec, full, time.perf_counter() - t0)
        rec = _record(spec, wall_seconds=time.perf_counter() - t0, status="failed",
                      error=f"{type(exc).__name__}: {exc}", traceback=_traceback_tail())
    return _keep(spec, rec)


def _takes(fn, name: str) -> bool:
    """Whether ``fn`` accepts the keyword argument ``name`` (or any keyword)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def batch_measure(measure: str, plugins: tuple[str, ...] = ()):
    """The batched form of a registered measure (a name or ``"module:function"``, resolved with
    ``plugins`` through :mod:`.hooks`): ``function_batch`` in the same module (``(scenes, run_dirs,
    device) -> [result dict or exception per member]``), or None (none, or not registered)."""
    return _function_at(hooks.batch_target(measure, plugins))


def remeasure_measure(measure: str, plugins: tuple[str, ...] = ()):
    """The re-measuring form of a registered measure (``function_remeasure`` in its module,
    :func:`.hooks.remeasure_target`), or None."""
    return _function_at(hooks.remeasure_target(measure, plugins))


def _function_at(target: str | None):
    """The callable a ``"module:function"`` target names (the module imported), or None where there
    is no target or nothing callable under that name."""
    if target is None:
        return None
    module_name, _, name = target.partition(":")
    fn = getattr(importlib.import_module(module_name), name, None)
    return fn if callable(fn) else None


def remeasure_record(spec: RunSpec, rec: dict) -> dict | None:
    """Measure a finished run again from its files with the current code of its measure and rewrite
    its ``result.json`` (atomically; the record's other fields stay); None, writing nothing, when
    the run has no ``run.h5`` (results copied without their run files), failed, or its measure has
    no re-measuring form."""
    fn = remeasure_measure(spec.measure, spec.plugins)
    if fn is None or rec.get("status") != "ok" or not (Path(spec.run_dir) / "run.h5").is_file():
        return None
    new = dict(rec, result=_check_result(fn(copy.deepcopy(spec.scene), Path(spec.run_dir), dict(rec["result"])), spec))
    _write_json_atomic(Path(spec.run_dir) / RESULT_FILE, new)
    return new


def execute_batch(specs: list[RunSpec]) -> list[dict]:
    """Run specs that share a batch (:mod:`.batching`) together in this process with the measure's
    batched form (:func:`batch_measure`; ``overrides=[...]``, one per member, when it takes that
    keyword), and write each member's ``result.json`` (status "ok", or "failed" with the member's
    own error: one member's divergence is not the others'). A batch that cannot be assembled falls
    back to running its members one by one; a full storage fails them all unkept
    (:func:`_storage_fault`). Each record's ``wall_seconds`` is its share of the batch's wall time.
    Never raises for a failing measure."""
    if len(specs) == 1:
        return [execute_run(specs[0])]
    for spec in specs:
        _fresh_run_dir(spec)
    t0 = time.perf_counter()
    try:
        batched = batch_measure(specs[0].measure, specs[0].plugins)
        if batched is None:
            raise TypeError(f"{specs[0].measure} has no registered batched form")
        extra = {"overrides": [dict(s.overrides) for s in specs]} if _takes(batched, "overrides") else {}
        outcomes = batched([copy.deepcopy(s.scene) for s in specs], [Path(s.run_dir) for s in specs],
                           specs[0].device, **extra)
    except Exception as exc:  # noqa: BLE001 - the members still run, one by one
        full = storage_full(exc)
        if full is not None:
            share = (time.perf_counter() - t0) / len(specs)
            return [_storage_fault(s, full, share) for s in specs]
        print(f"batch of {len(specs)} could not run together ({type(exc).__name__}: {exc}); running them "
              "one by one", flush=True)
        return [execute_run(s) for s in specs]
    share = (time.perf_counter() - t0) / len(specs)
    records = []
    for spec, out in zip(specs, outcomes):
        if isinstance(out, BaseException):
            full = storage_full(out)
            if full is not None:
                records.append(_storage_fault(spec, full, share))
                continue
            rec = _record(spec, wall_seconds=share, status="failed", error=f"{type(out).__name__}: {out}",
                          traceback="".join(traceback.format_exception(out))[-4000:])
        else:
            try:
                rec = _record(spec, result=_check_result(out, spec), wall_seconds=share,
                              outputs=_outputs(Path(spec.run_dir)))
            except (TypeError, ValueError) as exc:
                rec = _record(spec, wall_seconds=share, status="failed", error=f"{type(exc).__name__}: {exc}")
        records.append(_keep(spec, rec))
    return records


def execute_task(task) -> list[dict]:
    """A task of an executor: one :class:`RunSpec` (:func:`execute_run`) or a list of them that
    share a batch (:func:`execute_batch`); returns their records."""
    return [execute_run(task)] if isinstance(task, RunSpec) else execute_batch(list(task))


def _task_specs(task) -> list[RunSpec]:
    return [task] if isinstance(task, RunSpec) else list(task)


def _failure(spec: RunSpec, exc: BaseException) -> dict:
    """Record (and write) a run whose worker died or whose task was lost."""
    rec = _record(spec, status="failed", error=f"worker failed: {type(exc).__name__}: {exc}",
                  traceback="".join(traceback.format_exception(exc))[-4000:])
    Path(spec.run_dir).mkdir(parents=True, exist_ok=True)
    return _keep(spec, rec)


#: the keys every result.json has, with the types a reader relies on
_RECORD_TYPES = {"run_id": str, "status": str, "result": dict, "wall_seconds": (int, float), "device": str,
                 "error": str}


def _record_problem(rec: Any, spec: RunSpec, files: bool = True, absent_ok: bool = False) -> str:
    """Why ``rec`` (a parsed result.json) cannot stand for ``spec``'s finished run ("" if it can):
    not a record of this run, a key missing or of the wrong type, a result field that is not a
    scalar, or (``files``) an output file it lists gone or of another size; ``absent_ok`` lets a
    listed file be absent (records carried from another machine without their run files) while a
    file that is there must still have its size."""
    if not isinstance(rec, dict):
        return f"is not a JSON object ({type(rec).__name__})"
    missing = [k for k in _RECORD_TYPES if k not in rec]
    if missing:
        return f"lacks the key(s) {', '.join(missing)}"
    for key, types in _RECORD_TYPES.items():
        if not isinstance(rec[key], types) or isinstance(rec[key], bool):
            return f"has {key} = {rec[key]!r}, not a {getattr(types, '__name__', 'number')}"
    if rec["run_id"] != spec.run_id:
        return f"belongs to run {rec['run_id']}, not {spec.run_id}"
    if rec["status"] not in ("ok", "failed"):
        return f"has status {rec['status']!r} (not ok or failed)"
    for key, value in rec["result"].items():
        if not isinstance(value, (str, int, float, bool)):
            return f"has the result field {key!r} = {value!r}, not a scalar"
    outputs = rec.get("outputs", {})
    if not isinstance(outputs, dict):
        return f"has outputs = {outputs!r}, not a table of files"
    for rel, size in (outputs.items() if files else ()):
        path = Path(spec.run_dir) / rel
        if not path.is_file():
            if absent_ok and not path.exists():
                continue
            return f"lists {rel}, which is missing"
        if path.stat().st_size != size:
            return f"lists {rel} with {size} bytes; it has {path.stat().st_size}"
    return ""


def result_problem(spec: RunSpec, files: bool = True, absent_ok: bool = False) -> tuple[dict | None, str]:
    """(record, "") for a usable ``spec.run_dir/result.json`` (:func:`_record_problem`), (None, "")
    where there is none, (None, why) where there is one that cannot be used (truncated or invalid
    JSON, keys missing, not this run's, with ``files`` an output file gone): such a run is run
    again. ``files=False`` takes the record alone (a report of results copied without their
    run files); ``absent_ok`` (resuming from such records) accepts absent files but not cut ones."""
    path = Path(spec.run_dir) / RESULT_FILE
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, ""
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"cannot be read ({exc})"
    try:
        rec = json.loads(text)
    except ValueError as exc:
        return None, f"is not valid JSON ({exc}; {len(text)} characters)"
    why = _record_problem(rec, spec, files, absent_ok)
    return (None, why) if why else (rec, "")


def read_result(spec: RunSpec) -> dict | None:
    """The record in ``spec.run_dir/result.json`` if it is complete and belongs to ``spec``
    (:func:`result_problem`)."""
    return result_problem(spec)[0]


# --------------------------------------------------------------------------------------------------
# worker processes die with their parent
#: seconds between the fallback checks of a worker that its parent is still there
PARENT_POLL = 0.5
#: exit status of a worker that found itself orphaned
ORPHANED_EXIT = 75
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _watch_parent(parent_pid: int, every: float = PARENT_POLL) -> None:
    while True:
        time.sleep(every)
        if os.getppid() != parent_pid:  # re-parented: the campaign died
            os._exit(ORPHANED_EXIT)


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when ``parent_pid``, its parent, dies, however it dies: on
    Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (the kernel kills it at once), everywhere a daemon
    thread that checks ``os.getppid()`` every :data:`PARENT_POLL` s and calls ``os._exit``. A run
    cut short this way leaves no ``result.json`` (it is written atomically) and is redone on resume.

    PR_SET_PDEATHSIG fires when the parent *thread* that started the worker ends: the executors
    start their workers from the thread that runs the campaign, which outlives them."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl here: the thread below still holds
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(ORPHANED_EXIT)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="campaign-parent-watch", daemon=True).start()


def _worker_init(parent_pid: int) -> None:
    """Initializer of the process pool's workers: die with the parent (:func:`die_with_parent`),
    and leave Ctrl-C to it: a terminal sends SIGINT to the whole process group, and the parent,
    not each worker, decides what stops (it terminates the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers (their runs are cut short and leave
    no result.json): SIGTERM, then SIGKILL for any still alive after 2 s. The pool's own thread
    cancels the queued futures (``shutdown(cancel_futures=True)``; cancelling them from here races
    with it marking them broken, an InvalidStateError in Python 3.11) and fails the running ones."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + 2.0
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)


# --------------------------------------------------------------------------------------------------
# executors: one interface, one registry
class Executor:
    """Runs tasks and yields their records (the dicts written to ``result.json``) as they complete.
    A task is one :class:`RunSpec` or a list of specs run as one batch (:func:`execute_task`).

    Subclasses implement :meth:`map_runs`; use as a context manager (``close`` releases workers).
    """

    name = "base"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler

    def map_runs(self, specs: list) -> Iterator[dict]:
        """Yield the record of every spec of ``specs`` (specs, or lists of specs run as batches)."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalExecutor(Executor):
    """In this process, one run after the other."""

    name = "local"

    def map_runs(self, specs):
        for task in specs:
            yield from execute_task(task)


class ProcessExecutor(Executor):
    """``workers`` processes (default ``os.cpu_count()``), multiprocessing *spawn* context (Warp
    must not be forked). The workers die with this process (:func:`die_with_parent`) and ignore
    SIGINT; on Ctrl-C (KeyboardInterrupt here) the queued runs are cancelled and the running ones
    terminated at once (:func:`_stop_pool`)."""

    name = "processes"

    def map_runs(self, specs):
        if not specs:
            return
        n = max(1, min(self.workers, len(specs)))
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_worker_init, initargs=(os.getpid(),))
        try:
            futures = {pool.submit(execute_task, t): t for t in specs}
            for fut in cf.as_completed(futures):
                try:
                    yield from fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker died (BrokenProcessPool, ...)
                    for s in _task_specs(futures[fut]):
                        yield _failure(s, exc)
        except BaseException:  # Ctrl-C, or the consumer stopped (GeneratorExit): stop now, not after the runs
            _stop_pool(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """dask.distributed: the scheduler at ``scheduler`` ("tcp://host:port"), or a LocalCluster of
    ``workers`` processes with one thread each. One task per run. The measure's module must be
    importable on the workers."""

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        super().__init__(workers, scheduler)
        try:
            import distributed  # noqa: F401 - lazy: an optional dependency, checked before anything is written
        except ImportError as exc:
            why = f"dask.distributed is not installed ({exc}): pip install .[distributed]"
            raise ExecutorUnavailable([("executor", "dask", why)], "executor") from None

    def map_runs(self, specs):
        from distributed import Client, LocalCluster, as_completed  # lazy: an optional dependency

        if not specs:
            return
        cluster = None
        if self.scheduler:
            client = Client(self.scheduler)
        else:
            cluster = LocalCluster(n_workers=max(1, min(self.workers, len(specs))), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        futures: dict = {}
        try:
            futures = {client.submit(execute_task, t, key=f"run-{_task_specs(t)[0].run_id}", pure=False): t
                       for t in specs}
            for fut in as_completed(list(futures)):
                try:
                    yield from fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, lost task, ...
                    for s in _task_specs(futures[fut]):
                        yield _failure(s, exc)
        except BaseException:  # Ctrl-C, or the consumer stopped: drop the queued and running tasks
            with contextlib.suppress(Exception):
                client.cancel(list(futures), force=True)
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


#: the one registry of executors: name -> class taking (workers=, scheduler=)
EXECUTORS: dict[str, type[Executor]] = {
    "local": LocalExecutor,
    "processes": ProcessExecutor,
    "dask": DaskExecutor,
}


GPU_WORKERS = 2
"""Worker processes that share one GPU when a campaign runs in processes there without a
``workers`` count: two or more bead batches (:func:`in_process`), each holding a few hundred
members whose records are host work; the other process's batch keeps the card busy meanwhile.
Two processes time-slice the card (each its own CUDA context): they gain nothing on runs that
already keep it busy, such as the LBM runs of campaigns/comparison_quick.toml (docs/performance.md)."""


def default_executor(kind: str, executor: str | None = None, workers: int | None = None,
                     scheduler: str | None = None) -> tuple[str, int | None]:
    """The executor name and worker count a campaign uses when they are not given (before its
    tasks are known: :func:`in_process` may then still run them in this process).

    ``kind``: "cpu" or "cuda" (:func:`device_kind` of the resolved device). Executor: "dask" when a
    ``scheduler`` is given, else "processes". Workers: ``workers`` if given; on cuda
    :data:`GPU_WORKERS` processes share the one card (also for a dask LocalCluster); on the cpu None
    (the executor's own default, ``os.cpu_count()``); a remote dask scheduler keeps its workers."""
    if executor is None:
        executor = "dask" if scheduler else "processes"
    if workers is None and kind == "cuda" and executor != "local" and not scheduler:
        workers = GPU_WORKERS
    return executor, workers


def in_process(kind: str, tasks: list, executor_named: bool, workers_named: bool) -> bool:
    """Whether a campaign whose executor was not named runs its ``tasks`` (specs, or lists of specs
    run as batches) in this process rather than in worker processes.

    Yes for one task: a worker would add only its start (imports, the device's context: seconds).
    On cuda, with no ``workers`` count given, also for any number of single runs and at most one
    batch: every run there keeps the card busy while its records are taken (the frames of
    :mod:`validation.running.sims`), so a second process on the card only time-slices it, and its
    start is paid. The main job on one H200 took 83.5 / 84.3 s in this process against 87.4-91.6 s
    with one worker process and 91.9 s with two (docs/performance.md). Two or more batches keep
    :data:`GPU_WORKERS` processes: a batch's host work grows with its members."""
    if executor_named:
        return False
    if len(tasks) == 1:
        return True
    n_batches = sum(isinstance(t, list) for t in tasks)
    return kind == "cuda" and not workers_named and n_batches <= 1
