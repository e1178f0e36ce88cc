"""The immersed particles' boxes: the few lattice nodes around each where the fused IBM step acts.

Shared by the fluid's stream-collide kernel in its IBM modes (:func:`lbib.fluid.record_ibm_stream_collide`,
which reads the force inside the boxes and updates the particles' regions), the fused IBM step
(:mod:`lbib.ibm.fused`, which spreads into the boxes) and the lattice watchdog (:mod:`lbib.watchdog`,
which checks that every particle still fits its box). It lives outside :mod:`lbib.ibm` so that the
fluid needs nothing of the immersed boundary.

One box per particle (``P`` boxes for the ``P`` members of a group, one for a single particle), all
of one static size: ``B_a = min(ceil(max_extent) + 2 + 2 MARGIN, n_a)`` nodes per axis
(:func:`box_size`, ``max_extent`` sized for the largest member). Box ``m`` starts at
``cmin_a - MARGIN`` for the integer bounding box ``cmin`` of member ``m``'s vertices
(:func:`box_lo`), kept with the others in one int32 array of ``BBOX_SIZE * bbox_slots(P)`` entries,
member ``m`` at ``[BBOX_SIZE m, BBOX_SIZE (m + 1))``; with several particles one more slot, ``P``, holds
the bounding box of all their vertices (:func:`bbox_slots`), which lets the fluid's bulk launch
settle most nodes with one test instead of one per particle. Lattice units (node-index units).
"""
from __future__ import annotations

import math

import warp as wp

MARGIN = 2
"""Nodes between the particle's integer bounding box and the edge of its box (the half-support of
the widest delta kernel)."""

BBOX_SIZE = 6
"""Entries of one particle's integer bounding box: ``ceil`` of the minima (x, y, z), then ``floor``
of the maxima."""


def bbox_slots(boxes: int) -> int:
    """Bounding boxes held per state for ``boxes`` particles: one per particle, plus with several
    particles their union at slot ``boxes`` (the minimum over members of each minimum, the maximum
    of each maximum); one particle's box is its own union."""
    return int(boxes) + 1 if int(boxes) > 1 else 1


@wp.func
def bbox_particles(bbox: wp.array(dtype=wp.int32)):
    """The particles whose boxes ``bbox`` holds (:func:`bbox_slots` inverted: the slots, less the
    union's where there are several); with several particles also the union's slot, the last."""
    p = bbox.shape[0] // BBOX_SIZE
    if p > 1:
        p = p - 1
    return p


def default_extent(radius: float) -> float:
    """The extent (lattice units) a particle box holds when ``IBMSolver(max_extent=...)`` is not
    given: ``3 R + 4`` for the particle radius ``radius`` (for a group, the largest member's), room
    for the particle to stretch."""
    return 3.0 * float(radius) + 4.0


def box_size(geometry, max_extent: float) -> tuple[int, int, int]:
    """Nodes per axis of a particle box: ``min(ceil(max_extent) + 2 + 2 MARGIN, n)``."""
    n = int(math.ceil(max_extent)) + 2 + 2 * MARGIN
    return (min(n, geometry.nx), min(n, geometry.ny), min(n, geometry.nz))


@wp.func
def box_lo(bbox: wp.array(dtype=wp.int32), m: int, a: int, n: int, b: int, bounded: int):
    """Unwrapped first node along axis ``a`` of the box of ``b`` nodes of particle ``m``, from the
    integer bounding boxes ``bbox`` (int32 (6 P,): per particle the ceil of the minima, the floor of
    the maxima, node-index units): ``bbox[6 m + a] - MARGIN``; 0 on a bounded axis the box covers
    entirely; ``bbox[6 m + a]`` on a periodic one. The fluid kernel's bulk and region launches and
    the fused step compute the same origin."""
    lo = bbox[BBOX_SIZE * m + a]
    if b < n:
        lo = lo - MARGIN
    elif bounded != 0:
        lo = 0
    return lo


BOXINFO_SIZE = 5
"""``vec4i`` entries per box of the fused step's box information (box ``m`` at ``[5 m, 5 m + 5)``):
[0] the box origin as the fluid kernel reads it (periodic axes wrapped into [0, n)), [1] the
previous step's and (w) whether it is valid, [2] the box origin (unwrapped node index), [3] and [4]
(overlapped step) the previous step's integer bounding box, cmin (w: valid) and fmax."""
