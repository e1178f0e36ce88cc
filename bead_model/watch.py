"""Watch arrays: small float64 device arrays the run-time watchdogs reduce into, and their host side.

A *watch array* ``values`` has shape ``(S, M)``: S slots (:data:`WATCH_SLOTS`), M columns shared by
the watchdogs of several layers (:mod:`bead_model.particles.watchdog` over a particle's vertices and
triangles, :mod:`lbib.watchdog` over a lattice). Thread ``t`` of a grid-stride watch launch
(:func:`watch_threads` threads) combines its share of the work and updates slot ``t % S`` with one
atomic per column, so that no address sees more than a few hundred atomics; the host reduces the S
slots after its one copy of the array (:func:`reduce_watch`). Each column has a reduction (:data:`SUM`,
:data:`MIN`, :data:`MAX`); a watchdog describes its columns as ``(name, reduction)`` pairs.

This module knows nothing of particles or lattices: both watchdogs import it.
"""
from __future__ import annotations

import numpy as np
import warp as wp

WATCH_SLOTS = 32
"""Slots (rows) of a watch array: atomics are spread over this many addresses per column."""
BIG = 1.0e300
"""The initial value of a min (``+BIG``) or max (``-BIG``) column: what a column nothing wrote reads."""

SUM, MIN, MAX = "sum", "min", "max"
_INIT = {SUM: 0.0, MIN: BIG, MAX: -BIG}


def watch_threads(work: int, device) -> int:
    """Threads of a grid-stride watch launch over ``work`` items: one per slot on a CPU (Warp runs
    CPU threads one after the other, so more threads only add atomics), up to 2048 per slot on CUDA
    (65,536 threads: enough loads in flight to read a lattice at the memory bandwidth; with 128 per
    slot, 4,096 threads, a 128^3 check took 8 step times on an H100, latency-bound)."""
    per_slot = 2048 if wp.get_device(device).is_cuda else 1
    return max(1, min(int(work), WATCH_SLOTS * per_slot))


def watch_init(columns) -> np.ndarray:
    """The initial watch array ``(WATCH_SLOTS, M)`` float64 for ``columns`` ((name, reduction) pairs):
    0 for sums, +1e300 for minima, -1e300 for maxima."""
    row = np.array([_INIT[op] for _, op in columns], dtype=np.float64)
    return np.tile(row, (WATCH_SLOTS, 1))


def reduce_watch(values: np.ndarray, columns) -> dict:
    """Reduce a host copy of a watch array ``(S, M)`` over its slots: name -> float (sum/min/max as
    the column says; a min/max column nothing wrote stays at -+1e300)."""
    out = {}
    with np.errstate(invalid="ignore", over="ignore"):  # a NaN/inf sum is a result, not an error
        for j, (name, op) in enumerate(columns):
            col = values[:, j]
            out[name] = float(col.sum() if op == SUM else (col.min() if op == MIN else col.max()))
    return out
