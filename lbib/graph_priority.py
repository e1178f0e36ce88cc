"""Kernel-node priorities in a captured CUDA graph (CUDA driver API through ctypes).

Why: a small kernel launched on a side stream beside a large one waits for the large kernel's
queued thread blocks. A higher stream priority lets the scheduler dispatch its blocks first as soon
as an SM has room, but a CUDA graph runs every node at the priority of the stream it is launched
into unless it is instantiated with ``CUDA_GRAPH_INSTANTIATE_FLAG_USE_NODE_PRIORITY``, and Warp
instantiates its graphs without that flag. :func:`prioritise` sets the priority attribute of the
graph's small kernel nodes (grid of at most ``max_grid`` blocks) and instantiates the graph with the
flag, so that :func:`warp.capture_launch` replays it with those priorities.

Programmatic dependent launch (:func:`programmatic_chain`, sm_90): a kernel node that follows
another normally starts only after the other's last block has finished and its grid has been torn
down, so each launch of a chain pays its predecessor's tail and its own launch. With a programmatic
edge the follower is launched as soon as every block of its predecessor has executed
:func:`grid_launch_dependents` (or exited), and its blocks wait in :func:`grid_dependency_wait` until
the predecessor has completed and its memory is visible. The wait is what keeps it correct: every
kernel behind such an edge must call :func:`grid_dependency_wait` before it reads what its
predecessor wrote or overwrites what it reads. Both are no-ops in a launch without such an edge
and on the CPU.

Reference: CUDA Driver API, ``cuGraphKernelNodeSetAttribute`` with ``CU_LAUNCH_ATTRIBUTE_PRIORITY``
and ``cuGraphInstantiateWithFlags`` (CUDA 12); ``cuGraphAddDependencies_v2`` with
``CU_GRAPH_DEPENDENCY_TYPE_PROGRAMMATIC`` edges (CUDA 12.3); PTX ``griddepcontrol`` (sm_90).
"""
from __future__ import annotations

import ctypes

import warp as wp

_CU_GRAPH_NODE_TYPE_KERNEL = 0
_CU_LAUNCH_ATTRIBUTE_PRIORITY = 8
_FLAG_AUTO_FREE_ON_LAUNCH = 1
_FLAG_USE_NODE_PRIORITY = 8
_DEPENDENCY_TYPE_PROGRAMMATIC = 1
_KERNEL_NODE_PORT_PROGRAMMATIC = 1
_lib = None


@wp.func_native("""
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("griddepcontrol.wait;" ::: "memory");
#endif
""")
def grid_dependency_wait():
    """Device: wait until the grids this launch depends on programmatically have completed and their
    memory is visible (PTX ``griddepcontrol.wait``); a no-op without such a dependency, below sm_90
    and on the CPU. Call it before the first access to a predecessor's data."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("griddepcontrol.launch_dependents;" :::);
#endif
""")
def grid_launch_dependents():
    """Device: let a programmatically dependent launch start once every block of this grid has
    called this (or exited) (PTX ``griddepcontrol.launch_dependents``); a no-op elsewhere."""
    ...


class _EdgeData(ctypes.Structure):
    """CUgraphEdgeData (8 bytes)."""
    _fields_ = [("from_port", ctypes.c_ubyte), ("to_port", ctypes.c_ubyte), ("type", ctypes.c_ubyte),
                ("reserved", ctypes.c_ubyte * 5)]


def _cuda():
    global _lib
    if _lib is None:
        _lib = ctypes.CDLL("libcuda.so.1")
    return _lib


def _ptr(x) -> ctypes.c_void_p:
    return x if isinstance(x, ctypes.c_void_p) else ctypes.c_void_p(x)


def _check(rc: int, what: str) -> None:
    if rc != 0:
        raise RuntimeError(f"{what} failed (CUresult {rc})")


def priority_range(device) -> tuple[int, int]:
    """The device's stream priorities ``(least, greatest)`` (ints; greatest is the most negative)."""
    lo, hi = ctypes.c_int(), ctypes.c_int()
    with wp.get_device(device).context_guard:
        _check(_cuda().cuCtxGetStreamPriorityRange(ctypes.byref(lo), ctypes.byref(hi)), "cuCtxGetStreamPriorityRange")
    return lo.value, hi.value


