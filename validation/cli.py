"""Command line: ``lbib run SCENE``, ``lbib check SCENE``, ``lbib campaign FILE``, ``lbib study NAME``,
``lbib separate A.toml B.toml``, ``lbib figures``, ``lbib info``,
``lbib bench fluid|bead|bead-batch|watchdog|overlap``.

Also reachable as ``python3 -m validation ...`` (no console-script shim needed).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import sys
import tomllib

import warp as wp

from .analysis.docs_figures import refresh
from .campaigns import add_cli
from .running.memory import MemoryLimitError
from .running.runner import OutputFolderError, SimulationDiverged, memory_report, run_scene
from .running.scene import SceneError, load_scene
from .running.solvers import preflight
from .studies.accuracy import add_cli as add_study_cli
from .studies.separate.cli import add_cli as add_separate_cli

DESCRIPTION = """\
Simulations of soft particles migrating in a channel flow (lattice Boltzmann with immersed
boundaries, and a bead model): run one scene, check it, run campaigns and studies.
The same program is python3 -m validation.

commands:
  lbib run SCENE               run one scene and write its outputs
  lbib check SCENE             validate a scene; print it resolved, with its effects
  lbib campaign FILE           run a campaign: sweep scene keys, measure, tabulate
  lbib study NAME              run a study (accuracy vs cost): tables and figures
  lbib separate A.toml B.toml  the flow rate that best separates two populations
  lbib figures                 copy the campaigns' report figures into docs/figures/
  lbib info                    Warp version and devices
  lbib bench WHAT              benchmarks (lbib bench --help lists them)

lbib COMMAND --help describes each command.
Exit codes: 0 done; 1 a campaign run failed; 2 invalid input (scene, campaign, option, output
folder, or an output folder in use by another campaign) or a scene too large for the free memory;
3 the run diverged; 130 interrupted (Ctrl-C; running the same command again resumes)."""


def _campaign_file(path) -> bool:
    """Whether ``path`` reads as a campaign file (a TOML file with a [campaign] table); False for
    anything unreadable (the scene loader then gives its own error)."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, ValueError):
        return False
    return isinstance(data.get("campaign"), dict)


def _not_a_campaign(path, command: str) -> bool:
    """Print the one-line refusal of a campaign file given to ``lbib run``/``lbib check``."""
    if path is not None and _campaign_file(path):
        print(f"error: {path}: this is a campaign: use lbib campaign {path}"
              + (" --dry-run (lists its runs, checks every scene)" if command == "check" else ""),
              file=sys.stderr)
        return True
    return False


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send whatever is printed to stdout (Warp's banner and module-load lines, from Python or
    native code) to stderr meanwhile, so that stdout holds only the command's own output."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
        os.dup2(2, 1)
    except OSError:  # no file descriptors 1 and 2 to swap: Python's own stdout only
        saved = None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


def _cmd_check(args) -> int:
    if _not_a_campaign(args.scene, "check"):
        return 2
    try:
        scene = load_scene(args.scene)
        with _stdout_to_stderr():
            wp.config.log_level = wp.LOG_WARNING  # no banner, no module-load lines (the rest: stderr)

            memory = memory_report(scene, args.device)
            memory.check()  # the memory first: a scene too large is refused for that, before building anything
            preflight(scene)  # what run checks before its first step, checked here too
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    except MemoryLimitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if memory.available is None:
        print(f"note: {memory.estimate.device} is not on this machine: the memory estimate is not compared "
              "with its free memory", file=sys.stderr)
    if args.json:
        print(json.dumps({"scene": scene.resolved(), "effects": scene.effects(), "memory": memory.as_dict()},
                         indent=2, sort_keys=True))
        return 0
    print(json.dumps(scene.resolved(), indent=2, sort_keys=True))
    print("effects: " + ", ".join(scene.effects()))
    print(memory.summary())
    print("\n".join(memory.estimate.lines()))
    return 0


