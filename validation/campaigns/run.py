"""Running a whole campaign: :func:`run_campaign` expands it, skips the runs already finished,
executes the others, writes the table, calls the report hook and logs the invocation
(``history.json``); :class:`CampaignResult` is what it returns.
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import os
import platform
import socket
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import warp as wp
from tqdm import tqdm

from ..running.io.atomic import storage_full, storage_full_message, write_text_atomic
from ..running.runner import check_output_folder
from .batching import batch_size, plan_tasks
from .executors import EXECUTORS, _traceback_tail, default_executor, in_process, remeasure_record, result_problem
from .lock import output_folder_lock
from .spec import Campaign, CampaignError, RunSpec, _import_measure, campaign_device, device_kind, load_campaign
from .tables import _csv_text, _write_h5, build_table, column_units


@dataclasses.dataclass
class CampaignResult:
    """What :func:`run_campaign` returns. ``rows`` equals :func:`load_table` of ``output_dir``;
    ``n_done`` runs executed now, ``n_skipped`` runs that already had a ``result.json`` (ok, or
    failed without ``retry_failed``), ``n_failed`` rows of the table whose status is "failed";
    ``device`` the resolved device; ``report`` what the campaign's report hook returned (None
    without one), ``report_error`` its error message ("" if it did not fail)."""

    output_dir: Path
    rows: list[dict]
    n_done: int
    n_skipped: int
    n_failed: int
    wall_seconds: float
    device: str = "cpu"
    report: Any = None
    report_error: str = ""


# --------------------------------------------------------------------------------------------------
def _estimate(campaign: Campaign, specs: list[RunSpec]) -> list[float] | None:
    """Per-run estimates [s] from the measure module's ``estimate``, or None if it has none."""
    module, _ = _import_measure(campaign.measure)
    est = getattr(module, "estimate", None)
    if not callable(est):
        return None
    try:
        return [float(est(copy.deepcopy(s.scene), s.device)) for s in specs]
    except Exception as exc:  # noqa: BLE001 - an estimate is advice only
        print(f"estimate failed ({type(exc).__name__}: {exc}); no estimate", file=sys.stderr)
        return None


def _fmt_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.2f} h"


def _status(spec: RunSpec, retry_failed: bool, absent_ok: bool = False) -> tuple[str, dict | None, str]:
    """("ok" | "failed" | "todo", record, problem): what a start finds for this run; ``problem``
    says why a result.json that is there cannot be used (:func:`~.executors.result_problem`: the
    run is "todo" again), "" otherwise; ``absent_ok``: a record whose run files are absent counts."""
    rec, problem = result_problem(spec, absent_ok=absent_ok)
    if rec is None:
        return "todo", None, problem
    if rec["status"] == "failed" and retry_failed:
        return "todo", rec, ""
    return rec["status"], rec, ""


def _cleanup_temporaries(output_dir: Path) -> None:
    """Remove the hidden temporaries (``.<name>.tmp-<pid><suffix>``, :func:`~validation.running.io.atomic.
    temporary_sibling`) of the table, campaign.json and history.json left by a killed campaign;
    the next writes rebuild those files whole."""
    for p in output_dir.glob(".*.tmp-*"):
        if p.is_file():
            p.unlink()


def device_name(device: str) -> str:
    """A readable name of the device a campaign ran on: the GPU's name for CUDA, the CPU model
    (from /proc/cpuinfo where there is one) and its core count for the CPU."""
    if device_kind(device) == "cuda":
        return str(wp.get_device(device).name)
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({os.cpu_count()} cores)"


def busy_workers(executor: str, workers: int | None, n_tasks: int) -> int:
    """The number of workers that had work: 1 for the local executor, else the pool's size
    (``workers``, default the CPU count) capped by the number of tasks (a batch is one task, so a
    campaign of one batch keeps one worker busy however large the pool). Returns an int >= 1."""
    if executor == "local":
        return 1
    return max(1, min(workers or os.cpu_count() or 1, n_tasks))


def overhead_seconds(running_s: float, stepping_s: float, n_busy: int) -> float:
    """Worker time outside the runs' stepping loops, in seconds: ``running_s * n_busy - stepping_s``
    (assembly, kernel loading, preflight checks, recording, measurement, writing), floored at 0.
    ``stepping_s`` sums every run's stepping loop (a batch member's share of its batch's loop), so
    for ``n_busy`` workers busy through ``running_s`` seconds of wall time the rest is what they
    spent outside those loops."""
    return max(0.0, running_s * n_busy - stepping_s)