def kernel_nodes(graph) -> list[tuple[int, int, int]]:
    """``(node handle, CUfunction handle, blocks)`` of every kernel node of a captured
    :class:`warp.Graph` (``graph.graph``)."""
    cu = _cuda()
    n = ctypes.c_size_t(0)
    _check(cu.cuGraphGetNodes(_ptr(graph.graph), None, ctypes.byref(n)), "cuGraphGetNodes")
    nodes = (ctypes.c_void_p * n.value)()
    _check(cu.cuGraphGetNodes(_ptr(graph.graph), nodes, ctypes.byref(n)), "cuGraphGetNodes")
    out = []
    for node in nodes:
        kind = ctypes.c_int(-1)
        _check(cu.cuGraphNodeGetType(ctypes.c_void_p(node), ctypes.byref(kind)), "cuGraphNodeGetType")
        if kind.value != _CU_GRAPH_NODE_TYPE_KERNEL:
            continue
        # CUDA_KERNEL_NODE_PARAMS_v2 (72 bytes): func (8 bytes), gridDim x y z, ...; the same offsets in v1
        params = (ctypes.c_uint32 * 32)()
        get = getattr(cu, "cuGraphKernelNodeGetParams_v2", None) or cu.cuGraphKernelNodeGetParams
        _check(get(ctypes.c_void_p(node), params), "cuGraphKernelNodeGetParams")
        func = int(params[0]) | (int(params[1]) << 32)
        out.append((node, func, int(params[2]) * int(params[3]) * int(params[4])))
    return out


def launch_function(launch) -> int:
    """The CUfunction handle (int) of a recorded CUDA :class:`warp.Launch` (``record_cmd=True``): the
    ``func`` of the kernel nodes a capture of it makes (see :func:`programmatic_chain`'s ``into``)."""
    fn = launch.hooks.forward
    return fn if isinstance(fn, int) else int(ctypes.cast(fn, ctypes.c_void_p).value or 0)


def prioritise(graph, device, max_grid: int, priority: int | None = None) -> int:
    """Give the kernel nodes of ``graph`` (a :class:`warp.Graph` from :class:`warp.ScopedCapture`,
    not yet launched) with at most ``max_grid`` blocks the stream priority ``priority`` (default: the
    device's greatest), instantiate it with node priorities and upload it. Returns the number of
    nodes given the priority. A no-op returning 0 on a CPU device."""
    if max_grid < 1:
        raise ValueError(f"max_grid must be >= 1, got {max_grid}")
    dev = _editable(graph, device, "prioritise")
    if dev is None:
        return 0
    cu = _cuda()
    if priority is None:
        priority = priority_range(dev)[1]
    value = (ctypes.c_int32 * 16)()  # CUlaunchAttributeValue (64 bytes), priority at offset 0
    value[0] = int(priority)
    count = 0
    with dev.context_guard:
        for node, _, blocks in kernel_nodes(graph):
            if blocks <= max_grid:
                _check(cu.cuGraphKernelNodeSetAttribute(ctypes.c_void_p(node), _CU_LAUNCH_ATTRIBUTE_PRIORITY, value),
                       "cuGraphKernelNodeSetAttribute(priority)")
                count += 1
        _instantiate(graph, dev, _FLAG_USE_NODE_PRIORITY)
    return count


def _editable(graph, device, who: str):
    """The CUDA device of a captured, not yet instantiated ``graph``; None on a CPU device (nothing
    to edit); RuntimeError naming ``who`` if Warp has already instantiated it."""
    dev = wp.get_device(device)
    if not dev.is_cuda:
        return None
    if graph.graph_exec is not None:
        raise RuntimeError(f"{who}: the graph is already instantiated (launched); call it right after capture")
    return dev


def graph_edges(graph) -> list[tuple[int, int, int]]:
    """``(from node, to node, dependency type)`` of every edge of a captured :class:`warp.Graph`
    (type 0: full dependency, 1: programmatic)."""
    cu = _cuda()
    n = ctypes.c_size_t(0)
    _check(cu.cuGraphGetEdges_v2(_ptr(graph.graph), None, None, None, ctypes.byref(n)), "cuGraphGetEdges_v2")
    src, dst = (ctypes.c_void_p * n.value)(), (ctypes.c_void_p * n.value)()
    data = (_EdgeData * n.value)()
    _check(cu.cuGraphGetEdges_v2(_ptr(graph.graph), src, dst, data, ctypes.byref(n)), "cuGraphGetEdges_v2")
    return [(src[e], dst[e], int(data[e].type)) for e in range(n.value)]


