"""Command line: ``lbib run SCENE``, ``lbib check SCENE``, ``lbib campaign FILE``, ``lbib study NAME``,
``lbib separate A.toml B.toml``, ``lbib info``, ``lbib bench fluid|bead|bead-batch|watchdog|overlap``.

Also reachable as ``python3 -m validation ...`` (no console-script shim needed).
"""
from __future__ import annotations

import argparse
import json
import sys


def _cmd_check(args) -> int:
    from .scene import SceneError, load_scene

    try:
        scene = load_scene(args.scene)
        from .sims import preflight

        preflight(scene)  # what run checks before its first step, checked here too
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(json.dumps(scene.resolved(), indent=2, sort_keys=True))
    print("effects: " + ", ".join(scene.effects()))
    return 0


def _cmd_run(args) -> int:
    from .runner import SimulationDiverged, run_scene
    from .scene import SceneError, load_scene

    if args.scene is None and args.restart is None:
        print("error: lbib run needs a scene file or --restart CHECKPOINT.h5", file=sys.stderr)
        return 2
    try:
        scene = load_scene(args.scene) if args.scene is not None else None
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    import warp as wp

    wp.config.log_level = wp.LOG_INFO if args.verbose else wp.LOG_WARNING
    try:
        res = run_scene(scene, out_dir=args.out, device=args.device, steps=args.steps,
                        progress=not args.no_progress, restart=args.restart)
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    except SimulationDiverged as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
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
          + (f", figure {res.figure.name})" if res.figure else ")"))
    return 0


def _cmd_info(args) -> int:
    import warp as wp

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


def _cmd_bench(args) -> int:
    import importlib

    return int(importlib.import_module(BENCHES[args.what]).main(list(args.options)) or 0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lbib", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one scene and write its outputs")
    r.add_argument("scene", nargs="?", help="scene TOML file (optional with --restart: the checkpoint's)")
    r.add_argument("--restart", metavar="CHECKPOINT.h5",
                   help="continue from a checkpoint (checkpoint.h5, last_good_state.h5) to --steps / run.steps")
    r.add_argument("--out", help="output directory (default: the scene's output.directory)")
    r.add_argument("--device", help="cpu, cuda:0 or auto (default: the scene's device)")
    r.add_argument("--steps", type=int, help="override run.steps")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--verbose", action="store_true", help="show Warp's module messages")
    r.set_defaults(func=_cmd_run)
    c = sub.add_parser("check", help="validate a scene; print it resolved, with its effects")
    c.add_argument("scene")
    c.set_defaults(func=_cmd_check)
    i = sub.add_parser("info", help="Warp version and devices")
    i.set_defaults(func=_cmd_info)
    b = sub.add_parser("bench", help="benchmarks: fluid (MLUPS, roofline), bead (step time), bead-batch (batched "
                                     "bead-steps / s), watchdog (its "
                                     "cost), overlap (particle kernels beside the fluid); options are passed "
                                     "on (--device D, --out FILE, ...)")
    b.add_argument("what", choices=list(BENCHES))
    b.add_argument("options", nargs=argparse.REMAINDER, help="options of the module (python -m <module> --help)")
    b.set_defaults(func=_cmd_bench)
    from .campaigns import add_cli  # light import: no Warp, no solver code

    add_cli(sub)
    from .study import add_cli as add_study_cli

    add_study_cli(sub)
    from .separate import add_cli as add_separate_cli

    add_separate_cli(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