def _log_invocation(out: Path, **fields) -> None:
    """Append this invocation (device and its name, host, executor, counts, wall time, finish time)
    to ``<out>/history.json``: the record of where and how long each part of a campaign ran."""
    path = out / "history.json"
    try:
        history = json.loads(path.read_text()) if path.exists() else []
    except (OSError, ValueError):
        history = []
    history.append({**fields, "device_name": device_name(fields["device"]), "host": socket.gethostname(),
                    "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    write_text_atomic(path, json.dumps(history, indent=2, default=str) + "\n")


#: seconds between rewrites of the results table while runs finish (and once at the end)
TABLE_EVERY = 30.0


def _measure_units(campaign: Campaign) -> dict[str, str]:
    """The units of the measure's result fields: its module's ``UNITS`` (field -> unit,
    :mod:`validation.running.units`), {} where it declares none."""
    module, _ = _import_measure(campaign.measure)
    units = getattr(module, "UNITS", None)
    return dict(units) if isinstance(units, dict) else {}


def _write_campaign_json(out: Path, campaign: Campaign, device: str, specs: list[RunSpec]) -> str:
    """Write ``out/campaign.json`` (the campaign, the device, every run's summary) atomically and
    return its text (stored again beside the table in ``campaign.h5``)."""
    text = json.dumps({"campaign": campaign.to_dict(), "device": device, "device_kind": device_kind(device),
                       "runs": [s.summary(out) for s in specs]}, indent=2, default=str) + "\n"
    write_text_atomic(out / "campaign.json", text)
    return text


def _write_tables(out: Path, specs: list[RunSpec], records: dict, sweep_keys: list[str], campaign_json: str,
                  result_units: dict[str, str] | None = None) -> list:
    """Write ``campaign.csv`` and ``campaign.h5`` (atomically, with every column's unit:
    :func:`~.tables.column_units`) from the records so far; returns the rows."""
    columns, kinds, rows = build_table(specs, records, sweep_keys)
    units = column_units(columns, kinds, sweep_keys, result_units)
    write_text_atomic(out / "campaign.csv", _csv_text(columns, kinds, rows, units))
    _write_h5(out / "campaign.h5", columns, kinds, rows, campaign_json, units)
    return rows


def _write_tables_meanwhile(out: Path, specs: list[RunSpec], records: dict, sweep_keys: list[str],
                            campaign_json: str, result_units: dict[str, str]) -> None:
    """:func:`_write_tables` while runs are still going: a full storage is printed, not raised
    (the runs go on; the table at the end is written again, and its failure is raised)."""
    try:
        _write_tables(out, specs, records, sweep_keys, campaign_json, result_units)
    except OSError as exc:
        full = storage_full(exc)
        if full is None:
            raise
        print(f"table not updated: {storage_full_message(full, out)}; the runs go on", file=sys.stderr, flush=True)


class CampaignInterrupted(KeyboardInterrupt):
    """:func:`run_campaign` was interrupted (Ctrl-C): the queued runs were not started, the running
    ones were stopped; ``n_finished`` runs have a result.json (a rerun skips them), ``n_not_run``
    have not. ``str()`` is the one line ``lbib campaign`` prints (exit code 130)."""

    def __init__(self, output_dir: Path, n_finished: int, n_not_run: int):
        self.output_dir, self.n_finished, self.n_not_run = Path(output_dir), n_finished, n_not_run
        super().__init__(f"interrupted: {n_finished} run(s) finished, {n_not_run} not run (the running ones "
                         "were stopped); run the same command again to resume")


def _interrupted(out: Path, specs: list[RunSpec], records: dict, retry_failed: bool, absent_ok: bool,
                 sweep_keys: list[str],
                 campaign_json: str, result_units: dict[str, str], **log) -> None:
    """After Ctrl-C: write the table of what is finished on disk (a run may have written its
    result.json before the parent took its record) and log the invocation; raise
    :class:`CampaignInterrupted`. A second Ctrl-C skips the table, not the message."""
    states = [_status(s, retry_failed, absent_ok)[:2] for s in specs]
    n_finished = sum(1 for state, _ in states if state != "todo")
    try:
        for s, (state, rec) in zip(specs, states):
            if state != "todo":
                records.setdefault(s.run_id, rec)
        rows = _write_tables(out, specs, records, sweep_keys, campaign_json, result_units)
        _log_invocation(out, **log, n_failed=sum(1 for r in rows if r["status"] == "failed"),
                        interrupted=True)
    except KeyboardInterrupt:
        pass
    raise CampaignInterrupted(out, n_finished, len(specs) - n_finished) from None


def run_campaign(campaign_or_path: Campaign | str | Path, device: str = "auto", executor: str | None = None,
                 workers: int | None = None, scheduler: str | None = None, output: str | Path | None = None,
                 retry_failed: bool = False, progress: bool = True, report: bool = True,
                 batch="auto", plugins=(), absent_files_ok: bool = False,
                 overrides: dict | None = None) -> CampaignResult:
    """Expand, validate and run a campaign; skip runs already finished; write the table.

    Parameters
    ----------
    campaign_or_path : a :class:`Campaign` or the path of a campaign file.
    device : "auto" (cuda:0 when Warp sees a GPU, else cpu), "cpu", "cuda" or "cuda:N".
    executor : a name in :data:`EXECUTORS`; default "processes", "dask" when ``scheduler`` is given
        (:func:`default_executor`), and "local" (this process) where :func:`.executors.in_process`
        says so: one task (one run or one batch), or on cuda without ``workers`` single runs and at
        most one batch.
    workers : worker processes for "processes" and a dask LocalCluster (default: os.cpu_count() on
        the cpu, :data:`GPU_WORKERS` sharing the card on cuda).
    scheduler : dask scheduler address ("tcp://host:port"); None: a LocalCluster.
    output : output directory (default: the file's ``campaign.output``).
    retry_failed : rerun runs whose result.json has status "failed" (ok runs are never rerun).
    progress : show a tqdm bar over the runs when stderr is a terminal (the per-run lines are
        printed either way).
    plugins : "module:function" hooks allowed besides the registered ones (``--plugin``;
        :mod:`.hooks`).
    batch : members per batch of bead runs that can share one (:mod:`.batching`): "auto" (a few
        hundred on cuda, off on the cpu), "off", or an int.
    absent_files_ok : count a finished run whose result.json lists run files that are absent (results
        carried from another machine without their run.h5) as done; a file that is there with
        another size still makes the run run again. Default: such a run runs again.
    report : call the campaign's ``report`` hook, ``report(campaign, result, device)``, once the table is
        written (its failure is printed and recorded in ``result.report_error``, the table stays).
    overrides : dotted scene key -> value set in every run's scene after the file's own layers
        (``--set KEY=VALUE``; :func:`.spec.load_campaign`); ignored when a Campaign is passed.

    Raises :class:`CampaignError` or :class:`~validation.running.scene.SceneError` before anything runs,
    :class:`~validation.running.runner.OutputFolderError` for an output folder that cannot be created or
    written, :class:`~.lock.OutputFolderInUse` when another campaign holds the output folder (its
    lock ``<out>/.campaign.lock`` is held for the whole call), and :class:`CampaignInterrupted` (a
    KeyboardInterrupt) on Ctrl-C, after stopping every worker and writing the table of what finished.
    """
    # lazy: tqdm is only for the parent process; the validation.running.io package imports h5py


    t0 = time.perf_counter()
    campaign = (campaign_or_path if isinstance(campaign_or_path, Campaign)
                else load_campaign(campaign_or_path, plugins=plugins, overrides=overrides))
    device = campaign_device(device)
    executor_named, workers_named = executor is not None, workers is not None
    executor, workers = default_executor(device_kind(device), executor, workers, scheduler)
    if executor not in EXECUTORS:
        raise CampaignError([("executor", executor, f"unknown executor (known: {', '.join(EXECUTORS)})")],
                            "executor")
    if workers is not None and workers < 1:
        raise CampaignError([("workers", workers, "must be >= 1")], "workers")
    try:
        members = batch_size(batch, device)
    except ValueError as exc:
        raise CampaignError([("batch", batch, str(exc))], "batch") from None
    specs = campaign.expand(device, output)  # raises before anything is written
    ex = EXECUTORS[executor](workers=workers, scheduler=scheduler)  # checks only; starts nothing
    out = campaign.output_dir(output)

    check_output_folder(out)  # created and written to before any run, or OutputFolderError
    # one campaign per output folder (held to the end; refused at once with the holder's pid): two
    # would race on the temporaries, the runs and the table
    with output_folder_lock(out):
        _cleanup_temporaries(out)
        campaign_json = _write_campaign_json(out, campaign, device, specs)

        result_units = _measure_units(campaign)
        records: dict[str, dict] = {}
        todo: list[RunSpec] = []
        n_skipped = 0
        damaged = []
        for s in specs:
            state, rec, problem = _status(s, retry_failed, absent_files_ok)
            if state == "todo":
                todo.append(s)
                if problem:
                    damaged.append(f"{s.label}: its {s.run_dir.name}/result.json {problem}: it runs again")
            else:
                records[s.run_id] = rec
                n_skipped += 1
        tasks = plan_tasks(todo, members) if todo else []
        if executor == "processes" and in_process(device_kind(device), tasks, executor_named, workers_named):
            executor, ex = "local", EXECUTORS["local"](workers=workers, scheduler=scheduler)
        print(f"campaign {campaign.name}: {len(specs)} run(s) on {device}, {n_skipped} already done, "
              f"{len(todo)} to run ({executor}) -> {out}")
        for line in damaged:
            print(line, flush=True)
        est = _estimate(campaign, todo) if todo else None
        if est is not None:
            # workers on one GPU share it (2 gave 1.26x, not 2x): the estimate divides only over cpu workers
            shared = device_kind(device) == "cuda" and not scheduler
            n_par = 1 if executor == "local" or shared else min(workers or os.cpu_count() or 1, len(todo))
            print(f"estimated: {_fmt_seconds(sum(est))} of compute for {len(todo)} run(s)"
                  + (f", about {_fmt_seconds(sum(est) / n_par)} on {n_par} workers" if n_par > 1 else "")
                  + (f" ({workers} worker processes share the GPU)" if shared and executor != "local" else ""))

        n_done = 0
        stepping = 0.0
        t_run = t_table = time.perf_counter()
        if todo:
            n_batched = [len(t) for t in tasks if isinstance(t, list)]
            if n_batched:
                print(f"{sum(n_batched)} bead run(s) in {len(n_batched)} batch(es) of {min(n_batched)}-{max(n_batched)} "
                      f"members, {len(tasks) - len(n_batched)} single run(s)"
                      + (" (the estimate counts each member as a single run: a batch shares its launches and "
                         "costs less)" if est is not None else ""))
            bar_on = progress and sys.stderr.isatty()  # a log file or a pipe gets the per-run lines, no bar
            try:
                with ex, tqdm(total=len(todo), unit="run", desc=campaign.name, disable=not bar_on,
                              dynamic_ncols=True) as bar, contextlib.closing(ex.map_runs(tasks)) as finished:
                    for rec in finished:
                        records[rec["run_id"]] = rec
                        n_done += 1
                        if time.perf_counter() - t_table > TABLE_EVERY:
                            # a campaign stopped from outside still leaves the table of what finished
                            _write_tables_meanwhile(out, specs, records, list(campaign.sweep), campaign_json,
                                                    result_units)
                            t_table = time.perf_counter()
                        sim = rec["result"].get("sim_seconds") if rec["status"] == "ok" else None
                        stepping += float(sim or 0.0)
                        line = (f"[{n_done}/{len(todo)}] {rec['label']}: {rec['status']} in "
                                f"{rec['wall_seconds']:.2f} s" + (f" (stepping {sim:.2f} s)" if sim is not None else "")
                                + (f" ({rec['error']})" if rec["error"] else ""))
                        if bar_on:
                            bar.write(line, file=sys.stdout)
                        else:
                            print(line, flush=True)
                        bar.update(1)
            except KeyboardInterrupt:
                # Ctrl-C: the executor has cancelled the queued runs and stopped the running ones
                # (closing() stops it too when the signal lands here rather than in it)
                _interrupted(out, specs, records, retry_failed, absent_files_ok, list(campaign.sweep), campaign_json, result_units,
                             device=device, executor=executor, workers=workers, n_done=n_done,
                             n_skipped=n_skipped, wall_seconds=time.perf_counter() - t0, batch=members)
        t_run = time.perf_counter() - t_run

        rows = _write_tables(out, specs, records, list(campaign.sweep), campaign_json, result_units)
        n_failed = sum(1 for r in rows if r["status"] != "ok")
        wall = time.perf_counter() - t0
        print(f"campaign {campaign.name}: {n_done} run(s) done, {n_skipped} skipped, {n_failed} failed "
              f"in {_fmt_seconds(wall)}; table {out / 'campaign.csv'}")
        unkept = [r["label"] for r in records.values() if r.get("kept") is False]
        if unkept:
            print(f"{len(unkept)} run(s) not kept, the storage was full ({', '.join(unkept)}): free space and run "
                  "the same command again; only they run again", file=sys.stderr)
        if n_done:
            n_par = busy_workers(executor, workers, len(tasks))
            print(f"time: {_fmt_seconds(t_run)} running, of which the runs' stepping loops took {_fmt_seconds(stepping)} "
                  f"of worker time ({n_par} worker(s)); the rest {_fmt_seconds(overhead_seconds(t_run, stepping, n_par))} "
                  f"of worker time (assembly, kernel loading, checks, recording, measurement, writing)")
        _log_invocation(out, device=device, executor=executor, workers=workers, n_done=n_done,
                        n_skipped=n_skipped, n_failed=n_failed, wall_seconds=wall, running_seconds=t_run,
                        stepping_seconds=stepping, batch=members)
        result = CampaignResult(output_dir=out, rows=rows, n_done=n_done, n_skipped=n_skipped,
                                n_failed=n_failed, wall_seconds=wall, device=device)
        if report and campaign.report:
            try:
                _, hook = _import_measure(campaign.report)
                result.report = hook(campaign, result, device)
            except Exception as exc:  # noqa: BLE001 - the runs and the table are safe on disk
                result.report_error = f"{type(exc).__name__}: {exc}"
                print(f"report {campaign.report} failed: {result.report_error}\n{_traceback_tail()}",
                      file=sys.stderr)
        return result


def report_campaign(campaign_or_path: Campaign | str | Path, device: str = "auto",
                    output: str | Path | None = None, plugins=(), remeasure: bool = False,
                    overrides: dict | None = None) -> CampaignResult:
    """Run nothing: rebuild the table from the ``result.json`` records already in the output folder
    (their run files need not be there: results copied from another machine) and call the report
    hook on it, as :func:`run_campaign` does at its end (``lbib campaign FILE --report-only``).
    ``device`` picks the profile (the runs' scenes) as it does for a run; a run without a record is
    a missing row; ``overrides``: the ``--set`` values the runs were made with. Raises
    :class:`CampaignError` when the campaign has no report hook or no run
    has a record, and :class:`~.lock.OutputFolderInUse` while a campaign runs in that folder; a
    hook that needs a run file that is not there fails with its own error (re-raised).

    ``remeasure``: first measure every finished run again from its ``run.h5`` with the current code
    of its measure (:func:`.executors.remeasure_record`; nothing is stepped), rewriting its
    ``result.json``; runs without their run file keep their record (``lbib campaign FILE --remeasure``)."""
    campaign = (campaign_or_path if isinstance(campaign_or_path, Campaign)
                else load_campaign(campaign_or_path, plugins=plugins, overrides=overrides))
    if not campaign.report and not remeasure:
        raise CampaignError([("campaign.report", None, "this campaign has no report hook")], campaign.name)
    device = campaign_device(device)
    specs = campaign.expand(device, output)
    out = campaign.output_dir(output)
    records = {}
    for s in specs:
        rec, _ = result_problem(s, files=False)
        if rec is not None:
            records[s.run_id] = rec
    if not records:
        raise CampaignError([("--out", str(out), f"no run of the {len(specs)} has a result.json there")],
                            campaign.name)
    with output_folder_lock(out):
        if remeasure:
            redone = 0
            for s in specs:
                if s.run_id in records:
                    new = remeasure_record(s, records[s.run_id])
                    if new is not None:
                        records[s.run_id], redone = new, redone + 1
            print(f"campaign {campaign.name}: re-measured {redone} of {len(records)} finished run(s) from their run.h5")
        campaign_json = _write_campaign_json(out, campaign, device, specs)
        rows = _write_tables(out, specs, records, list(campaign.sweep), campaign_json, _measure_units(campaign))
    n_failed = sum(1 for r in rows if r["status"] != "ok")
    print(f"campaign {campaign.name}: report of {len(records)} of {len(specs)} run(s) ({n_failed} not ok) "
          f"-> {out}")
    result = CampaignResult(output_dir=out, rows=rows, n_done=0, n_skipped=len(records), n_failed=n_failed,
                            wall_seconds=0.0, device=device)
    if campaign.report:
        _, hook = _import_measure(campaign.report)
        result.report = hook(campaign, result, device)
    return result

