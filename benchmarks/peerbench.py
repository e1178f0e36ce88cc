"""What benchmarks/lbmpy_bench.py and xlb_bench.py share: the table, the child process under a
time limit, timing, the shear-wave check, the command line.

Each bench describes its peer with a ``Peer`` (name, header, cases, the columns of a FAILED row) and
calls ``main``. ``main`` parses the shared arguments (the bench adds its own between --shapes and
--graph-steps) and either runs the benchmark (``--child``) or supervises it: ``supervise`` starts the
bench script again as a child process with ``--child --results FILE``, stops it after ``--seconds``
and writes a row for every planned case, the child's own row where it wrote one, else a FAILED row
with the reason (import error, time limit and the stage it was in, crash). The child reports
through a ``Reporter`` (JSON lines in FILE, the markdown table rewritten after each row).

The parent process needs nothing beyond the standard library (no numpy, cupy, warp, lbmpy or xlb).
The benches import this module from their own folder (``python3 benchmarks/xxx_bench.py``).
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import traceback

BYTES_PER_CELL = 152  # 19 loads + 19 stores of float32 per cell and step (lbib's count)
TAU = 0.8
OMEGA = 1.0 / TAU
COLUMNS = ("peer", "version", "device", "lattice", "precision", "collision", "block / launch", "steps timed",
           "MLUPS", "GB/s (152 B/cell)", "note")
SHEAR_SHAPE = (32, 32, 32)  # the shear-wave check's lattice


# ------------------------------------------------------------------------------------------------
# the peer, the table
# ------------------------------------------------------------------------------------------------
class Peer:
    """What the shared code needs to know of one peer's bench.

    name: the "peer" column, the ``[name]`` prefix of the child's lines, the results file's prefix;
    script: the bench's ``__file__`` (the child runs it again with ``--child``);
    header(args): the markdown file's lines above the table (``header_lines`` builds them);
    plan(args): the cases in the order the child runs them, dicts with ``key`` and ``shape``;
    failed_row(args, case): the peer's columns (launch, collision) of the FAILED row of a case that
    the child did not report; collision: the collision column of a row without one;
    console_rule: whether the table printed at the end has the ``|---|`` line and a blank line
    before the notes (the markdown file always has the rule)."""

    def __init__(self, name, script, header, plan, failed_row, collision="", console_rule=True):
        self.name, self.script, self.header, self.plan = name, script, header, plan
        self.failed_row, self.collision, self.console_rule = failed_row, collision, console_rule

    def row_cells(self, row: dict) -> list[str]:
        mlups = row.get("mlups")
        return [row.get("peer", self.name), row.get("version", ""), row.get("device", ""), row.get("lattice", ""),
                row.get("precision", "float32"), row.get("collision", self.collision), row.get("launch", ""),
                str(row.get("steps", "")) if row.get("steps") else "-",
                f"{mlups:.1f}" if isinstance(mlups, (int, float)) else "-",
                f"{row['gbs']:.1f}" if isinstance(row.get("gbs"), (int, float)) else "-",
                row.get("note", "").replace("|", "/").replace("\n", " ")]

    def md_row(self, row: dict) -> str:
        return "| " + " | ".join(self.row_cells(row)) + " |"

    def write_table(self, path, header_lines, rows, extra_lines=()):
        if not path:
            return
        text = "\n".join(header_lines) + "\n\n" + table_head() + "\n"
        text += "\n".join(self.md_row(r) for r in rows) + "\n"
        if extra_lines:
            text += "\n" + "\n".join(extra_lines) + "\n"
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)


def table_head() -> str:
    return "| " + " | ".join(COLUMNS) + " |\n" + "|" + "---|" * len(COLUMNS)


def header_lines(args, title: str, what: str, events: str, after: str = "") -> list[str]:
    """Title, the date / command / host line, and a line on what is timed and how (``measure``)."""
    return [title, "",
            f"Date: {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}; command: "
            f"`python3 {' '.join(sys.argv)}`; host {platform.node()}, Python {platform.python_version()}.",
            f"{what}; MLUPS = median of {args.repeats} repeats after warm-up and calibration, {events} events "
            f"(host clock on the CPU).{after}"]


def parse_shape(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise argparse.ArgumentTypeError(f"lattice must be NXxNYxNZ, got {text!r}")
    return tuple(int(p) for p in parts)


def label(shape) -> str:
    nx, ny, nz = shape
    return f"{nx}^3" if nx == ny == nz else f"{nx}x{ny}x{nz}"


def is_cuda(device: str) -> bool:
    return device.startswith("cuda")


# ------------------------------------------------------------------------------------------------
# supervision (parent process)
# ------------------------------------------------------------------------------------------------
def read_events(path) -> list[dict]:
    events = []
    try:
        with open(path) as fh:
            for line in fh:
                line = line.strip()
                if line:
                    try:
                        events.append(json.loads(line))
                    except json.JSONDecodeError:
                        pass
    except OSError:
        pass
    return events


def supervise(peer: Peer, args, argv) -> int:
    """Run the benchmark in a child process, stop it after ``args.seconds``, write every row."""
    fd, results = tempfile.mkstemp(prefix=f"{peer.name.lower()}_bench_", suffix=".jsonl")
    os.close(fd)
    cmd = [sys.executable, os.path.abspath(peer.script), *argv, "--child", "--results", results]
    t0 = time.time()
    proc = subprocess.Popen(cmd, start_new_session=True)
    reason_all = None
    try:
        rc = proc.wait(timeout=args.seconds)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            proc.kill()
        proc.wait()
        rc, reason_all = None, f"time limit: stopped after {args.seconds:.0f} s"
    except KeyboardInterrupt:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        rc, reason_all = None, "interrupted"
    events = read_events(results)
    os.unlink(results)
    rows = {e["key"]: e for e in events if e.get("kind") == "row"}
    info = [e for e in events if e.get("kind") == "info"]
    fatal = [e for e in events if e.get("kind") == "fatal"]
    stages = [e for e in events if e.get("kind") == "stage"]
    version = next((e.get("version") for e in info if e.get("version")), "")
    device_name = next((e.get("device_name") for e in info if e.get("device_name")), args.device)
    if reason_all is None and rc not in (0, None):
        reason_all = f"benchmark process ended with status {rc}" + (" (killed by a signal)" if rc < 0 else "")
    if fatal:
        reason_all = fatal[-1]["reason"]
    out_rows = []
    for case in peer.plan(args):
        if case["key"] in rows:
            out_rows.append(rows[case["key"]])
            continue
        why = reason_all or "not run"
        if stages and reason_all and not fatal:
            why += f" (during: {stages[-1]['stage']})"
        out_rows.append(dict(peer=peer.name, version=version, device=device_name, lattice=label(case["shape"]),
                             **peer.failed_row(args, case), note="FAILED: " + why))
    extra = [e["text"] for e in info if e.get("text")]
    extra.append(f"Wall time of the {peer.name} benchmark: {time.time() - t0:.0f} s (limit {args.seconds:.0f} s).")
    peer.write_table(args.out, peer.header(args), out_rows, extra)
    print(f"\n## {peer.name} results ({args.device})\n")
    print(table_head() if peer.console_rule else "| " + " | ".join(COLUMNS) + " |")
    for r in out_rows:
        print(peer.md_row(r))
    if peer.console_rule:
        print()
    for line in extra:
        print(line)
    if args.out:
        print(f"written {args.out}")
    return 0 if all(isinstance(r.get("mlups"), (int, float)) for r in out_rows) else 1


# ------------------------------------------------------------------------------------------------
# the benchmark itself (child process)
# ------------------------------------------------------------------------------------------------
class Reporter:
    """The child's events (JSON lines in ``path``, read by ``supervise``) and its markdown table."""

    def __init__(self, peer: Peer, path, args):
        self.peer, self.path, self.args, self.rows, self.extra = peer, path, args, [], []

    def emit(self, **event):
        with open(self.path, "a") as fh:
            fh.write(json.dumps(event, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def fatal(self, reason):
        """Nothing can run: every case gets ``reason``."""
        self.emit(kind="fatal", reason=reason)

    def stage(self, text):
        print(f"[{self.peer.name}] {text}", flush=True)
        self.emit(kind="stage", stage=text)

    def info(self, text=None, **kw):
        if text:
            print(f"[{self.peer.name}] {text}", flush=True)
            self.extra.append(text)
        self.emit(kind="info", text=text, **kw)

    def row(self, key, **row):
        row.setdefault("peer", self.peer.name)
        self.rows.append(row)
        print(self.peer.md_row(row), flush=True)
        self.emit(kind="row", key=key, **row)
        self.peer.write_table(self.args.out, self.peer.header(self.args), self.rows, self.extra)


def deadline_of(args) -> float:
    """When the child stops starting cases and shortens repeats: 5 s before the parent's limit."""
    return time.time() + max(1.0, args.seconds - 5.0)


def failure_note(exc: Exception) -> str:
    return f"FAILED: {type(exc).__name__}: {' '.join(str(exc).split())}"[:400]


def run_cases(rep: Reporter, args, deadline: float, fields, body, cleanup=None):
    """Each case of ``rep.peer.plan(args)``: ``body(case, fields(case))`` writes its row; a case reached
    after ``deadline``, and one whose body raises, gets a FAILED row of ``fields(case)`` with the
    reason. ``cleanup()`` runs after each case that was started."""
    for case in rep.peer.plan(args):
        common = fields(case)
        if time.time() > deadline:
            rep.row(case["key"], **common, note=f"FAILED: time limit ({args.seconds:.0f} s) reached before this case")
            continue
        try:
            body(case, common)
        except Exception as exc:  # noqa: BLE001 - the reason is the result
            traceback.print_exc()
            rep.row(case["key"], **common, note=failure_note(exc))
        finally:
            if cleanup is not None:
                cleanup()


class Clock:
    """Seconds of the work issued by ``calls`` calls: device events where ``events`` is set (``start``
    records the first, ``stop`` the second and returns the milliseconds between them), else a host
    clock between two ``sync`` calls."""

    events = False

    def sync(self):
        pass

    def start(self):
        raise NotImplementedError

    def stop(self) -> float:
        raise NotImplementedError

    def seconds(self, work, calls: int) -> float:
        if self.events:
            self.start()
            for _ in range(calls):
                work()
            return self.stop() / 1e3
        self.sync()
        t0 = time.perf_counter()
        for _ in range(calls):
            work()
        self.sync()
        return time.perf_counter() - t0


def measure(clock: Clock, work, target: float, repeats: int, deadline: float):
    """Warm-up, calibration to ``target`` seconds per repeat, median of ``repeats`` repeats (fewer calls
    per repeat where the time left before ``deadline`` would not hold them)."""
    work()
    clock.sync()
    calls = 1
    while True:
        t = clock.seconds(work, calls)
        if t >= 0.1 * target or calls >= 1 << 16:
            break
        calls *= 4
    per_call = max(t / calls, 1e-9)
    calls = max(1, min(1 << 16, int(target / per_call)))
    left = deadline - time.time()
    if repeats * calls * per_call > 0.8 * left:
        calls = max(1, int(0.8 * left / (repeats * per_call)))
    times = [clock.seconds(work, calls) for _ in range(repeats)]
    return calls, statistics.median(times), times


def rates(shape, calls: int, steps_per_call: int, sec: float, times) -> tuple[dict, str]:
    """The steps / MLUPS / GB/s columns of a measurement, and its note's head (us/step, the repeats' spread)."""
    cells = shape[0] * shape[1] * shape[2]
    steps = calls * steps_per_call
    mlups = cells * steps / sec / 1e6
    spread = (max(times) - min(times)) / sec if sec > 0 else 0.0
    return (dict(steps=steps, mlups=mlups, gbs=mlups * 1e6 * BYTES_PER_CELL / 1e9),
            f"{1e6 * sec / steps:.1f} us/step; repeats spread {100 * spread:.1f} %")


def mass_note(m0: float, m1: float, of: str = "") -> str:
    return f"mass change {m1 - m0:+.1e}{of}{'' if math.isfinite(m1) else ' NON-FINITE'}"


def cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_name() -> str:
    return "CPU " + (cpu_model() or platform.machine())


def sine_mode(xp, prof, ny: int) -> float:
    """Amplitude of the sin(2 pi y / ny) mode of a profile over y = 0..ny-1."""
    s = xp.sin(2.0 * math.pi * xp.arange(ny) / ny)
    return float((prof * s).sum() * 2.0 / ny)


def shear_check(rep: Reporter, what: str, check, step_pair, sync, amplitude, mass, mass_tolerance, mass_of,
                context=None) -> bool:
    """Decay of a shear wave on SHEAR_SHAPE, set up by the caller: 10 step pairs, the amplitude, 100
    timed pairs, the amplitude again; PASS where the decay rate is within 2 % of nu k^2 and the mass
    moved less than ``mass_tolerance(m0)``. ``context`` (a stream, say) holds the steps and the first
    amplitude; ``mass_of(m0)`` says what the mass change is of. Reported through ``rep.info``."""
    m0 = mass()
    with context if context is not None else contextlib.nullcontext():
        for _ in range(10):
            step_pair()
        sync()
        a1 = amplitude()
        s0 = time.perf_counter()
        for _ in range(100):
            step_pair()
        sync()
        wall = time.perf_counter() - s0
    a2 = amplitude()
    m1 = mass()
    nu = (1.0 / OMEGA - 0.5) / 3.0
    k = 2.0 * math.pi / SHEAR_SHAPE[1]
    rate = math.log(a1 / a2) / 200.0 if a1 > 0 and a2 > 0 else float("nan")
    rel = rate / (nu * k * k) - 1.0
    ok = abs(rel) < 0.02 and abs(m1 - m0) < mass_tolerance(m0) and math.isfinite(m1)
    text = (f"shear-wave check {what} ({label(SHEAR_SHAPE)}, omega = {OMEGA:g}, steps 20..220): "
            f"decay rate / (nu k^2) - 1 = {rel:+.2e}, mass change {m1 - m0:+.2e} (of {mass_of(m0)}); "
            f"200 steps in {wall:.3f} s host wall -> {'PASS' if ok else 'FAIL'}")
    rep.info(text, check=check, ok=ok, rel=rel)
    return ok


# ------------------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------------------
def main(peer: Peer, argv, description: str, child_main, add_arguments=None, finish_arguments=None) -> int:
    """The shared arguments, ``add_arguments(parser)`` between --shapes and --graph-steps, the shared
    defaults (``finish_arguments(args)`` first); the child's run or the supervision of one."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--device", default="cpu", help="cpu or cuda:N")
    p.add_argument("--shapes", type=parse_shape, nargs="+", default=None,
                   help="lattices NXxNYxNZ (default 256x256x256 120x100x100 on cuda, 32x32x32 on cpu)")
    if add_arguments is not None:
        add_arguments(p)
    p.add_argument("--graph-steps", type=int, default=16, help="steps per graph (and per timed call), even")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats (default 5 on cuda, 3 on cpu)")
    p.add_argument("--case-seconds", type=float, default=None, help="seconds per repeat (default 0.3 cuda, 0.5 cpu)")
    p.add_argument("--no-check", dest="check", action="store_false", help="skip the shear-wave check")
    p.add_argument("--seconds", type=float, default=120.0, help="time limit of the whole benchmark")
    p.add_argument("--out", default=None, help="markdown output")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--results", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    cuda = is_cuda(args.device)
    if args.shapes is None:
        args.shapes = [(256, 256, 256), (120, 100, 100)] if cuda else [(32, 32, 32)]
    if finish_arguments is not None:
        finish_arguments(args)
    if args.repeats is None:
        args.repeats = 5 if cuda else 3
    if args.case_seconds is None:
        args.case_seconds = 0.3 if cuda else 0.5
    args.graph_steps = max(2, args.graph_steps + args.graph_steps % 2)
    if args.child:
        return child_main(args)
    return supervise(peer, args, argv)
