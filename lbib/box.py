"""The particle box: the part of the lattice where an immersed particle's force field lives.

The fused coupled step (:mod:`lbib.ibm.fused`) keeps the spread force and the interpolated velocity
only in a box of ``B = (bx, by, bz)`` nodes around the particle, and the fluid kernel
(:func:`lbib.fluid.record_ibm_stream_collide`) reads and writes them there. Both derive the box of a
step from the particle's integer bounding box ``bbox`` (int32 ``(6,)``: ``min_v ceil(X_v,a - o_a)``
for a = 0, 1, 2, then ``max_v floor(X_v,a - o_a)``, node-index units, ``o`` the lattice origin), with
the functions below, so that the fluid's bulk launch and the particle's kernels agree on it exactly:

    lo_a = cmin_a - MARGIN        (the box is narrower than the lattice along a)
    lo_a = 0                      (it covers a walled x axis entirely)
    lo_a = cmin_a                 (it covers a periodic axis entirely)

``lo`` is the unwrapped first node; the fluid kernel reads it wrapped into [0, n) on periodic axes.
"""
from __future__ import annotations

import warp as wp

MARGIN = 2
"""Nodes between the particle's bounding box and the box edge (the half-support of every delta kernel)."""


@wp.func
def box_lo(bbox: wp.array(dtype=wp.int32), a: int, n: int, b: int, bounded: int):
    """Unwrapped first node of the box along axis ``a`` (``n`` nodes of the lattice, ``b`` of the
    box; ``bounded`` 1 for a walled axis)."""
    lo = bbox[a]
    if b < n:
        lo = lo - MARGIN
    elif bounded != 0:
        lo = 0
    return lo


@wp.func
def wrap_index(i: int, n: int):
    """``i mod n`` in [0, n), for negative ``i`` too."""
    r = i % n
    if r < 0:
        r += n
    return r


@wp.func
def box_origin(bbox: wp.array(dtype=wp.int32), n: wp.vec3i, box: wp.vec3i, x_bounded: int):
    """The box origin as the fluid kernel reads it: :func:`box_lo` of each axis, wrapped into
    [0, n) on the periodic ones (a walled x axis is never wrapped)."""
    lo0 = box_lo(bbox, 0, n[0], box[0], x_bounded)
    if x_bounded == 0:
        lo0 = wrap_index(lo0, n[0])
    return wp.vec3i(lo0, wrap_index(box_lo(bbox, 1, n[1], box[1], 0), n[1]),
                    wrap_index(box_lo(bbox, 2, n[2], box[2], 0), n[2]))
