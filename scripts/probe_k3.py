"""Where does the fluid kernel's IBM mode (K3 of the fused coupled step) spend its extra time?
``python3 scripts/probe_k3.py [--device cuda:0]``: times, as CUDA graphs of 16 ping-pong steps on the
comparison lattice, the plain stream-collide kernel (no force field), the same with the dense force
field, K3 as the fused step records it, K3 with its box lookup after the pull loads instead of
before them, and K3 with a box that holds no node (only the per-node lookup is left)."""
import argparse

import warp as wp

from lbib.bench import COMPARISON_SHAPE, _median_seconds, comparison_scene, device_name
from lbib.fluid import FluidModel, FluidSolver, record_ibm_stream_collide


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--reps", type=int, default=16)
    args = p.parse_args(argv)
    wp.init()
    dev = wp.get_device(args.device)
    shape = COMPARISON_SHAPE if dev.is_cuda else (40, 28, 28)
    s, a, b = comparison_scene("surface", dev, shape, 642 if dev.is_cuda else 162, fused=True, use_graph=False)
    s.run(a, b, 2)
    plans = [entry[0] for entry in s._plans.values()]
    st = s._fused
    fm = s.fluid.model

    def k3(si, so, late=False, boxinfo=None):
        return record_ibm_stream_collide(fm, si.fluid, so.fluid, st.box_force, st.u_box,
                                         st.boxinfo if boxinfo is None else boxinfo, st.box,
                                         counter=st._counter, block_dim=s.fluid.block_dim, lean=True,
                                         sweep=s.fluid.sweep)

    empty = wp.array([wp.vec4i(-(1 << 20), 0, 0, 0)] * 3, dtype=wp.vec4i, device=dev)  # no node inside, no prev box
    pairs = {
        "K3 as recorded (box lookup before the pull)": [plans[0][2], plans[1][2]],
        "K3, box lookup after the pull": [record_ibm_stream_collide(
            fm, x.fluid, y.fluid, st.box_force, st.u_box, st.boxinfo, st.box, counter=st._counter,
            block_dim=s.fluid.block_dim, lean=True, sweep=s.fluid.sweep, ibm_late=True) for x, y in ((a, b), (b, a))],
        "K3, empty box (lookup only)": [k3(x, y, boxinfo=empty) for x, y in ((a, b), (b, a))],
    }
    nx, ny, nz = shape
    for label, field in (("plain, no force field", False), ("plain, dense force field", True)):
        model = FluidModel(nx, ny, nz, 1.0, collision="bgk", walls="two", body_force=fm.body_force,
                           force_field=field, dtype=wp.float32, device=str(dev))
        solver = FluidSolver(model)
        x, y = solver.state_pair()
        solver.step(x, y)
        solver.step(y, x)
        pairs[label] = [lambda solver=solver, x=x, y=y: solver.step(x, y),
                        lambda solver=solver, x=x, y=y: solver.step(y, x)]
    print(f"# K3 variants on {device_name(dev)}, {shape[0]}x{shape[1]}x{shape[2]}, {args.reps} steps per graph\n")
    print("| variant | us per step |\n|---|---:|")
    for label, (fwd, bwd) in pairs.items():
        def issue(n, fwd=fwd, bwd=bwd):
            f = fwd if n % 2 == 0 else bwd
            f() if callable(f) else f.launch()

        def work():
            for n in range(args.reps):
                issue(n)
        if dev.is_cuda:
            work()
            with wp.ScopedCapture(device=dev) as cap:
                work()
            graph = cap.graph
            sec = _median_seconds(dev, lambda: wp.capture_launch(graph), 20, 5)
            us = sec / (20 * args.reps) * 1e6
        else:
            sec = _median_seconds(dev, work, 2, 1)
            us = sec / (2 * args.reps) * 1e6
        print(f"| {label} | {us:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
