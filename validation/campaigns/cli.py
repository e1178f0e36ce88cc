"""The command line: ``lbib campaign FILE [options]`` (:func:`add_cli`) and
``python -m validation.campaigns FILE [options]`` (:func:`main`).
"""
from __future__ import annotations

import argparse
import sys

from ..running.io.atomic import storage_full, storage_full_message
from ..running.runner import OutputFolderError
from ..running.scene import SceneError
from .executors import EXECUTORS, GPU_WORKERS
from .lock import OutputFolderInUse
from .run import CampaignInterrupted, _estimate, _fmt_seconds, _status, report_campaign, run_campaign
from .spec import CampaignError, campaign_device, load_campaign, parse_override


def _batch_arg(text: str):
    if text in ("auto", "off"):
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto, off or an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _set_arg(text: str):
    try:
        return parse_override(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="campaign TOML file")
    p.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    p.add_argument("--executor", choices=list(EXECUTORS),
                   help="default: processes (dask with --scheduler); this process when all that runs is one run or one "
                        "batch, or on cuda without --workers single runs and at most one batch")
    p.add_argument("--workers", type=int,
                   help=f"worker processes (processes, dask LocalCluster); default: all cores on the cpu, "
                        f"{GPU_WORKERS} sharing the GPU on cuda where processes run")
    p.add_argument("--scheduler", help="dask scheduler address tcp://host:port (default: a LocalCluster)")
    p.add_argument("--out", help="output directory (default: the file's campaign.output)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs recorded as failed")
    p.add_argument("--keep-without-files", action="store_true",
                   help="count finished runs whose run files are absent (results copied from another machine "
                        "without their run.h5) as done instead of running them again")
    p.add_argument("--dry-run", action="store_true", help="print the runs and the estimate; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="do not call the campaign's report hook")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: rebuild the table from the result.json files in the output folder (their "
                        "run files may be absent, e.g. results copied from another machine) and call the report")
    p.add_argument("--remeasure", action="store_true",
                   help="run nothing: measure every finished run again from its run.h5 with the current measure "
                        "(rewriting its result.json; runs without the file keep theirs), then the table and the report")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE:FUNCTION",
                   help="allow this measure or report hook besides the registered ones (repeatable)")
    p.add_argument("--batch", default="auto", type=_batch_arg,
                   help="members per batch of bead runs that can share one: auto (default: a few hundred on cuda, "
                        "off on the cpu), off, or a number")
    p.add_argument("--set", action="append", default=[], type=_set_arg, metavar="KEY=VALUE", dest="overrides",
                   help="set a dotted scene key in every run after the file's profiles, variants and sweep, e.g. "
                        "solver.pair_precision=float32 (a TOML value or a bare string; repeatable); the runs get "
                        "their own ids, so give the same --set to --report-only")


def add_cli(subparsers) -> argparse.ArgumentParser:
    """Register ``campaign FILE [options]`` on an argparse subparsers object; the handler is set as
    ``func`` (``args.func(args)`` returns the exit code: 0 ok, 1 a run or the report failed,
    2 invalid campaign or scene, an output folder that cannot be created or written (a full
    storage included) or that another campaign is using, 130 interrupted by Ctrl-C)."""
    p = subparsers.add_parser("campaign", help="run a campaign: sweep scene keys, measure, tabulate",
                              description="Run (or, with --dry-run, list) the runs of a campaign file; "
                                          "finished runs are never recomputed.")
    _add_arguments(p)
    p.set_defaults(func=_cmd_campaign)
    return p


def _dry_run(args) -> int:
    campaign = load_campaign(args.file, plugins=args.plugin, overrides=dict(args.overrides))
    device = campaign_device(args.device)
    specs = campaign.expand(device, args.out)
    found = [_status(s, args.retry_failed, args.keep_without_files) for s in specs]
    states = [st for st, _, _ in found]
    est = _estimate(campaign, specs)
    out = campaign.output_dir(args.out)
    width = max(len(s.label) for s in specs)
    print(f"campaign {campaign.name}: {len(specs)} run(s) on {device} -> {out}")
    print(f"{'#':>4}  {'label':<{width}}  {'run_id':<16}  {'state':<6}" + ("  estimate" if est else ""))
    for i, (s, st) in enumerate(zip(specs, states)):
        print(f"{i:>4}  {s.label:<{width}}  {s.run_id:<16}  {st:<6}"
              + (f"  {_fmt_seconds(est[i])}" if est else ""))
    for s, (_, _, problem) in zip(specs, found):
        if problem:
            print(f"{s.label}: its {s.run_dir.name}/result.json {problem}: it runs again")
    n_todo = states.count("todo")
    print(f"{states.count('ok')} done, {states.count('failed')} failed, {n_todo} to run")
    if est is not None:
        print(f"estimated: {_fmt_seconds(sum(e for e, st in zip(est, states) if st == 'todo'))} of compute "
              f"for the {n_todo} run(s) to run ({_fmt_seconds(sum(est))} for all)")
    return 0


def _cmd_campaign(args) -> int:
    try:
        if args.dry_run:
            return _dry_run(args)
        if args.report_only or args.remeasure:
            report_campaign(args.file, device=args.device, output=args.out, plugins=args.plugin,
                            remeasure=args.remeasure, overrides=dict(args.overrides))
            return 0
        res = run_campaign(args.file, device=args.device, executor=args.executor, workers=args.workers,
                           scheduler=args.scheduler, output=args.out, retry_failed=args.retry_failed,
                           absent_files_ok=args.keep_without_files,
                           progress=not args.no_progress, report=not args.no_report, batch=args.batch,
                           plugins=args.plugin, overrides=dict(args.overrides))
    except (CampaignError, SceneError) as exc:
        print(exc, file=sys.stderr)
        return 2
    except OutputFolderInUse as exc:
        print(f"error: {exc}", file=sys.stderr)  # one line: the folder and the pid that holds it
        return 2
    except CampaignInterrupted as exc:
        print(exc, file=sys.stderr)  # one line: what finished, what did not, how to resume
        return 130
    except KeyboardInterrupt:  # before or after the runs (loading, the table, the report)
        print("interrupted; run the same command again to resume (finished runs are kept)", file=sys.stderr)
        return 130
    except OSError as exc:
        # lazy: the validation.running.io package and the runner import h5py

        full = storage_full(exc)
        if full is not None:  # one line: the file, and that nothing finished is lost
            print(f"error: {storage_full_message(full, args.out or args.file)}; the finished runs are kept: free "
                  "space and run the same command again", file=sys.stderr)
            return 2
        if not isinstance(exc, OutputFolderError):
            raise
        print(f"error: {exc}", file=sys.stderr)  # one line: the folder and why
        return 2
    return 1 if res.n_failed or res.report_error else 0


def main(argv: list[str] | None = None) -> int:
    """``python -m validation.campaigns FILE [options]``: the same as ``lbib campaign``."""
    p = argparse.ArgumentParser(prog="python -m validation.campaigns", description="Run a campaign file.")
    _add_arguments(p)
    return _cmd_campaign(p.parse_args(argv))
