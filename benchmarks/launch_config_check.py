"""Time the fluid step and the coupled LBM + IBM step with the default launch configuration.

A check that the launch configuration (:class:`lbib.launch.LaunchConfig`) costs nothing: every solver
is built with its defaults only (``LaunchConfig.for_device`` of the device), so the same file times
any revision of lbib the same way. It times the lbib that Python imports (the table's title names
its folder): to compare two revisions, run it on one warm GPU once per checkout,
``PYTHONPATH=<checkout> python3 benchmarks/launch_config_check.py``, and compare the median
columns (the spread column is the noise of one run).

Cases (lattice units; the lattices of ``lbib bench fluid``):

- fluid: the TRT Poiseuille channel (walls at x = +-nx/2, body force along y) at 256^3 and
  120x100x100, and the BGK channel of the comparison scene (120x100x100), float32 by default;
- coupled: the comparison scene of scenes/fig7_lbm_capsule_{surface,interior}_force.toml (BGK,
  tau = 1, float32, 120x100x100, walls, Poiseuille force for u0 = 0.01, a 642-vertex capsule with
  neo-Hookean, bending and volume terms, 4-point kernel, F_g = -1e-4 on its surface or on the
  enclosed nodes).

Each case: a warm-up ``run`` (module loads, recorded launches, CUDA graph capture), a calibration,
then ``--repeats`` timed calls of ``solver.run(a, b, steps)`` (CUDA graphs on the GPU, ``steps``
even, about ``--seconds`` each), timed with CUDA events (on the CPU a host clock after a device
synchronisation); the table gives microseconds per step (median, min, max over the repeats, and
the spread (max - min) / median) and MLUPS from the median.

On the CPU (``--device cpu``, or ``--quick``) the lattices shrink (32^3, 24x20x22 and a 42-vertex
capsule) and a case takes a few steps: a smoke run of the script, not a measurement.

    PYTHONPATH=$PWD python3 benchmarks/launch_config_check.py                 # cuda:0, about a minute
    PYTHONPATH=$PWD python3 benchmarks/launch_config_check.py --device cpu    # seconds
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import warp as wp

import lbib
from bead_model.particles.model import build_capsule
from lbib.coupled import IBMSolver
from lbib.flows import poiseuille_body_force, poiseuille_profile
from lbib.fluid import FluidModel, FluidSolver, precision_options

COMPARISON_SHAPE = (120, 100, 100)
U0, TAU_COUPLED, F_G = 0.01, 1.0, -1e-4


class Timer:
    """Seconds of the work issued between start() and stop(): CUDA events on a GPU, a host clock
    after a device synchronisation on the CPU."""

    def __init__(self, device):
        self.dev = wp.get_device(device)
        if self.dev.is_cuda:
            self.e0 = wp.Event(self.dev, enable_timing=True)
            self.e1 = wp.Event(self.dev, enable_timing=True)

    def start(self) -> None:
        if self.dev.is_cuda:
            wp.record_event(self.e0)
        else:
            wp.synchronize_device(self.dev)
            self.t0 = time.perf_counter()

    def stop(self) -> float:
        if self.dev.is_cuda:
            wp.record_event(self.e1)
            return wp.get_event_elapsed_time(self.e0, self.e1, synchronize=True) / 1e3
        wp.synchronize_device(self.dev)
        return time.perf_counter() - self.t0


def channel_model(shape, collision: str, precision: str, device, force_field: bool = False,
                  tau: float = 0.8, u0: float | None = None) -> FluidModel:
    """The Poiseuille channel of ``shape`` (walls at x = +-nx/2): body force 1e-6 along y (the fluid
    rows of ``lbib bench fluid``), or the force of centre-line speed ``u0``."""
    nx, ny, nz = shape
    g = 1e-6
    if u0 is not None:
        nu = FluidModel(2, 1, 1, tau, dtype=wp.float64).nu  # the model's own nu(tau)
        g = poiseuille_body_force(u0, nx / 2.0, nu)
    return FluidModel(nx, ny, nz, tau, collision=collision, walls="two", body_force=(0.0, g, 0.0),
                      force_field=force_field, device=str(device), **precision_options(precision))


def fluid_case(shape, collision: str, precision: str, device):
    """(solver, state_a, state_b) of the fluid-only channel, at rest."""
    solver = FluidSolver(channel_model(shape, collision, precision, device))
    a, b = solver.state_pair()
    return solver, a, b


def coupled_case(mode: str, shape, n_vertices: int, device):
    """(solver, state_a, state_b) of the comparison scene with F_g on the capsule's surface or on the
    enclosed nodes ("surface" / "interior"), the fluid at the Poiseuille profile."""
    model = channel_model(shape, "bgk", "float32", device, force_field=True, tau=TAU_COUPLED, u0=U0)
    fs = FluidSolver(model)
    cap = build_capsule(n_vertices, 1.0, shear_modulus=0.001, bending=0.001, volume_modulus=0.01,
                        external_force=(0.0, F_G, 0.0) if mode == "surface" else None, device=str(device))
    s = IBMSolver(fs, cap, delta="peskin", interior_force=(0.0, F_G, 0.0) if mode == "interior" else None)
    nx, ny, nz = shape
    a, b = s.state_pair(cap.reference_positions + np.array([0.25 * nx, 0.5 * ny, 0.5 * nz]))
    prof = np.zeros((nx, 3))
    prof[:, 1] = poiseuille_profile(model.x_coordinates(), U0, nx / 2.0)
    fs.init_equilibrium(a.fluid, u=prof)
    return s, a, b


def time_run(solver, a, b, device, seconds: float, repeats: int, steps: int | None) -> dict:
    """Median, min and max seconds per step over ``repeats`` calls of ``solver.run`` of ``steps``
    steps (None: calibrated to about ``seconds`` per call), after a warm-up call."""
    timer = Timer(device)
    state = [a, b]

    def work(n):
        out = solver.run(state[0], state[1], n)
        if out is not state[0]:
            state.reverse()

    work(4)  # module loads, recorded launches, the graphs of 1 and graph_pairs pairs of steps
    if steps is None:
        timer.start()
        work(32)
        per_step = timer.stop() / 32
        steps = max(16, int(seconds / max(per_step, 1e-9)))
    steps += steps % 2
    work(steps)  # the graph replays of the timed length, once untimed
    times = []
    for _ in range(repeats):
        timer.start()
        work(steps)
        times.append(timer.stop() / steps)
    return {"steps": steps, "median": statistics.median(times), "min": min(times), "max": max(times)}


def describe(launch) -> str:
    """The knobs of a (resolved) launch configuration, or a note where the solver has none."""
    if launch is None:
        return "(no LaunchConfig in this lbib: the solvers' own defaults)"
    return ", ".join(f"{k}={v}" for k, v in vars(launch).items())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--repeats", type=int, default=None, help="timed calls per case, median reported (default 7, cpu 3)")
    p.add_argument("--seconds", type=float, default=0.5, help="target seconds per timed call (calibrated steps)")
    p.add_argument("--steps", type=int, default=None, help="steps per timed call instead of the calibration")
    p.add_argument("--precisions", nargs="+", default=["float32"], choices=["float32", "float64", "float16"],
                   help="precisions of the fluid-only TRT rows")
    p.add_argument("--quick", action="store_true", help="the CPU's small lattices and few steps on any device")
    p.add_argument("--out", default=None, help="also write the table (markdown) to this file")
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(args.device)
    small = args.quick or not dev.is_cuda
    repeats = args.repeats if args.repeats is not None else (3 if small else 7)
    steps = args.steps if args.steps is not None else (4 if small else None)
    if repeats < 1 or (steps is not None and steps < 2):
        p.error(f"--repeats must be >= 1 and --steps >= 2, got --repeats {repeats} --steps {steps}")
    big, comp, n_vertices = ((32, 32, 32), (24, 20, 22), 42) if small else ((256, 256, 256), COMPARISON_SHAPE, 642)
    cases = [(f"fluid TRT {prec}", big, lambda prec=prec: fluid_case(big, "trt", prec, dev)) for prec in args.precisions]
    cases += [(f"fluid TRT {prec}", comp, lambda prec=prec: fluid_case(comp, "trt", prec, dev)) for prec in args.precisions]
    cases += [("fluid BGK float32 (comparison scene, no particle)", comp, lambda: fluid_case(comp, "bgk", "float32", dev)),
              ("coupled, surface force", comp, lambda: coupled_case("surface", comp, n_vertices, dev)),
              ("coupled, interior force", comp, lambda: coupled_case("interior", comp, n_vertices, dev))]
    name = dev.name if dev.is_cuda else "CPU"
    lines = [f"# Launch configuration check on {name} (Warp {wp.__version__}; lbib from "
             f"{os.path.dirname(lbib.__file__)})", ""]
    rows = ["| case | lattice | steps | repeats | us/step median | min | max | spread | MLUPS |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    configs = {}
    for label, shape, build in cases:
        solver, a, b = build()
        configs.setdefault("fluid" if label.startswith("fluid") else "coupled", describe(getattr(solver, "launch", None)))
        r = time_run(solver, a, b, dev, args.seconds, repeats, steps)
        ncell = shape[0] * shape[1] * shape[2]
        us = {k: r[k] * 1e6 for k in ("median", "min", "max")}
        rows.append(f"| {label} | {shape[0]}x{shape[1]}x{shape[2]} | {r['steps']} | {repeats} | {us['median']:.2f} | "
                    f"{us['min']:.2f} | {us['max']:.2f} | {100 * (us['max'] - us['min']) / us['median']:.2f} % | "
                    f"{ncell / us['median']:.0f} |")
        print(rows[-1], flush=True)
        del solver, a, b
    lines += rows + [""] + [f"Launch configuration ({k}): {v}" for k, v in configs.items()]
    text = "\n".join(lines) + "\n"
    print("\n" + text)
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out, "w") as fh:
            fh.write(text)
        print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
