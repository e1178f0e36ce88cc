"""The particles' regions: which lattice nodes the immersed-boundary stream-collide launches update.

The fluid's stream-collide kernel has immersed-boundary modes (:data:`IBM_NONE`, :data:`IBM_BOX`,
:data:`IBM_BOX_INTERIOR`) and, for the overlapped coupled step (:mod:`lbib.ibm.fused`), launches over
parts of the lattice (:data:`IBM_PARTS`). This module fixes those parts from the particles' integer
bounding boxes, on the device: one region per particle box (particle ``m`` of ``P``, its bounding box
at ``bbox[6 m : 6 m + 6]``). It needs nothing of :mod:`lbib.ibm` (the box geometry is
:mod:`lbib.box`'s). Node-index units.
"""
from __future__ import annotations

import functools

import warp as wp

from ..box import BBOX_SIZE, MARGIN, box_lo
from .indexing import floor_mod

IBM_NONE, IBM_BOX, IBM_BOX_INTERIOR = 0, 1, 2
"""Force-field modes of the stream-collide kernel: the dense per-node field (or none); the immersed
boundary's box (the field lives in a small box around the particle, see :mod:`lbib.ibm.fused`);
the box plus the interior force on the enclosed nodes."""

IBM_PARTS = ("all", "bulk", "region")
"""Which nodes an immersed-boundary stream-collide launch updates: every node; every node outside the
particles' *regions*; the regions' nodes only. A particle's region is where the particle's step can act: its
*core* ``[cmin_a - MARGIN, fmax_a + MARGIN]`` (the integer bounding box of the input state plus
the delta kernels' half-support :data:`lbib.box.MARGIN`: every node a stencil touches) dilated by one node per side
(``ext_a + 2 MARGIN + 2`` nodes, ``ext_a = fmax_a - cmin_a + 1``, at most ``B_a + 2``; the whole
axis where ``B_a + 2 >= n_a``; see :func:`ibm_region_lo`, :func:`ibm_region_size`). The dilation
holds the previous step's core as long as ``cmin`` and ``fmax`` move at most one node per step
(checked by K2 of :mod:`lbib.ibm.fused`), so that the dense force field is reset where the particle
left. The region follows the particle's extent, not its box's capacity ``B_a`` (sized for the largest
deformation): a capsule of 14 nodes in a box of 30 has a region of 20^3 nodes, not 32^3. A bulk and
a region launch together update every node once, with the arithmetic of the "all" launch; the bulk
needs nothing of the particle's step but the state's bounding box, so it can run while the particle
kernels compute the box's force.

Several particles (``P`` boxes): the bulk launch updates the nodes outside every region; the region
launch has ``P`` times the threads of the largest region, thread ``t`` a node of region
``t // prod(min(B_a + 2, n_a))``. Regions of particles close together overlap: a node is *owned* by
the lowest-index region containing it (:func:`region_test`), and the thread of region ``m`` at a
node owned by ``q < m`` does nothing, so that each node is updated once."""
PART_ALL, PART_BULK, PART_REGION = 0, 1, 2
"""Indices of :data:`IBM_PARTS` (the ``part`` of the stream-collide kernel factory)."""


@wp.func
def ibm_region_lo(bbox: wp.array(dtype=wp.int32), m: int, a: int, n: int, b: int, bounded: int, inv_n: wp.float64):
    """First node along axis ``a`` of the region of particle ``m`` (:data:`IBM_PARTS`): the box origin minus
    one, unwrapped on a bounded axis (it may lie outside [0, n): those nodes do not exist), wrapped
    into [0, n) on a periodic one (``inv_n = division_factor(n)``, :func:`lbib.fluid.indexing.floor_mod`); 0 where the
    region covers the axis (``b + 2 >= n``)."""
    lo = int(0)
    if b + 2 < n:
        lo = box_lo(bbox, m, a, n, b, bounded) - 1
        if bounded == 0:
            lo = floor_mod(lo, n, inv_n)
    return lo


