"""Where one campaign run's time goes: the wall time of each Warp kernel, summed over its launches.

    PYTHONPATH=$PWD python3 benchmarks/run_profile.py campaigns/comparison_quick.toml lbm_surface \
        [--device cpu|cuda:0] [--steps 1600] [--index 0] [--out docs/bench/run_profile_cpu.md]

It runs one run of the campaign (variant ``VARIANT``, sweep point ``--index`` of that variant, the
profile of the device) for ``--steps`` steps with the campaign's own measure and writers, and
prints a markdown table: kernel, launches, seconds, milliseconds per launch, share of the run's
stepping time. On the CPU a Warp launch runs its threads before it returns, so the host clock
around each launch is that kernel's time (including its launch overhead, which is what a CPU run
pays). On CUDA launches are asynchronous: the table is then Warp's CUDA activity timer
(``wp.timing_begin``) over the run, whose kernels inside a CUDA graph are not resolved; use the
benchmarks of docs/performance.md for GPU numbers.

The host-clock wrapper replaces ``warp.launch`` and ``Launch.launch`` for the duration of the run
only; a benchmark script, not a part of the package.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

import warp as wp

import warp._src.context as _wctx  # the launch entry points this script wraps

from validation.analysis.vm import measure_run
from validation.campaigns import load_campaign


@contextlib.contextmanager
def host_kernel_clock():
    """Accumulate the host wall time of every kernel launch (CPU: the kernel's run time) into the
    yielded dict ``name -> [launches, seconds]``."""
    acc: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])
    launch, replay = _wctx.launch, _wctx.Launch.launch

    def timed_launch(kernel, *args, **kwargs):
        t0 = time.perf_counter()
        out = launch(kernel, *args, **kwargs)
        if not kwargs.get("record_cmd"):  # recording builds a Launch; its replays are timed below
            e = acc[getattr(kernel, "key", str(kernel))]
            e[0] += 1
            e[1] += time.perf_counter() - t0
        return out

    def timed_replay(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = replay(self, *args, **kwargs)
        e = acc[self.kernel.key]
        e[0] += 1
        e[1] += time.perf_counter() - t0
        return out

    _wctx.launch, wp.launch, _wctx.Launch.launch = timed_launch, timed_launch, timed_replay
    try:
        yield acc
    finally:
        _wctx.launch, wp.launch, _wctx.Launch.launch = launch, launch, replay


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("campaign")
    p.add_argument("variant")
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=1600)
    p.add_argument("--index", type=int, default=0, help="which sweep point of the variant")
    p.add_argument("--out", help="also write the table here")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    kind = "cuda" if args.device.startswith("cuda") else "cpu"
    specs = [s for s in load_campaign(args.campaign).expand(kind) if s.variant == args.variant]
    if not specs:
        raise SystemExit(f"no run of variant {args.variant!r} in {args.campaign}")
    spec = specs[args.index]
    scene = dict(spec.scene, run=dict(spec.scene["run"], steps=args.steps))
    with tempfile.TemporaryDirectory() as tmp:
        if kind == "cpu":
            with host_kernel_clock() as acc:
                t0 = time.perf_counter()
                res = measure_run(scene, Path(tmp) / spec.run_dir.name, args.device)
                total = time.perf_counter() - t0
            rows = {k: tuple(v) for k, v in acc.items()}
        else:
            wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
            t0 = time.perf_counter()
            res = measure_run(scene, Path(tmp) / spec.run_dir.name, args.device)
            total = time.perf_counter() - t0
            rows = {}
            for r in wp.timing_end():
                e = rows.setdefault(r.name, (0, 0.0))
                rows[r.name] = (e[0] + 1, e[1] + r.elapsed / 1e3)
    stepping = float(res["sim_seconds"])
    lines = [f"# Kernel profile of one run: {spec.label} ({args.campaign}, {args.device}, {args.steps} steps)", "",
             f"Command: `python3 benchmarks/run_profile.py {args.campaign} {args.variant} --device {args.device} "
             f"--steps {args.steps} --index {args.index}`. Run {total:.2f} s, of it the stepping loop "
             f"{stepping:.2f} s ({1e3 * stepping / args.steps:.3f} ms per step); kernels "
             f"{sum(v[1] for v in rows.values()):.2f} s.", "",
             "| kernel | launches | s | ms / launch | share of the stepping loop |", "|---|---:|---:|---:|---:|"]
    for name, (n, sec) in sorted(rows.items(), key=lambda kv: -kv[1][1])[:20]:
        lines.append(f"| `{name}` | {n} | {sec:.3f} | {1e3 * sec / n:.3f} | {100 * sec / stepping:.1f} % |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
