"""Kernel-node priorities in a captured CUDA graph (CUDA driver API through ctypes).

Why: a small kernel launched on a side stream beside a large one waits for the large kernel's
queued thread blocks. A higher stream priority lets the scheduler dispatch its blocks first as soon
as an SM has room, but a CUDA graph runs every node at the priority of the stream it is launched
into unless it is instantiated with ``CUDA_GRAPH_INSTANTIATE_FLAG_USE_NODE_PRIORITY``, and Warp
instantiates its graphs without that flag. :func:`prioritise` sets the priority attribute of the
graph's small kernel nodes (grid of at most ``max_grid`` blocks) and instantiates the graph with the
flag, so that :func:`warp.capture_launch` replays it with those priorities.

Reference: CUDA Driver API, ``cuGraphKernelNodeSetAttribute`` with ``CU_LAUNCH_ATTRIBUTE_PRIORITY``
and ``cuGraphInstantiateWithFlags`` (CUDA 12).
"""
from __future__ import annotations

import ctypes

import warp as wp

_CU_GRAPH_NODE_TYPE_KERNEL = 0
_CU_LAUNCH_ATTRIBUTE_PRIORITY = 8
_FLAG_AUTO_FREE_ON_LAUNCH = 1
_FLAG_USE_NODE_PRIORITY = 8
_lib = None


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


def kernel_node_grids(graph) -> list[tuple[int, int]]:
    """``(node handle, blocks)`` of every kernel node of a captured :class:`warp.Graph` (``graph.graph``)."""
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
        params = (ctypes.c_uint32 * 32)()  # CUDA_KERNEL_NODE_PARAMS_v2 (72 bytes): func, gridDim x y z, ...
        get = getattr(cu, "cuGraphKernelNodeGetParams_v2", None) or cu.cuGraphKernelNodeGetParams
        _check(get(ctypes.c_void_p(node), params), "cuGraphKernelNodeGetParams")  # gridDim: same offsets in v1, v2
        out.append((node, int(params[2]) * int(params[3]) * int(params[4])))
    return out


def prioritise(graph, device, max_grid: int, priority: int | None = None) -> int:
    """Give the kernel nodes of ``graph`` (a :class:`warp.Graph` from :class:`warp.ScopedCapture`,
    not yet launched) with at most ``max_grid`` blocks the stream priority ``priority`` (default: the
    device's greatest), instantiate it with node priorities and upload it. Returns the number of
    nodes given the priority. A no-op returning 0 on a CPU device."""
    if max_grid < 1:
        raise ValueError(f"max_grid must be >= 1, got {max_grid}")
    dev = wp.get_device(device)
    if not dev.is_cuda:
        return 0
    if graph.graph_exec is not None:
        raise RuntimeError("prioritise: the graph is already instantiated (launched); call it right after capture")
    cu = _cuda()
    if priority is None:
        priority = priority_range(dev)[1]
    value = (ctypes.c_int32 * 16)()  # CUlaunchAttributeValue (64 bytes), priority at offset 0
    value[0] = int(priority)
    count = 0
    with dev.context_guard:
        for node, blocks in kernel_node_grids(graph):
            if blocks <= max_grid:
                _check(cu.cuGraphKernelNodeSetAttribute(ctypes.c_void_p(node), _CU_LAUNCH_ATTRIBUTE_PRIORITY, value),
                       "cuGraphKernelNodeSetAttribute(priority)")
                count += 1
        exe = ctypes.c_void_p()
        _check(cu.cuGraphInstantiateWithFlags(ctypes.byref(exe), _ptr(graph.graph),
                                              ctypes.c_ulonglong(_FLAG_AUTO_FREE_ON_LAUNCH | _FLAG_USE_NODE_PRIORITY)),
               "cuGraphInstantiateWithFlags(USE_NODE_PRIORITY)")
        _check(cu.cuGraphUpload(exe, ctypes.c_void_p(wp.get_stream(dev).cuda_stream)), "cuGraphUpload")
    graph.graph_exec = exe
    return count
