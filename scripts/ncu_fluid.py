"""Drive the fluid step alone for Nsight Compute: is the float32 kernel bound by its instructions
as well as by memory? Needs a CUDA device (cuda:0 by default).

``python3 scripts/ncu_fluid.py [--shape 120x100x100] [--precision float32] [--steps 8]`` builds the
benchmark's TRT Poiseuille channel (:func:`lbib.bench.run_fluid_benchmark`'s scene) on cuda:0 and
runs ``steps`` plain launches of the stream-collide kernel (no graph), then prints the lbib it
imported (so that a profile of another checkout, put first on PYTHONPATH, says which code it
profiled). Under ncu, e.g.

    ncu --clock-control none -k regex:stream_collide --launch-skip 4 --launch-count 2 \\
        --section SpeedOfLight --section Occupancy --section WarpStateStats --section LaunchStats \\
        --metrics smsp__inst_executed.sum,dram__bytes_read.sum,dram__bytes_write.sum \\
        python3 scripts/ncu_fluid.py --shape 120x100x100
"""
import argparse

import warp as wp


def main(argv=None) -> int:
    import lbib
    from lbib.fluid import FluidModel, FluidSolver, precision_options

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", default="120x100x100", help="NXxNYxNZ (nx even)")
    p.add_argument("--precision", default="float32", choices=("float16", "float32", "float64"))
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--device", default="cuda:0")
    a = p.parse_args(argv)
    shape = tuple(int(v) for v in a.shape.lower().split("x"))
    model = FluidModel(*shape, 0.8, collision="trt", walls="two", body_force=(0.0, 1e-6, 0.0),
                       device=a.device, **precision_options(a.precision))
    solver = FluidSolver(model)
    s, t = solver.state_pair()
    for _ in range(int(a.steps)):
        solver.step(s, t)
        s, t = t, s
    wp.synchronize_device(a.device)
    print(f"ncu_fluid: {a.shape} {a.precision}, {a.steps} steps, lbib from {lbib.__file__}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
