"""The immersed particle's box: the few lattice nodes around it where the fused IBM step acts.

Shared by the fluid's stream-collide kernel in its IBM modes (:func:`lbib.fluid.record_ibm_stream_collide`,
which reads the force inside the box and updates the particle's region), the fused IBM step
(:mod:`lbib.ibm.fused`, which spreads into the box) and the lattice watchdog (:mod:`lbib.watchdog`,
which checks that the particle still fits). It lives outside :mod:`lbib.ibm` so that the fluid
needs nothing of the immersed boundary.

The box has ``B_a = min(ceil(max_extent) + 2 + 2 MARGIN, n_a)`` nodes per axis (:func:`box_size`)
and starts at ``cmin_a - MARGIN`` for the integer bounding box ``cmin`` of the particle's vertices
(:func:`box_lo`). Lattice units (node-index units).
"""
from __future__ import annotations

import math

import numpy as np
import warp as wp

MARGIN = 2
"""Nodes between the particle's integer bounding box and the edge of its box (the half-support of
the widest delta kernel)."""


def box_size(geometry, max_extent: float) -> tuple[int, int, int]:
    """Nodes per axis of the particle box: ``min(ceil(max_extent) + 2 + 2 MARGIN, n)``."""
    n = int(math.ceil(max_extent)) + 2 + 2 * MARGIN
    return (min(n, geometry.nx), min(n, geometry.ny), min(n, geometry.nz))


def group_extent(centers, reach: float) -> float:
    """The box extent (``IBMSolver(max_extent=...)``, lattice units) of several particles: the
    largest span of their centres (``centers``, (P, 3) float64 [lattice units]) along an axis plus
    3 R + 4 with the largest reach R (``reach``, the greatest vertex distance from a centre): the
    union of their boxes at the start, with the slack of one particle's box for their deformation
    and relative motion."""
    c = np.asarray(centers, dtype=np.float64)
    return float((c.max(axis=0) - c.min(axis=0)).max() + 3.0 * reach + 4.0)


@wp.func
def box_lo(bbox: wp.array(dtype=wp.int32), a: int, n: int, b: int, bounded: int):
    """Unwrapped first node along axis ``a`` of the particle box of ``b`` nodes, from the integer
    bounding box ``bbox`` (int32 (6,): ceil of the minima, floor of the maxima, node-index units):
    ``bbox[a] - MARGIN``; 0 on a bounded axis the box covers entirely; ``bbox[a]`` on a periodic
    one. The fluid kernel's bulk and region launches and the fused step compute the same origin."""
    lo = bbox[a]
    if b < n:
        lo = lo - MARGIN
    elif bounded != 0:
        lo = 0
    return lo