def _cmd_run(args) -> int:
    if args.scene is None and args.restart is None:
        print("error: lbib run needs a scene file or --restart CHECKPOINT.h5", file=sys.stderr)
        return 2
    if _not_a_campaign(args.scene, "run"):
        return 2
    try:
        scene = load_scene(args.scene) if args.scene is not None else None
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2

    wp.config.log_level = wp.LOG_INFO if args.verbose else wp.LOG_WARNING
    try:
        res = run_scene(scene, out_dir=args.out, device=args.device, steps=args.steps,
                        progress=not args.no_progress, restart=args.restart, try_anyway=args.try_anyway)
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    except MemoryError as exc:  # ran out of memory after the start: its partial outputs were removed
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SimulationDiverged as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except OutputFolderError as exc:  # checked before anything is assembled or run
        print(f"error: cannot write the outputs: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output directory that cannot be made or written, a full disk
        print(f"error: cannot write the outputs ({exc.strerror or exc}: {exc.filename or args.out})",
              file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{res.steps} steps in {res.wall_seconds:.1f} s; effects: {', '.join(res.effects)}")
    for name, value in res.observables.items():
        print(f"  {name} = {value}")
    print(f"outputs in {res.directory}" + (f" (HDF5 {res.h5.name}" if res.h5 else "")
          + (f", ParaView {res.pvd.relative_to(res.directory)}" if res.pvd else "")
          + (f", XDMF {res.xdmf.name}" if res.xdmf else "")
          + (f", figure {res.figure.name})" if res.figure else ")"))
    return 0


def _cmd_info(args) -> int:
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    print(f"warp {wp.__version__}")
    for d in wp.get_devices():
        extra = ""
        if d.is_cuda:
            extra = f" ({d.name}, sm_{d.arch}, {d.total_memory / 2**30:.1f} GiB)"
        print(f"  device {d.alias}{extra}")
    print(f"cuda available: {wp.is_cuda_available()}")
    return 0


BENCHES = {
    "fluid": "lbib.bench",  # fluid MLUPS against the copy roofline, the coupled step, its kernels
    "bead": "bead_model.bench",  # the bead capsule step
    "bead-batch": "bead_model.bench_batch",  # batched bead model: bead-steps / s against the batch size
    "watchdog": "lbib.bench_watchdog",  # the run-time watchdog's cost against the step
    "overlap": "lbib.bench_overlap",  # can the particle kernels run beside the fluid kernel
}
"""``lbib bench WHAT``: the benchmark modules, each with ``main(argv)``."""

BENCH_HELP = {
    "fluid": "fluid MLUPS against the copy roofline; the coupled IBM step (--particles: other cells), its kernels",
    "bead": "step time of the bead solver (ring N = 16, capsule N = 642)",
    "bead-batch": "batched bead model: bead-steps / s against the batch size",
    "watchdog": "cost of the run-time watchdog against the step",
    "overlap": "whether the particle kernels run beside the fluid kernel",
}
"""One line per benchmark, for ``lbib bench --help``."""


def _cmd_figures(args) -> int:
    written, missing = refresh(args.runs, args.docs)
    for path in written:
        print(f"wrote {path}")
    for f in missing:
        print(f"not found: {f.paper}: {args.runs}/{f.campaign}/{f.source} (made by: {f.how()})", file=sys.stderr)
    return 0 if written else 2


def _cmd_bench(args) -> int:
    return int(importlib.import_module(BENCHES[args.what]).main(list(args.options)) or 0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lbib", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run one scene and write its outputs",
                       description="Run one scene and write its outputs (run.h5, vtk/series.pvd, trajectory.png) "
                                   "into --out or the scene's output.directory.")
    r.add_argument("scene", nargs="?", help="scene TOML file (optional with --restart: the checkpoint's)")
    r.add_argument("--restart", metavar="CHECKPOINT.h5",
                   help="continue from a checkpoint (checkpoint.h5, last_good_state.h5) to --steps / run.steps")
    r.add_argument("--out", help="output directory (default: the scene's output.directory)")
    r.add_argument("--device", help="cpu, cuda:0 or auto (default: the scene's device)")
    r.add_argument("--steps", type=int, help="override run.steps")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--verbose", action="store_true", help="show Warp's module messages")
    r.add_argument("--try-anyway", action="store_true",
                   help="run even when the scene's estimated memory exceeds the device's free memory "
                        "(lbib check prints the estimate)")
    r.set_defaults(func=_cmd_run)
    c = sub.add_parser("check", help="validate a scene; print it resolved, with its effects",
                       description="Validate a scene file and make every check a run makes before its first "
                                   "step (the memory estimate against the device's free memory among them); "
                                   "print the resolved scene (every default filled in), its effects and "
                                   "its memory estimate, itemised. "
                                   "Exit code 2 if it is invalid. A campaign file is checked with "
                                   "lbib campaign FILE --dry-run.")
    c.add_argument("scene", help="scene TOML file (e.g. scenes/quick.toml; docs/user_guide.md lists the keys)")
    c.add_argument("--json", action="store_true",
                   help='print only JSON on stdout: {"scene": the resolved scene, "effects": [...], '
                        '"memory": the estimate}')
    c.add_argument("--device", help="where the memory estimate is compared: cpu, cuda:0 or auto (default: the "
                                    "scene's device)")
    c.set_defaults(func=_cmd_check)
    fg = sub.add_parser("figures", help="copy the campaigns' report figures into docs/figures/",
                        description="Copy each figure of docs/validation.md from its campaign's output folder "
                                    "(the report writes it there) into docs/figures/; name the ones not found.")
    fg.add_argument("--runs", default="out", help="folder holding the campaigns' output folders (default: out)")
    fg.add_argument("--docs", default="docs/figures", help="destination folder (default: docs/figures)")
    fg.set_defaults(func=_cmd_figures)
    i = sub.add_parser("info", help="Warp version and devices", description="Print Warp's version and its devices.")
    i.set_defaults(func=_cmd_info)
    listing = "\n".join(f"  {name:<11} {BENCH_HELP[name]}" for name in BENCHES)
    b = sub.add_parser("bench", help="benchmarks: fluid, bead, bead-batch, watchdog, overlap",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run one benchmark; it prints a Markdown table and writes it to "
                                   "out/bench/<name>_<device>.md\n(--out FILE to write it elsewhere). "
                                   "The options after WHAT go to the benchmark:\n"
                                   "lbib bench WHAT --help lists them.\n\nbenchmarks:\n" + listing)
    b.add_argument("what", choices=list(BENCHES), metavar="WHAT", help="one of: " + ", ".join(BENCHES))
    b.add_argument("options", nargs=argparse.REMAINDER,
                   help="options of the benchmark (--device D, --out FILE, ...; lbib bench WHAT --help)")
    b.set_defaults(func=_cmd_bench)

    add_cli(sub)

    add_study_cli(sub)

    add_separate_cli(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
