"""``FluidSolver.run`` with x slabs (``slabs = k``): each step is k launches over runs of x planes; on
CUDA slab i of step n + 1 waits only for step n of slab i and its neighbours. That is a scheduling
change: the populations must be bitwise those of the one-launch step, for walls and periodic x,
both node orders, uneven slabs and slabs of one plane. On CUDA (device tool) the same tests check
the stream dependencies themselves, eagerly and inside a captured CUDA graph: a missing wait
(a slab reading planes its neighbour has not written yet, or overwriting planes it still reads)
shows as a difference in the populations.
"""
import numpy as np
import pytest
import warp as wp

from lbib.fluid import FluidModel, FluidSolver, eval_stream_collide

STEPS = 7


def _model(device, walls):
    """A 12x6x5 float32 TRT lattice, body force along y, walls as given (the wall at x = -d moving)."""
    kw = dict(wall_velocity=(0.01, 0.0)) if walls != "none" else {}
    return FluidModel(12, 6, 5, 0.8, collision="trt", walls=walls, body_force=(0.0, 2e-5, 1e-5), dtype=wp.float32,
                      device=device, **kw)


def _start(solver, seed=2):
    """A state pair, the first at equilibrium with a random small velocity field."""
    m = solver.model
    a, b = solver.state_pair()
    u = np.random.default_rng(seed).uniform(-0.02, 0.02, size=(m.nx, m.ny, m.nz, 3))
    solver.init_equilibrium(a, u=u)
    b.f.fill_(float("nan"))  # a node never written would stay NaN
    return a, b


def _run(solver, steps=STEPS, graph=False):
    a, b = _start(solver)
    if graph:
        solver.run(a, b, 2)  # record the launches, load the module outside the capture
        a, b = _start(solver)
        with wp.ScopedCapture(device=solver.model.device) as cap:
            last, _ = solver.run(a, b, steps)
        wp.capture_launch(cap.graph)
    else:
        last, _ = solver.run(a, b, steps)
    wp.synchronize_device(solver.model.device)
    return last.f.numpy().copy(), last.step


@pytest.mark.parametrize("walls", ["two", "one", "none"])
@pytest.mark.parametrize("sweep", ["alternate", "forward"])
def test_slabs_give_bitwise_the_populations_of_one_launch(device, walls, sweep):
    """7 steps with 1, 2, 3, 5 (uneven: planes 2/2/3/2/3) and 12 slabs (one plane each): the same
    populations bit for bit, all finite; the step counter advances by 7."""
    model = _model(device, walls)
    ref, n_ref = _run(FluidSolver(model, sweep=sweep, slabs=1))
    assert np.all(np.isfinite(ref)) and n_ref == STEPS
    for k in (2, 3, 5, 12):
        got, n = _run(FluidSolver(model, sweep=sweep, slabs=k))
        assert n == STEPS
        assert np.array_equal(got, ref), (k, np.argwhere(got != ref)[:3])


@pytest.mark.parametrize("walls", ["two", "none"])
def test_slabs_inside_a_captured_graph(device, walls):
    """On CUDA the slab streams fork from and join into the capturing stream, so a captured run
    replays to the populations of one launch per step (on the CPU: the eager run)."""
    model = _model(device, walls)
    ref, _ = _run(FluidSolver(model, slabs=1))
    cuda = wp.get_device(device).is_cuda
    for k in (3, 4):
        got, _ = _run(FluidSolver(model, slabs=k), graph=cuda)
        assert np.array_equal(got, ref), k


def test_a_slab_launch_writes_its_planes_only(device):
    """One launch of the slab (x0 = 10, 4 planes) of the periodic lattice: planes 10, 11, 0, 1 (across
    the seam) equal the full launch's, every other plane keeps the NaN it was filled with."""
    model = _model(device, "none")
    solver = FluidSolver(model)
    a, b = _start(solver)
    eval_stream_collide(model, a, b, sweep="forward")
    full = b.f.numpy().reshape(19, 12, 6, 5).copy()
    b.f.fill_(float("nan"))
    eval_stream_collide(model, a, b, sweep="forward", slab=(10, 4))
    part = b.f.numpy().reshape(19, 12, 6, 5)
    planes = [10, 11, 0, 1]
    assert np.array_equal(part[:, planes], full[:, planes]) and np.all(np.isfinite(full))
    assert np.all(np.isnan(np.delete(part, planes, axis=1)))


def test_slab_layout_and_neighbours():
    """Slabs tile x in order; a slab's neighbours are the slabs of the planes beside it (none across
    a wall, wrapped when x is periodic; with two periodic slabs each is the other's only one)."""
    walled = FluidSolver(_model("cpu", "two"), slabs=3)
    assert walled.slab_bounds() == [(0, 4), (4, 4), (8, 4)]
    assert walled.slab_neighbours() == [(1,), (0, 2), (1,)]
    periodic = FluidSolver(_model("cpu", "none"), slabs=3)
    assert periodic.slab_neighbours() == [(1, 2), (0, 2), (0, 1)]
    assert FluidSolver(_model("cpu", "none"), slabs=2).slab_neighbours() == [(1,), (0,)]
    bounds = FluidSolver(_model("cpu", "one"), slabs=5).slab_bounds()
    assert [p for _, p in bounds] == [2, 2, 3, 2, 3] and sum(p for _, p in bounds) == 12
    assert all(x0 + p == x1 for (x0, p), (x1, _) in zip(bounds, bounds[1:]))


@pytest.mark.parametrize("bad", [0, 13, True, 2.0, "2"])
def test_bad_slab_counts_are_refused(bad):
    with pytest.raises(ValueError, match="slabs"):
        FluidSolver(_model("cpu", "two"), slabs=bad)


def test_bad_run_arguments_are_refused():
    model = _model("cpu", "two")
    solver = FluidSolver(model, slabs=2)
    a, b = solver.state_pair()
    with pytest.raises(ValueError, match="steps"):
        solver.run(a, b, -1)
    with pytest.raises(ValueError, match="different population array"):
        solver.run(a, a, 2)
    with pytest.raises(ValueError, match="slab"):
        eval_stream_collide(model, a, b, slab=(12, 1))
    with pytest.raises(ValueError, match="slab"):
        eval_stream_collide(model, a, b, slab=(0, 0))