@wp.func
def ibm_region_size(bbox: wp.array(dtype=wp.int32), m: int, a: int, n: int, b: int):
    """Nodes along axis ``a`` of the region of particle ``m`` (:data:`IBM_PARTS`): ``ext + 2 MARGIN + 2``
    for the integer bounding box's extent ``ext = bbox[6 m + a + 3] - bbox[6 m + a] + 1``, clamped to
    [0, b + 2]; ``n`` where the region covers the axis (``b + 2 >= n``)."""
    r = n
    if b + 2 < n:
        o = BBOX_SIZE * m + a
        r = wp.min(wp.max(bbox[o + 3] - bbox[o] + 1 + 2 * MARGIN + 2, 0), b + 2)
    return r


@functools.lru_cache(maxsize=None)
def region_test(x_periodic: bool):
    """``in_region(bbox, m, i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box) -> int``: 1 where node
    (i, j, k) lies in the region of particle ``m`` (:data:`IBM_PARTS`; ``inv_* =
    division_factor(n_*)``, ``box`` the box size), else 0; the x axis periodic or walled as
    ``x_periodic`` says (compiled in)."""

    @wp.func
    def in_region(bbox: wp.array(dtype=wp.int32), m: int, i: int, j: int, k: int, nx: int, ny: int, nz: int,
                  inv_nz: wp.float64, inv_ny: wp.float64, inv_nx: wp.float64, box: wp.vec3i):
        xb = int(1)
        if wp.static(x_periodic):
            xb = 0
        r = int(0)
        ri = i - ibm_region_lo(bbox, m, 0, nx, box[0], xb, inv_nx)
        if wp.static(x_periodic):
            ri = wp.where(ri < 0, ri + nx, ri)
        rj = j - ibm_region_lo(bbox, m, 1, ny, box[1], 0, inv_ny)
        rj = wp.where(rj < 0, rj + ny, rj)
        rk = k - ibm_region_lo(bbox, m, 2, nz, box[2], 0, inv_nz)
        rk = wp.where(rk < 0, rk + nz, rk)
        if ri >= 0 and ri < ibm_region_size(bbox, m, 0, nx, box[0]) and rj < ibm_region_size(bbox, m, 1, ny, box[1]) \
                and rk < ibm_region_size(bbox, m, 2, nz, box[2]):
            r = 1
        return r

    return in_region


@functools.lru_cache(maxsize=None)
def union_test(x_periodic: bool):
    """``in_union(bbox, u, i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box) -> int``: 0 where node
    (i, j, k) lies in no particle's region for certain, from the union bounding box at slot ``u``
    (:func:`lbib.box.bbox_slots`); 1 where it may lie in one. Per axis the union's nodes
    ``[cmin_a - MARGIN - 1, fmax_a + MARGIN + 1]`` (wrapped on a periodic axis; the whole axis where
    they are ``n_a`` or more, or where the regions themselves cover it, ``box_a + 2 >= n_a``) hold
    every member's region, whose nodes are ``[cmin_a - MARGIN - 1, ...)`` of at most
    ``ext_a + 2 MARGIN + 2`` (:func:`ibm_region_lo`, :func:`ibm_region_size`): so a node outside
    them is in none."""

    @wp.func
    def axis_in(v: int, bbox: wp.array(dtype=wp.int32), u: int, a: int, n: int, b: int, bounded: int,
                inv_n: wp.float64):
        # the union's first node is a region's (ibm_region_lo of slot u); its size is not clamped to b + 2
        r = int(1)
        if b + 2 < n:
            o = BBOX_SIZE * u + a
            size = bbox[o + 3] - bbox[o] + 1 + 2 * MARGIN + 2
            if size < n:
                d = v - ibm_region_lo(bbox, u, a, n, b, bounded, inv_n)
                if bounded == 0:
                    d = wp.where(d < 0, d + n, d)
                if d < 0 or d >= size:
                    r = 0
        return r

    @wp.func
    def in_union(bbox: wp.array(dtype=wp.int32), u: int, i: int, j: int, k: int, nx: int, ny: int, nz: int,
                 inv_nz: wp.float64, inv_ny: wp.float64, inv_nx: wp.float64, box: wp.vec3i):
        xb = int(1)
        if wp.static(x_periodic):
            xb = 0
        r = axis_in(i, bbox, u, 0, nx, box[0], xb, inv_nx)
        if r != 0:
            r = axis_in(j, bbox, u, 1, ny, box[1], 0, inv_ny)
        if r != 0:
            r = axis_in(k, bbox, u, 2, nz, box[2], 0, inv_nz)
        return r

    return in_union