def _instantiate(graph, dev, flags: int) -> None:
    """Instantiate ``graph`` (a :class:`warp.Graph`) with ``flags`` (plus auto-free on launch), upload
    it to ``dev``'s current stream and hand the executable graph to Warp (inside ``dev``'s context)."""
    cu = _cuda()
    exe = ctypes.c_void_p()
    _check(cu.cuGraphInstantiateWithFlags(ctypes.byref(exe), _ptr(graph.graph),
                                          ctypes.c_ulonglong(_FLAG_AUTO_FREE_ON_LAUNCH | flags)),
           "cuGraphInstantiateWithFlags")
    _check(cu.cuGraphUpload(exe, ctypes.c_void_p(wp.get_stream(dev).cuda_stream)), "cuGraphUpload")
    graph.graph_exec = exe


def programmatic_chain(graph, device, into=None, instantiate: bool = True) -> int:
    """Turn edges between two kernel nodes of ``graph`` (a :class:`warp.Graph` from
    :class:`warp.ScopedCapture`, not yet launched) into programmatic dependencies (see the module
    docstring): every such edge, or with ``into`` (a set of CUfunction handles,
    :func:`launch_function`) only the edges into nodes of those kernels. Every kernel behind a changed
    edge must call :func:`grid_dependency_wait` before touching its predecessors' data. Then, with
    ``instantiate``, instantiate and upload it (False: the caller does, e.g. :func:`prioritise`).
    Returns the number of edges changed; a no-op returning 0 on a CPU device."""
    dev = _editable(graph, device, "programmatic_chain")
    if dev is None:
        return 0
    cu = _cuda()
    with dev.context_guard:
        funcs = {node: func for node, func, _ in kernel_nodes(graph)}
        pick = [(u, v) for u, v, kind in graph_edges(graph)
                if u in funcs and v in funcs and kind != _DEPENDENCY_TYPE_PROGRAMMATIC
                and (into is None or funcs[v] in into)]
        for u, v in pick:
            a, b = ctypes.c_void_p(u), ctypes.c_void_p(v)
            _check(cu.cuGraphRemoveDependencies(_ptr(graph.graph), ctypes.byref(a), ctypes.byref(b), ctypes.c_size_t(1)),
                   "cuGraphRemoveDependencies")
            edge = _EdgeData(_KERNEL_NODE_PORT_PROGRAMMATIC, 0, _DEPENDENCY_TYPE_PROGRAMMATIC)
            _check(cu.cuGraphAddDependencies_v2(_ptr(graph.graph), ctypes.byref(a), ctypes.byref(b), ctypes.byref(edge),
                                                ctypes.c_size_t(1)), "cuGraphAddDependencies_v2(programmatic)")
        if instantiate:
            _instantiate(graph, dev, 0)
    return len(pick)


def replay_pairs(graphs: dict, key, pairs: int, per_graph: int, warm_up, capture, keep=()) -> None:
    """Advance ``pairs`` pairs of steps from CUDA graphs cached in ``graphs`` under ``key`` (the
    solvers' ``run``): on first use, ``warm_up()`` runs one pair eagerly (module loading, recorded
    launches) and ``capture(1)`` captures a graph of one pair; ``capture(per_graph)`` one of
    ``per_graph`` pairs once ``pairs >= per_graph > 1``. Replays ``pairs // per_graph`` of the large
    graph, then the one-pair graph for the rest. ``keep``: objects (the states) that must outlive
    the graphs, stored beside them; more than 4 keys clear the cache. No host synchronisation."""
    entry = graphs.get(key)
    if entry is None:
        if pairs <= 0:
            return
        if len(graphs) >= 4:  # states were replaced: forget stale graphs
            graphs.clear()
        warm_up()
        pairs -= 1
        entry = [capture(1), None, *keep]
        graphs[key] = entry
    if pairs >= per_graph > 1:
        if entry[1] is None:
            entry[1] = capture(per_graph)
        for _ in range(pairs // per_graph):
            wp.capture_launch(entry[1])
        pairs %= per_graph
    for _ in range(pairs):
        wp.capture_launch(entry[0])
