"""lbib.graph_priority: kernel-node priorities of a captured graph change when blocks start, not
what the graph computes."""
import numpy as np
import pytest
import warp as wp

from lbib import graph_priority as gp
from lbib.graph_priority import prioritise


@wp.kernel(enable_backward=False)
def _axpy(x: wp.array(dtype=wp.float32), y: wp.array(dtype=wp.float32)):
    i = wp.tid()
    y[i] = y[i] * 0.5 + x[i]


def test_refuses_a_bad_grid_limit():
    with pytest.raises(ValueError, match="max_grid"):
        prioritise(None, "cpu", max_grid=0)


def test_cpu_is_a_no_op():
    assert prioritise(None, "cpu", max_grid=10) == 0


@pytest.mark.gpu
@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
def test_prioritised_graph_computes_the_same_on_cuda():
    """A graph of a small kernel (given the priority) and a large one (not), on two streams, gives
    bitwise the result of the same graph without priorities."""
    dev = wp.get_device("cuda:0")
    results = []
    for use in (False, True):
        x_small = wp.array(np.arange(64, dtype=np.float32), device=dev)
        y_small = wp.zeros(64, dtype=wp.float32, device=dev)
        x_big = wp.array(np.linspace(0, 1, 1 << 20, dtype=np.float32), device=dev)
        y_big = wp.zeros(1 << 20, dtype=wp.float32, device=dev)
        side = wp.Stream(dev)
        with wp.ScopedCapture(device=dev) as cap:
            main = wp.get_stream(dev)
            side.wait_stream(main)
            for _ in range(4):
                wp.launch(_axpy, dim=64, inputs=[x_small, y_small], device=dev, stream=side)
            wp.launch(_axpy, dim=1 << 20, inputs=[x_big, y_big], device=dev)
            main.wait_stream(side)
        if use:
            assert prioritise(cap.graph, dev, max_grid=16) == 4  # the four 1-block launches
        for _ in range(3):
            wp.capture_launch(cap.graph)
        wp.synchronize_device(dev)
        results.append((y_small.numpy(), y_big.numpy()))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    expect = np.zeros(64, dtype=np.float32)
    for _ in range(12):
        expect = expect * np.float32(0.5) + np.arange(64, dtype=np.float32)
    np.testing.assert_array_equal(results[1][0], expect)


def test_replay_pairs_advances_exactly_the_requested_steps(monkeypatch):
    """The solvers' graph cache (``replay_pairs``, CUDA-only in use): with replays counted instead of
    launched, every call advances exactly ``pairs`` pairs of steps (the first call's eager warm-up
    pair included), captures each graph once, and a fifth key clears the cache."""
    replayed = []
    monkeypatch.setattr(gp.wp, "capture_launch", lambda graph: replayed.append(graph))
    graphs, captured, warm = {}, [], []

    def capture(k):
        captured.append(k)
        return k  # the "graph" of k pairs

    for key, pairs in [("a", 1), ("a", 20), ("a", 7), ("b", 16), ("b", 3)]:
        replayed.clear()
        before = len(warm)
        gp.replay_pairs(graphs, key, pairs, 8, lambda: warm.append(1), capture, keep=("state",))
        assert (len(warm) - before) + sum(replayed) == pairs, (key, pairs)
    assert captured == [1, 8, 1, 8] and len(warm) == 2 and graphs["a"][2:] == ["state"]
    gp.replay_pairs(graphs, "c", 0, 8, lambda: warm.append(1), capture)
    assert "c" not in graphs and len(warm) == 2  # nothing to run: nothing captured
    for key in "cdef":
        gp.replay_pairs(graphs, key, 1, 8, lambda: None, capture)
    assert set(graphs) == {"e", "f"}  # a, b, c, d; the fifth key (e) found four and cleared them
