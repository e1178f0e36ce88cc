"""The coupled IBM step in four launches, with the force field only where the particle is.

:class:`lbib.coupled.IBMSolver` (``LaunchConfig.fused``, the default) advances a step as

    K1  prep      one thread per triangle and per hinge: the membrane terms with per-element
                  atomics (the in-plane law, neo-Hookean or Skalak, and dihedral bending), the
                  volume/area sums (one atomic per thread block) and their per-vertex gradients
                  (atomics), the ray crossings of the interior marking; one thread per vertex and
                  axis: the axis stencil (base node and weights) at X^n, kept for K2 and K4;
                  thread 0 resets the step's counters
    K2  finish    ``width^2`` threads per vertex, one per x-y column of its stencil: the
                  global-constraint forces (the gradient of K1 times the now known prefactor) and
                  the external force, the vertex force, spread into the box-local force field;
                  one thread (on CUDA one block with a scan) per node column of the box: inside
                  flags and their count
    K3  fluid     the stream-collide kernel in its IBM mode (:func:`lbib.fluid.record_ibm_stream_collide`):
                  the per-node force is read inside the box only (plus F_g / n_inside on the
                  enclosed nodes and the uniform counter force), zeroed there after reading, and
                  u is written inside the box only
    K4  move      one thread per vertex (on CUDA one per x plane of its stencil): interpolation
                  of u^{n+1} at X^n with K1's stencil (the same positions), Euler or AB2
                  advection (U^{n-1} = the input state's velocities), the integer bounding box of
                  X^{n+1} for the next step

The CUDA forms (block reductions, the column scan, the split K4) cannot run on the CPU, where a
thread block is one thread; there each kernel is the serial form, whose arithmetic order is the
reference's. tests/test_ibm_fused_cuda_build.py builds the CUDA forms for sm_90 without a GPU;
tests/test_ibm_bbox.py runs the block reductions of the bounding boxes (``bbox_reduce="block"``: K4
in both forms, the start of a step) in blocks of :data:`BLOCK` threads on the CPU too, with Warp's
cooperative CPU blocks.

instead of ~12-17 launches, a memset of the whole force field and a dense u/rho write every step
(the *reference* formulation, ``LaunchConfig(fused=False)``, kept for comparison; particles whose force
terms K1/K2 do not know fall back to ``particle.compute_forces`` before K1).

The box. Per step the particle's vertices have the integer bounding box
``cmin_a = min_v ceil(X_v,a - o_a)``, ``fmax_a = max_v floor(X_v,a - o_a)`` (node-index units,
``o`` the lattice origin; kept per state in an int32 ``bbox`` buffer of 6 entries per particle, reduced with
integer atomics by K4 of the previous step and at the start of every ``run``/``step`` call, per vertex
or per thread block as :attr:`lbib.launch.LaunchConfig.bbox_reduce` says). The box
has ``B_a = min(ceil(max_extent) + 2 + 2 MARGIN, n_a)`` nodes per axis and starts at
``lo_a = cmin_a - MARGIN`` (:data:`lbib.box.MARGIN` = 2 nodes: the support of every delta kernel fits), at
``lo_a = cmin_a`` on a periodic axis the box covers entirely (``B_a = n_a``) and at ``lo_x = 0`` on a
walled x axis it covers entirely. Box-local index ``(jj * B_z + kk) * B_x + ii`` (x fastest, the
:class:`InteriorMarker` layout; the marker is built with the same box so that its ``flags``,
``lo`` and ``count`` describe the last step). If the capsule outgrows the box an overflow flag is
raised on the device and :meth:`IBMSolver.check` raises.

Several particles (P members of a :class:`bead_model.particles.ParticleGroup`): one box per
member, all of the same static size (``max_extent`` the extent any member may reach, by default
3 R + 4 for the largest member), box ``m`` at member ``m``'s own integer bounding box
(``bbox[6 m : 6 m + 6]``, ``boxinfo[5 m : 5 m + 5]``; the box-local arrays ``box_force``, ``u_box``,
``toggles`` and the marker's ``flags`` hold the P boxes back to back, box ``m`` at ``[m B, (m + 1) B)``
for ``B = B_x B_y B_z``; ``vmember`` gives each vertex's member). When the members are copies of one
float64 particle whose terms K1/K2 know and the group has no interactions (:func:`native_terms`),
K1 and K2 evaluate every member's terms as for one particle: K1 over the group's triangles and
hinges (each member's, shifted by its vertex offset, with its reference arrays and moduli), the
volume with the member's first vertex as reference point, the volume and area sums per member
(``sums`` ``(2 P,)``: ``(V_m, A_m)`` at ``[2 m, 2 m + 1]``, on CUDA one atomic per block and member
present in the block), K2 with its vertex's member's sums, moduli and external force; no launch
runs before K1. On the CPU each member's sums and forces accumulate in the order of the group's
``compute_forces`` (its batched terms), so both paths give the same step bit for bit. Otherwise
(members that differ, float32, a repulsion or any interaction) their forces come from the group's
``compute_forces`` (the members' own terms and the interactions) before K1. A vertex spreads into its
member's box only (K2) and interpolates from it (K4); a triangle's ray crossings mark its
member's box only (K1), so box ``m`` flags the nodes inside member ``m`` and the count sums the
boxes (the surfaces are disjoint: each enclosed node is counted once). Boxes of members close
together overlap: K3 gives a node the sum of the forces of every box holding it, in box order,
and writes u into each of those boxes, so that each box holds u at all its nodes; the overlapped
step's region launch visits a node lying in several regions once, from the lowest-index one
(:data:`lbib.fluid.IBM_PARTS`). Every check is per member: the particle fits its box (K1), its
region moved at most one node (K2). One box per member rather than one around all of them costs
``P B`` nodes however far apart the members are; where no node lies in two boxes, the arithmetic is
the single box's and so the reference's, bit for bit on the CPU; where boxes share nodes, the
sum over boxes differs from the reference's one accumulator by round-off. Static sizes (P, B) keep
the launches fixed for CUDA graph capture; nothing is read back to the host. The kernel factories
take ``multi`` = P > 1 as a static switch: for one particle K1, K2 and K4 are built with the member
index the constant 0 and the loops over the boxes of trip count 1 (no ``vmember`` read, no read of
``boxes``), so that the compiler folds the box indices and offsets to the one-box code's.

The dense force field. The fluid state's ``force`` stays the force density of the last step
everywhere (what ``FluidSolver.fields``/``macroscopic`` and the writers read): it is filled with
the counter force (or zeroed) at the start of each ``run``/``step`` call, K3 writes it inside the
step's boxes and resets the previous step's; nothing else touches it.

Round-off. The arithmetic of every term, of the spreading and of the interpolation is that of the
reference kernels, in the same order per accumulator, so on the CPU (serial launches) the fused
step reproduces the reference step bit for bit; on a GPU both sum with atomics in no fixed order.
"""
from __future__ import annotations

import functools
from typing import Any

import numpy as np
import warp as wp

from bead_model.batched.group import batchable_reason
from bead_model.particles.bending import DihedralBending, dihedral_hinge_forces
from bead_model.particles.conservation import (AreaConservation, VolumeConservation, area_triangle, constraint_scale,
                                               volume_triangle)
from bead_model.particles.external import UniformForce
from bead_model.particles.group import ParticleGroup
from bead_model.particles.membrane import NeoHookeanMembrane
from bead_model.particles.skalak import SkalakMembrane
from bead_model.particles.terms import TERMS

from ..box import BBOX_SIZE, BOXINFO_SIZE, MARGIN, bbox_particles, bbox_slots, box_lo, box_size
from ..fluid import record_ibm_stream_collide
from ..graph_priority import grid_dependency_wait, grid_launch_dependents
from ..launch import bbox_reduce_for, check_bbox_reduce
from .delta import KERNEL_WIDTHS, axis_stencil, wrap_index
from .geometry import copy_positions
from .inside import mark_triangle_crossings, parity_step

OVERFLOW_BOX, OVERFLOW_MOTION = 1, 2
"""Values of the sticky ``overflow`` flag: the particle outgrew its box; (overlapped step) its bounding
box moved more than one node in a step, so the fluid's region launch missed the previous step's core."""
_SENT = 1 << 30
_OWN_KERNELS = (NeoHookeanMembrane, SkalakMembrane, DihedralBending, VolumeConservation, AreaConservation,
                UniformForce)
_SUPPORTED = tuple(t.name for t in TERMS.values() if t.cls in _OWN_KERNELS)
"""Particle force terms (of the registry :data:`bead_model.particles.terms.TERMS`) that K1/K2
evaluate themselves with their element functions (others: ``particle.compute_forces``)."""
_LAWS = {t.law: t.cls for t in TERMS.values() if t.law is not None and t.cls in _OWN_KERNELS}
"""The in-plane membrane laws K1 evaluates, by law name (:attr:`bead_model.particles.terms.Term.law`):
the term class, whose ``element`` function ``(x0, x1, x2, dm_inv, area0, g, c) -> (h1, h2)`` K1 calls."""

BLOCK = 32
"""Threads per block of K1, K2, K4: a few hundred vertices spread over as many SMs as possible
(their atomics and gathers are limited per SM, not by the memory system)."""


@wp.func
def box_origin(bbox: wp.array(dtype=wp.int32), m: int, n: wp.vec3i, box: wp.vec3i, x_bounded: int):
    """Unwrapped first node (x, y, z) of particle ``m``'s box (:func:`lbib.box.box_lo` per axis)."""
    return wp.vec3i(box_lo(bbox, m, 0, n[0], box[0], x_bounded), box_lo(bbox, m, 1, n[1], box[1], 0),
                    box_lo(bbox, m, 2, n[2], box[2], 0))


@wp.func
def local_index(i: int, lo: int, n: int, bounded: int):
    """Box-local coordinate of the (unwrapped) node ``i`` along an axis."""
    r = i - lo
    if bounded == 0:
        r = wrap_index(r, n)
    return r


@wp.func
def pick4(w: wp.vec4d, i: int):
    """``w[i]`` for a run-time ``i`` without a local-memory copy of ``w``."""
    r = w[3]
    if i == 0:
        r = w[0]
    elif i == 1:
        r = w[1]
    elif i == 2:
        r = w[2]
    return r


@wp.func
def block_sum_add(out: wp.array(dtype=wp.float64), i: int, value: wp.float64, lane: int):
    """``out[i] += sum of value over the thread block`` with one atomic per block (every thread of
    the block must call it; ``lane`` = thread index in the block). Many threads adding to one
    address serialise in the L2; a block reduction first cuts that to one atomic per block. On the
    CPU a block is one thread, so the sum is the thread's own value and the order of the additions
    is the serial one (the fused step stays bit for bit equal to the reference there)."""
    s = wp.tile_sum(wp.tile(value))
    if lane == 0:
        wp.atomic_add(out, i, s[0])


@wp.func
def block_member_sum_add(out: wp.array(dtype=wp.float64), slot: int, value: wp.float64, mine: int, m0: int, m1: int,
                         lane: int):
    """Several particles: ``out[2 m + slot] += sum of value over the block's threads of particle m``
    for every particle ``m`` in ``[m0, m1]`` (the particles present in the block, ``m0 > m1``: none),
    with one block reduction and one atomic per particle present (:func:`block_sum_add`; every
    thread of the block must call it with the same ``m0``, ``m1``). Thread ``lane`` contributes
    ``value`` to its own particle ``mine`` only (-1: to none). On the CPU a block is one thread
    (unless Warp's cooperative CPU blocks are on): its own value added to its particle's entry, in
    thread order, as one atomic per thread would add it."""
    for m in range(m0, m1 + 1):
        x = wp.float64(0.0)
        if mine == m:
            x = value
        block_sum_add(out, 2 * m + slot, x, lane)


def move_threads(n_vert: int, kid: int, split: bool, device) -> int:
    """Launch size of :func:`move_kernel`: ``n_vert`` threads, or with ``split`` whole blocks of
    :data:`BLOCK` threads holding ``BLOCK // width`` vertices each."""
    if not split:
        return block_dim_round(n_vert, device)
    per_block = BLOCK // KERNEL_WIDTHS[kid]
    return max(1, -(-int(n_vert) // per_block)) * BLOCK


def block_dim_round(threads: int, device) -> int:
    """Launch size for the block reductions: ``threads`` rounded up to whole blocks of
    :data:`BLOCK` on CUDA (every thread of a block must reach a tile operation), and on the CPU with
    Warp's cooperative CPU blocks (``warp.config.enable_cpu_blocks``); unchanged on the CPU otherwise,
    where a block is one thread. At least 1."""
    threads = max(1, int(threads))
    if wp.get_device(device).is_cuda or wp.config.enable_cpu_blocks:
        return -(-threads // BLOCK) * BLOCK
    return threads


@wp.func
def bbox_add(bbox: wp.array(dtype=wp.int32), m: int, p: wp.vec3d):
    """Reduce the node-index position ``p`` into the integer bounding box of particle ``m``
    (``bbox[6 m : 6 m + 6]``) with six atomics (``bbox_reduce="atomic"``)."""
    o = wp.static(BBOX_SIZE) * m
    for a in range(3):
        s = wp.clamp(p[a], wp.float64(-1.0e9), wp.float64(1.0e9))
        wp.atomic_min(bbox, o + a, int(wp.ceil(s)))
        wp.atomic_max(bbox, o + a + 3, int(wp.floor(s)))


_BOUNDS = wp.types.vector(length=6, dtype=wp.int32)
"""A vertex's contribution to its particle's integer bounding box as six minima:
``(ceil p_x, ceil p_y, ceil p_z, -floor p_x, -floor p_y, -floor p_z)`` (one block reduction for
the six bounds)."""


@wp.func
def vertex_bounds(p: wp.vec3d, valid: int):
    """The node-index position ``p``'s bounds as :data:`_BOUNDS` (clamped to +-1e9 nodes, so that
    a diverged vertex stays in int32 and below the reset's :data:`_SENT`); the identity of the
    reduction (every entry :data:`_SENT`) where ``valid`` is 0."""
    b = _BOUNDS(_SENT, _SENT, _SENT, _SENT, _SENT, _SENT)
    if valid != 0:
        s = wp.vec3d(wp.clamp(p[0], wp.float64(-1.0e9), wp.float64(1.0e9)),
                     wp.clamp(p[1], wp.float64(-1.0e9), wp.float64(1.0e9)),
                     wp.clamp(p[2], wp.float64(-1.0e9), wp.float64(1.0e9)))
        b = _BOUNDS(int(wp.ceil(s[0])), int(wp.ceil(s[1])), int(wp.ceil(s[2])),
                    -int(wp.floor(s[0])), -int(wp.floor(s[1])), -int(wp.floor(s[2])))
    return b


@wp.func
def bounds_add(bbox: wp.array(dtype=wp.int32), m: int, r: _BOUNDS):
    """Add the bounds ``r`` into slot ``m``'s bounding box with six atomics."""
    o = wp.static(BBOX_SIZE) * m
    for a in range(3):
        wp.atomic_min(bbox, o + a, r[a])
        wp.atomic_max(bbox, o + a + 3, -r[a + 3])


@wp.func
def block_bounds(b: _BOUNDS):
    """The block's minimum of the bounds ``b``, on every thread (every thread of the block must
    call it: the extraction synchronises the block)."""
    red = wp.tile_reduce(wp.min, wp.tile(b, preserve_type=True))
    return red[0]


@wp.func
def block_bounds_add(bbox: wp.array(dtype=wp.int32), m: int, b: _BOUNDS, lane: int):
    """Add the block's minimum of the bounds ``b`` into particle ``m``'s bounding box with six
    atomics from lane 0 (every thread of the block must call it)."""
    r = block_bounds(b)
    if lane == 0:
        bounds_add(bbox, m, r)


@wp.func
def block_bbox_add_one(bbox: wp.array(dtype=wp.int32), p: wp.vec3d, valid: int, lane: int):
    """One particle, ``bbox_reduce="block"``: reduce the node-index positions ``p`` of the block's
    vertices (thread ``lane`` holds one if ``valid``; idle lanes contribute the identity) into the
    bounding box ``bbox[0:6]`` with one reduction of the six bounds and six atomics per block. Every
    thread of the block must call it. On the CPU a block is one thread (unless Warp's cooperative
    CPU blocks are on): its own vertex's bounds, as a per-vertex atomic would add them."""
    block_bounds_add(bbox, 0, vertex_bounds(p, valid), lane)


@wp.func
def block_bbox_add(bbox: wp.array(dtype=wp.int32), vmember: wp.array(dtype=wp.int32), v: int, p: wp.vec3d,
                   valid: int, first: int, last: int, lane: int):
    """Several particles, ``bbox_reduce="block"``: reduce the node-index positions ``p`` of the
    block's vertices into their particles' integer bounding boxes (``bbox[6 m : 6 m + 6]``:
    ``min ceil p_a``, then ``max floor p_a``) with one atomic min and max per axis, per block and
    per particle present in the block, and their union into the union's slot
    (:func:`lbib.box.bbox_slots`) with six atomics per block.

    Every thread of the block must call it (``lane`` = thread index in the block) with the same
    ``first`` and ``last``, the block's first and last vertex (``first > last``: a block without a
    vertex; nothing is added). Thread ``lane`` holds vertex ``v`` if ``valid`` (idle lanes, e.g.
    beyond the last vertex, contribute the identity). A particle's vertices are contiguous
    (``vmember`` (N,) each vertex's particle), so the particles present are
    ``vmember[first] .. vmember[last]``: a loop of the same trip count on every thread, one
    reduction of the six bounds (:data:`_BOUNDS`) per particle, each lane contributing its vertex
    to its own particle only. On the CPU a block is one thread (unless Warp's cooperative CPU
    blocks are on): its own vertex's bounds, as a per-vertex atomic would add them."""
    mine = vertex_bounds(p, valid)
    mv = int(-1)
    if valid != 0:
        mv = vmember[v]
    m0 = int(0)
    m1 = int(-1)
    if first <= last:
        m0 = vmember[first]
        m1 = vmember[last]
    u = _BOUNDS(_SENT, _SENT, _SENT, _SENT, _SENT, _SENT)
    for m in range(m0, m1 + 1):
        b = _BOUNDS(_SENT, _SENT, _SENT, _SENT, _SENT, _SENT)
        if mv == m:
            b = mine
        r = block_bounds(b)
        if lane == 0:
            bounds_add(bbox, m, r)
            u = wp.min(u, r)
    if lane == 0 and m0 <= m1:
        bounds_add(bbox, bbox_particles(bbox), u)  # the union of the particles present in the block


# ------------------------------------------------------------------------------------------------
# start of a run / step call: counters, bounding box of the current positions
# ------------------------------------------------------------------------------------------------
@wp.kernel(enable_backward=False, name="ibm_refresh")
def _refresh_kernel(bbox: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.float64),
                    count: wp.array(dtype=wp.int32), boxinfo: wp.array(dtype=wp.vec4i),
                    acc: wp.array(dtype=Any), box_force: wp.array(dtype=Any),
                    toggles: wp.array(dtype=wp.int32), gvol: wp.array(dtype=Any), garea: wp.array(dtype=Any),
                    boxes: int):
    t = wp.tid()
    if t < bbox.shape[0] // 2:  # every slot, the union's included
        m = t // 3
        o = BBOX_SIZE * m + t - 3 * m
        bbox[o] = _SENT
        bbox[o + 3] = -_SENT
    if t < sums.shape[0]:  # (volume, area) of every particle
        sums[t] = wp.float64(0.0)
    if t == 0:
        count[0] = 0
    if t < boxes:
        boxinfo[BOXINFO_SIZE * t + 1] = wp.vec4i(0, 0, 0, 0)
        boxinfo[BOXINFO_SIZE * t + 3] = wp.vec4i(0, 0, 0, 0)
    if t < acc.shape[0]:
        acc[t] = acc.dtype()
    if t < gvol.shape[0]:
        gvol[t] = gvol.dtype()
    if t < garea.shape[0]:
        garea[t] = garea.dtype()
    if t < box_force.shape[0]:
        box_force[t] = box_force.dtype()
    if t < toggles.shape[0]:
        toggles[t] = 0


@functools.lru_cache(maxsize=None)
def bbox_kernel(multi: bool = False, bbox_reduce: str = "atomic"):
    """The start-of-step bounding boxes: ``positions`` (N,) vec3d reduced into ``bbox`` (6 P,) int32,
    each particle's ``min ceil(X_a - o_a)`` and ``max floor(X_a - o_a)`` (node-index units, ``o`` =
    ``origin``), as :attr:`lbib.launch.LaunchConfig.bbox_reduce` says: "atomic", one thread per
    vertex and six atomics each (:func:`bbox_add`; launch size ``n_vert``); "block", whole blocks of
    :data:`BLOCK` threads (:func:`block_dim_round`), reduced per block and particle. ``multi``: several
    particles (``vmember`` (N,) each vertex's particle), each vertex also into the union's slot, the
    last (:func:`lbib.box.bbox_slots`); else one, member 0 (``vmember`` unused)."""
    block = check_bbox_reduce(bbox_reduce) == "block"

    def bbox(positions: wp.array(dtype=wp.vec3d), origin: wp.vec3d, bbox: wp.array(dtype=wp.int32),
             vmember: wp.array(dtype=wp.int32), n_vert: int):
        v = wp.tid()
        if wp.static(not block):
            m = int(0)  # one particle: box 0, a constant
            if wp.static(multi):
                m = vmember[v]
            bbox_add(bbox, m, positions[v] - origin)
            if wp.static(multi):
                bbox_add(bbox, bbox_particles(bbox), positions[v] - origin)
        else:
            lane = v % wp.block_dim()
            p = wp.vec3d()
            valid = int(0)
            if v < n_vert:
                p = positions[v] - origin
                valid = 1
            if wp.static(multi):
                first = v - lane
                block_bbox_add(bbox, vmember, v, p, valid, first, wp.min(first + wp.block_dim() - 1, n_vert - 1),
                               lane)
            else:
                block_bbox_add_one(bbox, p, valid, lane)

    return wp.kernel(bbox, enable_backward=False, module="unique", name="ibm_bbox" + ("_block" if block else ""))


@wp.kernel(enable_backward=False, name="ibm_fill")
def _fill_kernel(value: Any, out: wp.array(dtype=Any)):
    c = wp.tid()
    out[c] = value


# ------------------------------------------------------------------------------------------------
# K1: per triangle / per hinge
# ------------------------------------------------------------------------------------------------
def k1_threads(n_tri: int, n_hinge: int, n_vert: int, interior: bool) -> int:
    """Threads of K1 (:func:`prep_kernel`): one per triangle, hinge and vertex axis, and with the
    interior marking one more per triangle for its ray crossings."""
    return n_tri + n_hinge + 3 * n_vert + (n_tri if interior else 0)


@wp.func
def reset_slot(bbox: wp.array(dtype=wp.int32), m: int):
    """Reset slot ``m`` of ``bbox`` (a particle's bounding box, or the union's) to the sentinels:
    minima from +:data:`_SENT`, maxima from -:data:`_SENT`."""
    o = wp.static(BBOX_SIZE) * m
    for a in range(3):
        bbox[o + a] = _SENT
        bbox[o + a + 3] = -_SENT


@wp.func
def reset_and_check_box(bbox_in: wp.array(dtype=wp.int32), bbox_out: wp.array(dtype=wp.int32),
                        overflow: wp.array(dtype=wp.int32), m: int, n: wp.vec3i, box: wp.vec3i):
    """K1's thread 0, per particle ``m``: reset the next step's bounding box ``bbox_out`` to the
    sentinels and raise ``overflow`` = :data:`OVERFLOW_BOX` if this step's ``bbox_in`` outgrew the
    box (its extent beyond ``box - 2 MARGIN`` nodes, or beyond ``n`` where the box spans the axis)."""
    reset_slot(bbox_out, m)
    for a in range(3):
        o = wp.static(BBOX_SIZE) * m + a
        ext = bbox_in[o + 3] - bbox_in[o] + 1
        lim = box[a] - 2 * MARGIN
        if box[a] >= n[a]:
            lim = n[a]
        if ext > lim:
            overflow[0] = wp.static(OVERFLOW_BOX)


@functools.lru_cache(maxsize=None)
def prep_kernel(law: str | None, dih: bool, vol: bool, area: bool, interior: bool, kid: int, pdl: bool = False,
                multi: bool = False):
    """K1 for one set of terms (the kernel's name lists them, see tests/test_effects_launches.py) and
    the delta kernel ``kid``. ``law``: the in-plane membrane law (a key of :data:`_LAWS`,
    ``"neo_hookean"`` or ``"skalak"``; None: no membrane term), evaluated with its term class's
    element function, shear modulus ``shear`` and second parameter ``law_c`` (Skalak's C; unused
    by neo-Hookean), both in the particle's dtype. Threads ``[0, n_tri)``: triangles; then
    ``n_hinge`` hinges; then ``3 n_vert`` axis stencils, one per vertex and axis (base node and
    weights at X^n, read by K2 and K4: off K2's dependent chain, in parallel with the element
    terms); then, with ``interior``, ``n_tri`` threads for the triangles' ray crossings of the
    interior marking (:func:`k1_threads`). ``multi``, several particles (``boxes`` > 1, ``vmember``
    each vertex's particle): thread 0 checks and resets every particle's bounding box, and a
    triangle's crossings go into its own particle's box; with terms (a group of copies, N / P
    vertices each, :func:`native_terms`) a triangle or hinge takes its particle's moduli from the
    ``(P,)`` arrays ``shear_m``, ``law_c_m``, ``kappa_m`` (particle precision), the volume's reference
    point is the particle's first vertex and the volume and area go into ``sums[2 m]``,
    ``sums[2 m + 1]`` (:func:`block_member_sum_add`); else one particle, box 0 (``vmember``,
    ``boxes`` and the ``(P,)`` arrays unused, the scalars read, the sums in ``sums[0:2]``)."""
    if law is not None and law not in _LAWS:
        raise ValueError(f"prep_kernel: law must be None or one of {sorted(_LAWS)}, got law={law!r}")
    element = _LAWS[law].element if law is not None else None

    def prep(
        positions: wp.array(dtype=wp.vec3d),
        acc: wp.array(dtype=Any),  # (N,) membrane force accumulator (particle precision), zero on entry
        tris: wp.array(dtype=wp.vec3i),
        dm_inv: wp.array(dtype=Any),
        area0: wp.array(dtype=Any),
        shear: Any,
        law_c: Any,  # the law's second parameter (Skalak's C), particle precision
        hinges: wp.array(dtype=wp.vec4i),
        theta0: wp.array(dtype=Any),
        kappa: Any,
        shear_m: wp.array(dtype=Any),  # multi: (P,) each particle's shear, law_c, kappa; else empty
        law_c_m: wp.array(dtype=Any),
        kappa_m: wp.array(dtype=Any),
        sums: wp.array(dtype=wp.float64),  # (2 P,) (volume, area) per particle, zero on entry
        gvol: wp.array(dtype=Any),  # (N,) 6 dV/dx, zero on entry (K4 clears it)
        garea: wp.array(dtype=Any),  # (N,) 2 dA/dx, zero on entry
        bbox_in: wp.array(dtype=wp.int32),
        bbox_out: wp.array(dtype=wp.int32),
        count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
        toggles: wp.array(dtype=wp.int32),
        st_base: wp.array(dtype=wp.int32),  # out: (3 N,) first stencil node per vertex and axis
        st_w: wp.array(dtype=wp.vec4d),  # out: (3 N,) its weights
        origin: wp.vec3d,
        n: wp.vec3i,
        box: wp.vec3i,
        x_bounded: int,
        n_tri: int,
        n_hinge: int,
        n_vert: int,
        vmember: wp.array(dtype=wp.int32),  # (N,) each vertex's particle (multi); empty for one particle
        boxes: int,
    ):
        if wp.static(pdl):  # behind a programmatic edge: let the next launch start, wait for ours
            grid_launch_dependents()
            grid_dependency_wait()
        t = wp.tid()
        lane = t % wp.block_dim()
        dv = wp.float64(0.0)
        da = wp.float64(0.0)
        if t == 0:
            nbx = int(1)  # one particle: box 0 only, a constant trip count
            if wp.static(multi):
                nbx = boxes
            for m in range(nbx):  # every particle fits its box
                reset_and_check_box(bbox_in, bbox_out, overflow, m, n, box)
            if wp.static(multi):
                reset_slot(bbox_out, bbox_particles(bbox_out))  # the union's slot, after the particles'
            count[0] = 0
        tm = int(-1)  # the triangle's particle (multi; -1: this thread holds no triangle)
        if t < n_tri:
            tri = tris[t]
            i0 = tri[0]
            i1 = tri[1]
            i2 = tri[2]
            first_v = int(0)  # the first vertex of the triangle's particle: the volume's reference point
            g_t = shear
            c_t = law_c
            if wp.static(multi and (law is not None or vol or area)):
                tm = vmember[i0]
                first_v = tm * (n_vert // boxes)  # the members are copies: N / P vertices each
                if wp.static(law is not None):
                    g_t = shear_m[tm]
                    c_t = law_c_m[tm]
            if wp.static(law is not None):
                h1, h2 = element(acc.dtype(positions[i0]), acc.dtype(positions[i1]), acc.dtype(positions[i2]),
                                 dm_inv[t], area0[t], g_t, c_t)
                wp.atomic_sub(acc, i1, h1)
                wp.atomic_sub(acc, i2, h2)
                wp.atomic_add(acc, i0, h1 + h2)
            if wp.static(vol):
                # bead_model.particles.conservation._volume_sum_kernel: V and 6 dV/dx
                vp = acc.dtype(positions[first_v])
                dv, g0, g1, g2 = volume_triangle(acc.dtype(positions[i0]) - vp, acc.dtype(positions[i1]) - vp,
                                                 acc.dtype(positions[i2]) - vp)
                wp.atomic_add(gvol, i0, g0)
                wp.atomic_add(gvol, i1, g1)
                wp.atomic_add(gvol, i2, g2)
            if wp.static(area):
                # _area_sum_kernel: A and 2 dA/dx
                da, e0, e1, e2 = area_triangle(acc.dtype(positions[i0]), acc.dtype(positions[i1]),
                                               acc.dtype(positions[i2]))
                wp.atomic_add(garea, i0, e0)
                wp.atomic_add(garea, i1, e1)
                wp.atomic_add(garea, i2, e2)
        if wp.static(dih):
            h = t - n_tri
            if h >= 0 and h < n_hinge:
                hv = hinges[h]
                k_h = kappa
                if wp.static(multi):
                    k_h = kappa_m[vmember[hv[0]]]  # the hinge's particle's modulus
                fi, fj, fk, fl = dihedral_hinge_forces(
                    acc.dtype(positions[hv[0]]), acc.dtype(positions[hv[1]]), acc.dtype(positions[hv[2]]),
                    acc.dtype(positions[hv[3]]), k_h, theta0[h])
                wp.atomic_add(acc, hv[0], fi)
                wp.atomic_add(acc, hv[1], fj)
                wp.atomic_add(acc, hv[2], fk)
                wp.atomic_add(acc, hv[3], fl)
        sa = t - n_tri - n_hinge
        if sa >= 0 and sa < 3 * n_vert:
            # lbib.ibm.spread.spread_forces_kernel's stencil of vertex sa // 3 along axis sa % 3
            v = sa // 3
            ax = sa - 3 * v
            bnd = int(0)
            if ax == 0:
                bnd = x_bounded
            pos = positions[v] - origin
            b_a, w_a = axis_stencil(wp.static(kid), pos[ax], n[ax], bnd)
            st_base[sa] = b_a
            st_w[sa] = w_a
        if wp.static(interior):
            # the interior marking's ray crossings, with the box origin of this step: their own
            # threads, so that no thread holds both a triangle's elastic terms and its crossings
            # (the register peak of K1 is then either part's, not both's)
            m = t - n_tri - n_hinge - 3 * n_vert
            if m >= 0 and m < n_tri:
                mt = tris[m]
                mb = int(0)  # the triangle's particle: its box (one particle: box 0, a constant)
                if wp.static(multi):
                    mb = vmember[mt[0]]
                mark_triangle_crossings(positions[mt[0]], positions[mt[1]], positions[mt[2]], mt[0], mt[1], mt[2],
                                        origin, box_origin(bbox_in, mb, n, box, x_bounded), box, toggles,
                                        mb * box[0] * box[1] * box[2])
        # V and A: one atomic per block instead of one per triangle on the same two addresses
        if wp.static(multi and (vol or area)):
            # per particle present in the block (a particle's triangles are contiguous)
            first = t - lane
            last = wp.min(first + wp.block_dim() - 1, n_tri - 1)
            m0 = int(0)
            m1 = int(-1)
            if first <= last:
                m0 = vmember[tris[first][0]]
                m1 = vmember[tris[last][0]]
            if wp.static(vol):
                block_member_sum_add(sums, 0, dv, tm, m0, m1, lane)
            if wp.static(area):
                block_member_sum_add(sums, 1, da, tm, m0, m1, lane)
        else:
            if wp.static(vol):
                block_sum_add(sums, 0, dv, lane)
            if wp.static(area):
                block_sum_add(sums, 1, da, lane)

    name = "ibm_prep" + "".join(s for s, on in (("_" + str(law), law is not None), ("_dihedral", dih),
                                                ("_volume", vol), ("_area", area),
                                                ("_interior_mark", interior)) if on)
    name += "_pdl" if pdl else ""
    return wp.kernel(prep, enable_backward=False, module="unique", name=name, launch_bounds=(BLOCK, 16))


# ------------------------------------------------------------------------------------------------
# K2: per vertex (forces, spreading) and per node column of the box (inside flags)
# ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def finish_kernel(kid: int, vol: bool, area: bool, ext: bool, interior: bool, coop: bool = False,
                  motion: bool = False, pdl: bool = False, multi: bool = False):
    """K2 for the delta kernel ``kid`` and one set of terms: ``width^2`` threads per vertex (one per
    x-y column ``(ia, ib)`` of its stencil, with K1's stencil; each evaluates the vertex force, the
    first one stores it, and spreads it onto the column's ``width`` nodes) in the first
    ``vert_threads`` threads, then the node columns of the box: one thread per column (``coop``
    False, the CPU form) or one block of :data:`BLOCK` threads per column (``coop`` True, CUDA: each
    thread takes a contiguous run of the column, an exclusive block scan of the runs' crossing counts
    gives each its starting parity; a serial walk of a 120-node column is a chain of dependent loads).
    Thread ``t`` of a vertex adds in the order (vertex, ia, ib, ic): on the CPU, where the threads run
    in order, that is the reference's (:func:`lbib.ibm.spread.spread_forces_kernel`).
    ``motion`` (the overlapped step): thread 0 also checks that the integer bounding box's ``cmin``
    and ``fmax`` moved at most one node since the previous step along every axis the fluid's region
    does not cover (:data:`lbib.fluid.IBM_PARTS`), else raises ``overflow`` = :data:`OVERFLOW_MOTION`.
    ``multi``, several particles (``boxes`` > 1, ``vmember`` each vertex's particle): thread 0 sets
    up (and checks) every box; a vertex spreads into its own particle's box only; the column threads
    cover the columns of every box, box after box; with terms (a group of copies) a vertex's
    constraint and external forces use its particle's sums ``sums[2 m : 2 m + 2]`` and the ``(P,)``
    arrays ``kv_m``, ``ka_m`` (particle precision), ``v0_m``, ``a0_m`` (float64), ``f_m`` (the
    particle's vec type); else one particle, box 0 (``vmember``, ``boxes`` and the ``(P,)`` arrays
    unused)."""
    width = KERNEL_WIDTHS[kid]
    lanes = width * width

    @wp.func
    def setup_box(mb: int, bbox_in: wp.array(dtype=wp.int32), boxinfo: wp.array(dtype=wp.vec4i),
                  marker_lo: wp.array(dtype=wp.int32), overflow: wp.array(dtype=wp.int32), n: wp.vec3i,
                  box: wp.vec3i, x_bounded: int):
        # thread 0, per box mb: its origin for the fluid kernel and the marker, the motion check
        lo = box_origin(bbox_in, mb, n, box, x_bounded)
        bi = wp.static(BOXINFO_SIZE) * mb
        ob = wp.static(BBOX_SIZE) * mb
        f0 = lo[0]
        if x_bounded == 0:
            f0 = wrap_index(lo[0], n[0])
        fnew = wp.vec3i(f0, wrap_index(lo[1], n[1]), wrap_index(lo[2], n[2]))
        if wp.static(motion):
            # the region of this step must hold the previous step's core: cmin and fmax moved
            # at most one node (boxinfo[3], [4]: the previous input's bounding box, valid if w != 0)
            plo = boxinfo[bi + 3]
            phi = boxinfo[bi + 4]
            if plo[3] != 0:
                for a in range(3):
                    if box[a] + 2 < n[a]:
                        for side in range(2):
                            d = bbox_in[ob + a + 3 * side] - wp.where(side == 0, plo[a], phi[a])
                            if a > 0 or x_bounded == 0:  # periodic: the shorter way round
                                if d > n[a] // 2:
                                    d = d - n[a]
                                if d < -(n[a] // 2):
                                    d = d + n[a]
                            if d > 1 or d < -1:
                                overflow[0] = wp.static(OVERFLOW_MOTION)
            boxinfo[bi + 3] = wp.vec4i(bbox_in[ob], bbox_in[ob + 1], bbox_in[ob + 2], 1)
            boxinfo[bi + 4] = wp.vec4i(bbox_in[ob + 3], bbox_in[ob + 4], bbox_in[ob + 5], 0)
        boxinfo[bi] = wp.vec4i(fnew[0], fnew[1], fnew[2], 0)
        boxinfo[bi + 2] = wp.vec4i(lo[0], lo[1], lo[2], 0)
        if wp.static(interior):
            marker_lo[3 * mb] = lo[0]
            marker_lo[3 * mb + 1] = lo[1]
            marker_lo[3 * mb + 2] = lo[2]

    def finish(
        positions: wp.array(dtype=wp.vec3d),
        acc: wp.array(dtype=Any),  # membrane forces of K1 (zeroed by K4)
        forces: wp.array(dtype=Any),  # out: total vertex force (particle precision)
        gvol: wp.array(dtype=Any),  # K1's 6 dV/dx and 2 dA/dx per vertex
        garea: wp.array(dtype=Any),
        sums: wp.array(dtype=wp.float64),  # (2 P,) K1's (volume, area) per particle
        kv_over_v0: Any,
        v0: wp.float64,
        ka_over_a0: Any,
        a0: wp.float64,
        f_each: Any,
        kv_m: wp.array(dtype=Any),  # multi: (P,) each particle's kv_over_v0, v0, ka_over_a0, a0, f_each
        v0_m: wp.array(dtype=wp.float64),
        ka_m: wp.array(dtype=Any),
        a0_m: wp.array(dtype=wp.float64),
        f_m: wp.array(dtype=Any),
        bbox_in: wp.array(dtype=wp.int32),
        boxinfo: wp.array(dtype=wp.vec4i),
        marker_lo: wp.array(dtype=wp.int32),
        box_force: wp.array(dtype=Any),
        st_base: wp.array(dtype=wp.int32),  # K1's stencil of X^n: (3 N,) first node per vertex and axis
        st_w: wp.array(dtype=wp.vec4d),  # (3 N,) its weights, x y z
        toggles: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
        count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
        origin: wp.vec3d,
        n: wp.vec3i,
        box: wp.vec3i,
        x_bounded: int,
        n_vert: int,
        vert_threads: int,
        vmember: wp.array(dtype=wp.int32),  # (N,) each vertex's particle (multi); empty for one particle
        boxes: int,
    ):
        if wp.static(pdl):
            grid_launch_dependents()
            grid_dependency_wait()
        t = wp.tid()
        if t == 0:
            nbx = int(1)  # one particle: box 0 only, a constant trip count
            if wp.static(multi):
                nbx = boxes
            for mb in range(nbx):
                setup_box(mb, bbox_in, boxinfo, marker_lo, overflow, n, box, x_bounded)
        if t < n_vert * wp.static(lanes):
            v = t // wp.static(lanes)
            r = t - v * wp.static(lanes)
            mv = int(0)  # the vertex's particle: it spreads into that box only (one particle: box 0)
            if wp.static(multi):
                mv = vmember[v]
            lo = box_origin(bbox_in, mv, n, box, x_bounded)
            ub = mv * box[0] * box[1] * box[2]  # its box in box_force
            lo0 = lo[0]
            lo1 = lo[1]
            lo2 = lo[2]
            ia = r // wp.static(width)
            ib = r - ia * wp.static(width)
            fv = acc[v]
            if wp.static(vol):
                # bead_model.particles.conservation._constraint_force_kernel (volume, then area), with
                # the vertex's particle's sums and moduli
                kv = kv_over_v0
                v0v = v0
                if wp.static(multi):
                    kv = kv_m[mv]
                    v0v = v0_m[mv]
                fv = fv + gvol[v] * constraint_scale(kv, sums[2 * mv], v0v, type(kv_over_v0)(6.0))
            if wp.static(area):
                ka = ka_over_a0
                a0v = a0
                if wp.static(multi):
                    ka = ka_m[mv]
                    a0v = a0_m[mv]
                fv = fv + garea[v] * constraint_scale(ka, sums[2 * mv + 1], a0v, type(ka_over_a0)(2.0))
            if wp.static(ext):
                fe = f_each
                if wp.static(multi):
                    fe = f_m[mv]
                fv = fv + fe
            if r == 0:
                forces[v] = fv
            # lbib.ibm.spread.spread_forces_kernel into the box, column (ia, ib) of the stencil
            fd = wp.vec3d(fv)
            wa = pick4(st_w[3 * v], ia)
            wb = pick4(st_w[3 * v + 1], ib)
            wz = st_w[3 * v + 2]
            bz = st_base[3 * v + 2]
            li = local_index(st_base[3 * v] + ia, lo0, n[0], x_bounded)
            lj = local_index(st_base[3 * v + 1] + ib, lo1, n[1], 0)
            if wa > wp.float64(0.0) and li >= 0 and li < box[0] and lj < box[1]:
                wab = wa * wb
                for ic in range(wp.static(width)):
                    lk = local_index(bz + ic, lo2, n[2], 0)
                    if lk < box[2]:
                        wp.atomic_add(box_force, ub + (lj * box[2] + lk) * box[0] + li,
                                      box_force.dtype(fd * (wab * wz[ic])))
        if wp.static(interior):
            c = t - vert_threads
            if wp.static(coop):
                # vert_threads is a whole number of blocks, so this branch is uniform per block
                if c >= 0:
                    col = c // wp.static(BLOCK)  # over the columns of every box, box after box
                    lane = c - col * wp.static(BLOCK)
                    mb = int(0)  # the column's box (one particle: box 0, a constant)
                    if wp.static(multi):
                        mb = col // (box[1] * box[2])
                    lo0 = box_lo(bbox_in, mb, 0, n[0], box[0], x_bounded)
                    chunk = (box[0] + wp.static(BLOCK) - 1) // wp.static(BLOCK)
                    i_beg = wp.min(lane * chunk, box[0])
                    i_end = wp.min(i_beg + chunk, box[0])
                    part = int(0)
                    for ii in range(i_beg, i_end):
                        part += toggles[col * box[0] + ii]
                    run = wp.untile(wp.tile_scan_exclusive(wp.tile(part)))
                    n_in = int(0)
                    for ii in range(i_beg, i_end):
                        run, inside = parity_step(toggles, flags, col * box[0] + ii, run, lo0 + ii, n[0], x_bounded)
                        n_in += inside
                    tot = wp.tile_sum(wp.tile(n_in))
                    if lane == 0 and tot[0] > 0:
                        wp.atomic_add(count, 0, tot[0])
            else:
                col = c  # over the columns of every box, box after box
                ncol = box[1] * box[2]
                if wp.static(multi):
                    ncol = boxes * ncol
                if col >= 0 and col < ncol:
                    mb = int(0)  # the column's box (one particle: box 0, a constant)
                    if wp.static(multi):
                        mb = col // (box[1] * box[2])
                    lo0 = box_lo(bbox_in, mb, 0, n[0], box[0], x_bounded)
                    # lbib.ibm.inside._parity_kernel, loads in chunks of 8
                    run = int(0)
                    n_in = int(0)
                    for i0 in range(0, box[0], 8):
                        for u in range(wp.static(8)):
                            ii = i0 + u
                            if ii < box[0]:
                                run, inside = parity_step(toggles, flags, col * box[0] + ii, run, lo0 + ii, n[0],
                                                          x_bounded)
                                n_in += inside
                    if n_in > 0:
                        wp.atomic_add(count, 0, n_in)

    name = ("ibm_finish_spread" + ("_uniform_force" if ext else "") + ("_interior" if interior else "")
            + ("_motion_check" if motion else "") + ("_pdl" if pdl else ""))
    return wp.kernel(finish, enable_backward=False, module="unique", name=name)


# ------------------------------------------------------------------------------------------------
# K4: interpolation + advection (+ bounding box of the new positions)
# ------------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def move_kernel(kid: int, split: bool = False, pdl: bool = False, multi: bool = False, bbox_reduce: str = "atomic"):
    """K4 for the delta kernel ``kid``. With ``use_prev`` it advects by Adams-Bashforth 2 with
    ``vel_prev`` = U^{n-1} (the input state's velocities, read only).

    ``split`` False: one thread per vertex sums its ``width^3`` nodes (the reference order; the CPU
    form). ``split`` True (CUDA): ``width`` threads per vertex, one per x plane of the stencil, each
    sums its ``width^2`` nodes and the first thread of the vertex adds the planes from the block's
    tile, so the gathers of one vertex are in flight on ``width`` threads instead of one (a block of
    :data:`BLOCK` threads holds ``BLOCK // width`` whole vertices, the remaining lanes idle; launch
    size :func:`move_threads`). The order of the additions differs from the reference (round-off).
    The next bounding box, as :attr:`lbib.launch.LaunchConfig.bbox_reduce` says: "atomic", six
    atomics per vertex (:func:`bbox_add`); "block", reduced over the block first
    (:func:`block_bbox_add_one`, :func:`block_bbox_add`: one reduction of the six bounds and six
    atomics per block and particle present; the leading thread of each vertex contributes it, the
    other lanes the identity; launch size :func:`move_threads`, whole blocks). ``multi``, several
    particles (``boxes`` > 1, ``vmember`` each vertex's particle): a vertex interpolates from its own
    particle's box (which holds u at all its nodes, whichever box's region updated them) and reduces
    into its particle's bounding box and into the union's slot (:func:`lbib.box.bbox_slots`); thread
    0 zeroes every particle's K1 sums (``sums`` ``(2 P,)``); else one particle, box 0 (``vmember``
    and ``boxes`` unused)."""
    block = check_bbox_reduce(bbox_reduce) == "block"
    width = KERNEL_WIDTHS[kid]
    tpv = width if split else 1
    per_block = BLOCK // tpv

    def move(
        pos_in: wp.array(dtype=wp.vec3d),
        pos_out: wp.array(dtype=wp.vec3d),
        vel_out: wp.array(dtype=wp.vec3d),
        vel_prev: wp.array(dtype=wp.vec3d),
        facc: wp.array(dtype=Any),  # K1's membrane force accumulator: zeroed for the next step
        gvol: wp.array(dtype=Any),  # K1's constraint gradients: zeroed for the next step
        garea: wp.array(dtype=Any),
        u_box: wp.array(dtype=Any),
        st_base: wp.array(dtype=wp.int32),  # K1's stencil of X^n (this kernel's positions)
        st_w: wp.array(dtype=wp.vec4d),
        boxinfo: wp.array(dtype=wp.vec4i),
        bbox_out: wp.array(dtype=wp.int32),
        sums: wp.array(dtype=wp.float64),  # (2 P,) K1's (volume, area) per particle: zeroed here
        origin: wp.vec3d,
        n: wp.vec3i,
        box: wp.vec3i,
        x_bounded: int,
        use_prev: int,
        n_vert: int,
        vmember: wp.array(dtype=wp.int32),  # (N,) each vertex's particle (multi); empty for one particle
        boxes: int,
    ):
        if wp.static(pdl):
            grid_launch_dependents()
            grid_dependency_wait()
        tid = wp.tid()
        lane = tid % wp.block_dim()
        v = tid
        ia0 = int(0)
        if wp.static(split):
            sub = lane // wp.static(tpv)  # vertex within the block
            ia0 = lane - sub * wp.static(tpv)
            v = (tid // wp.static(BLOCK)) * wp.static(per_block) + sub
            if sub >= wp.static(per_block):
                v = n_vert  # idle lane
        part = wp.vec3d()
        x = wp.vec3d()
        mv = int(0)  # the vertex's particle (one particle: box 0, a constant)
        if tid == 0:
            nbx = int(1)  # one particle: box 0 only, a constant trip count
            if wp.static(multi):
                nbx = boxes
            for mb in range(nbx):
                b0 = boxinfo[wp.static(BOXINFO_SIZE) * mb]
                boxinfo[wp.static(BOXINFO_SIZE) * mb + 1] = wp.vec4i(b0[0], b0[1], b0[2], 1)
                sums[2 * mb] = wp.float64(0.0)  # K1's (volume, area) of particle mb
                sums[2 * mb + 1] = wp.float64(0.0)
        if v < n_vert:
            if ia0 == 0:
                facc[v] = facc.dtype()
                if gvol.shape[0] > 0:
                    gvol[v] = gvol.dtype()
                if garea.shape[0] > 0:
                    garea[v] = garea.dtype()
            if wp.static(multi):
                mv = vmember[v]
            b2 = boxinfo[wp.static(BOXINFO_SIZE) * mv + 2]
            ub = mv * box[0] * box[1] * box[2]  # the particle's box in u_box
            lo0 = b2[0]
            lo1 = b2[1]
            lo2 = b2[2]
            x = pos_in[v]
            # the stencil K1 evaluated at the same X^n (bitwise the values axis_stencil gives here;
            # loading 15 numbers is shorter than evaluating 12 weights in float64)
            bx = st_base[3 * v]
            by = st_base[3 * v + 1]
            bz = st_base[3 * v + 2]
            wx = st_w[3 * v]
            wy = st_w[3 * v + 1]
            wz = st_w[3 * v + 2]
            # lbib.ibm.interpolate.interpolate_velocity_kernel over the box (unrolled, no branch: a node
            # beyond a wall has weight 0 and reads a finite box entry)
            acc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
            for ja in range(wp.static(width // tpv)):
                ia = ja + ia0
                wa = pick4(wx, ia)
                li = wp.clamp(local_index(bx + ia, lo0, n[0], x_bounded), 0, box[0] - 1)
                for ib in range(wp.static(width)):
                    lj = wp.min(local_index(by + ib, lo1, n[1], 0), box[1] - 1)
                    wab = wa * wy[ib]
                    for ic in range(wp.static(width)):
                        lk = wp.min(local_index(bz + ic, lo2, n[2], 0), box[2] - 1)
                        acc = acc + wp.vec3d(u_box[ub + (lj * box[2] + lk) * box[0] + li]) * (wab * wz[ic])
            part = acc
        if wp.static(split):
            # the planes of each vertex, added in plane order from the block's tile of partial sums
            planes = wp.tile(part)  # shape (3, block): component, lane
            first_lane = lane - ia0
            tot = wp.vec3d(wp.tile_extract(planes, 0, first_lane), wp.tile_extract(planes, 1, first_lane),
                           wp.tile_extract(planes, 2, first_lane))
            for k in range(1, wp.static(tpv)):
                j = wp.min(first_lane + k, wp.static(BLOCK - 1))  # idle lanes read in range, unused
                tot = tot + wp.vec3d(wp.tile_extract(planes, 0, j), wp.tile_extract(planes, 1, j),
                                     wp.tile_extract(planes, 2, j))
            part = tot
        if wp.static(block):
            rel = wp.vec3d()
            lead = int(0)
        if v < n_vert and ia0 == 0:
            vel_out[v] = part
            dt = wp.float64(1.0)
            xn = x + dt * part
            if use_prev != 0:
                xn = x + dt * (wp.float64(1.5) * part - wp.float64(0.5) * vel_prev[v])
            pos_out[v] = xn
            if wp.static(block):
                rel = xn - origin
                lead = 1
            else:
                bbox_add(bbox_out, mv, xn - origin)  # the next step's integer bounding box
                if wp.static(multi):
                    bbox_add(bbox_out, bbox_particles(bbox_out), xn - origin)
        if wp.static(block):
            # the next step's integer bounding box, reduced over the block's vertices (whole blocks on
            # CUDA: move_threads)
            if wp.static(multi):
                first = tid - lane  # the block's vertices are [first, last]
                last = first + wp.block_dim() - 1
                if wp.static(split):
                    first = (tid // wp.static(BLOCK)) * wp.static(per_block)
                    last = first + wp.static(per_block - 1)
                block_bbox_add(bbox_out, vmember, v, rel, lead, first, wp.min(last, n_vert - 1), lane)
            else:
                block_bbox_add_one(bbox_out, rel, lead, lane)

    return wp.kernel(move, enable_backward=False, module="unique",
                     name="ibm_interp_advect" + ("_split" if split else "") + ("_block_bbox" if block else "")
                     + ("_pdl" if pdl else ""))


def _evaluable(terms) -> bool:
    """Whether K1/K2 evaluate every one of ``terms`` (a particle's): each of :data:`_SUPPORTED`, none
    twice, at most one in-plane law."""
    names = [t.name for t in terms]
    laws = [TERMS[nm].law for nm in names if nm in TERMS and TERMS[nm].law is not None]
    return all(nm in _SUPPORTED for nm in names) and len(set(names)) == len(names) and len(laws) <= 1


def native_terms(particle) -> list[dict] | None:
    """The terms K1/K2 evaluate themselves, by name, per particle of the immersed boundary (one dict
    for a :class:`bead_model.particles.ParticleModel`, one per member of a group), or None where they
    do not (then ``particle.compute_forces`` runs before K1). A group qualifies when its members are
    copies of one float64 particle (:func:`bead_model.batched.group.batchable_reason` is None: one
    mesh and term list, the parameters each member's own) whose terms K1/K2 know, and it has no
    interactions (terms over all members, e.g. a membrane repulsion: their forces come from the
    group's ``compute_forces``, which also evaluates the members' own terms, in its order)."""
    if isinstance(particle, ParticleGroup):
        if particle.interactions or batchable_reason(particle.members) is not None:
            return None
        members = particle.members
    else:
        members = [particle]
    if not all(_evaluable(m.terms) for m in members):
        return None
    return [{t.name: t for t in m.terms} for m in members]


class FusedStep:
    """Buffers and recorded launches of the fused coupled step of one :class:`IBMSolver`, launched as
    its :attr:`~lbib.coupled.IBMSolver.launch` says (:class:`lbib.launch.LaunchConfig`).

    ``launch.overlap`` (the overlapped step): K3 is split into a bulk launch, every node outside the
    particle's region (:data:`lbib.fluid.IBM_PARTS`, fixed by the input state's bounding box), and a
    region launch. The bulk needs nothing of the step's particle kernels, so on CUDA it runs on the
    solver's stream while a side stream of high priority runs K1 -> K2 -> region -> K4 beside it
    (fork at the start of the step, join at its end; in a CUDA graph the side stream's kernel nodes
    are given the device's greatest priority by :func:`lbib.graph_priority.prioritise`, so that their
    blocks are dispatched ahead of the bulk's queued ones). Each node is updated once, with the
    arithmetic of the serial step, so both give the same populations; on the CPU the launches run
    in order (bulk first).

    ``boxes``: one box per particle (the members of a :class:`ParticleGroup`, else 1), each of
    :attr:`box` nodes sized by ``max_extent`` (the largest member's); ``vmember`` (N,) int32 each
    vertex's particle (empty for one box)."""

    _native_groups = True
    """Whether a group of copies gets K1/K2's own terms (:func:`native_terms`); False: its
    ``compute_forces`` before K1 (the tests compare both)."""

    def __init__(self, solver, max_extent: float):
        s = solver
        self.overlap = s.launch.overlap
        self.side = (wp.Stream(s.device, priority=-1) if self.overlap and wp.get_device(s.device).is_cuda
                     else None)
        self.solver = s
        g = s.geometry
        d = s.device
        p = s.particle
        model = s.fluid.model
        self.box = box_size(g, max_extent)
        bx, by, bz = self.box
        nbox = bx * by * bz
        #: nodes of one particle box
        self.nbox = nbox
        #: particle boxes: one per member of a group
        self.boxes = len(s.members)
        #: the kernels' static switches: several particles (the one-particle kernels have box 0
        #: built in), and how the bounding boxes are reduced (LaunchConfig.bbox_reduce)
        self.multi = self.boxes > 1
        self.bbox_reduce = bbox_reduce_for(s.launch.bbox_reduce, self.multi, wp.get_device(d).is_cuda)
        owner = (np.repeat(np.arange(self.boxes, dtype=np.int32), [m.n_vertices for m in s.members])
                 if self.boxes > 1 else np.zeros(0, dtype=np.int32))
        self.vmember = wp.array(owner, dtype=wp.int32, device=d)
        per = native_terms(p) if self._native_groups or not isinstance(p, ParticleGroup) else None
        #: K1/K2 evaluate the particle's terms (each member's, of a group of copies): no compute_forces
        self.native = per is not None
        terms = per[0] if self.native else {}
        #: the terms K1/K2 evaluate by name (a group's: its first member's; ``per_member`` each member's)
        self.terms = terms
        self.per_member = per if self.native else []
        laws = [TERMS[nm].law for nm in terms if TERMS[nm].law is not None]
        #: the in-plane membrane law K1 evaluates (a key of :data:`_LAWS`), None without one
        self.law = laws[0] if laws else None
        self.vec = p.vec_type
        T = p.dtype
        self.acc = wp.zeros(p.n_vertices, dtype=self.vec, device=d)
        self.sums = wp.zeros(2 * self.boxes, dtype=wp.float64, device=d)  # (volume, area) per particle
        self.boxinfo = wp.zeros(BOXINFO_SIZE * self.boxes, dtype=wp.vec4i, device=d)
        self.box_force = wp.zeros(self.boxes * nbox, dtype=model.vec3, device=d)
        self.u_box = wp.zeros(self.boxes * nbox, dtype=model.vec3, device=d)  # finite everywhere, always
        # each vertex's stencil at X^n, per axis: written by K1, read by K2 and K4 of the same step
        self.st_base = wp.zeros(3 * p.n_vertices, dtype=wp.int32, device=d)
        self.st_w = wp.zeros(3 * p.n_vertices, dtype=wp.vec4d, device=d)
        self.toggles = wp.zeros(self.boxes * nbox if s.marker is not None else 0, dtype=wp.int32, device=d)
        if s.marker is not None:
            if tuple(s.marker.box) != self.box or s.marker.boxes != self.boxes:
                raise RuntimeError(f"internal: marker boxes {s.marker.boxes} x {s.marker.box} != particle boxes "
                                   f"{self.boxes} x {self.box}")
            self.count, self.flags, self.overflow = s.marker.count, s.marker.flags, s.marker.overflow
            self.marker_lo = s.marker.lo
        else:
            self.count = wp.zeros(1, dtype=wp.int32, device=d)
            self.flags = wp.zeros(0, dtype=wp.int32, device=d)
            self.overflow = wp.zeros(1, dtype=wp.int32, device=d)
            self.marker_lo = wp.zeros(3 * self.boxes, dtype=wp.int32, device=d)
        # per-term data (empty arrays where a term is absent)
        ei = wp.zeros(0, dtype=wp.int32, device=d)
        self._ei = ei
        tris = p.triangles if p.triangles is not None else wp.zeros(0, dtype=wp.vec3i, device=d)
        self.tris = tris
        self.n_tri = 0 if p.triangles is None else p.triangles.shape[0]
        mem = next((t for nm, t in terms.items() if TERMS[nm].law is not None), None)
        dih = terms.get("dihedral_bending")
        vol, area, ext = terms.get("volume"), terms.get("area"), terms.get("external_force")
        self.flags_terms = (self.law, dih is not None, vol is not None, area is not None)
        V4 = {wp.float32: wp.vec4f, wp.float64: wp.vec4d}[T]
        # the law's reference data, shear modulus and second parameter (Skalak's C; 0 for neo-Hookean)
        self._membrane_args = ([mem.dm_inv, mem.area0, T(mem.shear_modulus), T(mem.law_parameter())]
                               if mem is not None else
                               [wp.zeros(0, dtype=V4, device=d), wp.zeros(0, dtype=T, device=d), T(0.0), T(0.0)])
        self._dih_args = ([dih.hinges, dih.theta0, T(dih.kappa)] if dih is not None else
                          [wp.zeros(0, dtype=wp.vec4i, device=d), wp.zeros(0, dtype=T, device=d), T(0.0)])
        self.n_hinge = dih.count if dih is not None else 0
        # per-vertex constraint gradients of K1 (6 dV/dx, 2 dA/dx), read by K2, cleared by K4
        self.gvol = wp.zeros(p.n_vertices if vol is not None else 0, dtype=self.vec, device=d)
        self.garea = wp.zeros(p.n_vertices if area is not None else 0, dtype=self.vec, device=d)
        self._vol_args = ([T(vol.modulus / vol.v0), wp.float64(vol.v0)] if vol is not None else
                          [T(0.0), wp.float64(0.0)])
        self._area_args = ([T(area.modulus / area.a0), wp.float64(area.a0)] if area is not None else
                           [T(0.0), wp.float64(0.0)])
        self._f_each = (self.vec(*(ext.total_force / ext.n_vertices).tolist()) if ext is not None
                        else self.vec())
        self.has_ext = ext is not None
        self._member_arrays(T, d)
        self._counter = tuple(float(v) for v in (s._counter if s.counter_force else (0.0, 0.0, 0.0)))
        self._pos_model = None
        if not self.native and p.vec_type is not wp.vec3d:
            self._pos_model = p.zeros_forces()

    def _member_arrays(self, T, d) -> None:
        """The per-member data of a group of copies whose terms K1/K2 evaluate (``multi`` and
        ``native``): each member's reference arrays back to back (the law's ``dm_inv``, ``area0`` per
        triangle in the group's triangle order; the hinges shifted by the member's vertex offset and
        their ``theta0``) and its parameters as ``(P,)`` arrays (K1: shear modulus, the law's second
        parameter, kappa; K2: k_v / V0, V0, k_a / A0, A0, the external force per vertex), in the
        particle's dtype (V0, A0 float64). Otherwise the ``(P,)`` arrays are empty and K1/K2 read
        the scalars."""
        V4 = {wp.float32: wp.vec4f, wp.float64: wp.vec4d}[T]
        arr = lambda v, dt=T: wp.array(np.asarray(v), dtype=dt, device=d)  # noqa: E731
        empty = lambda dt=T: wp.zeros(0, dtype=dt, device=d)  # noqa: E731
        self._member_k1 = [empty(), empty(), empty()]
        self._member_k2 = [empty(), empty(wp.float64), empty(), empty(wp.float64), empty(self.vec)]
        if not (self.multi and self.native):
            return
        per = self.per_member
        offsets = self.solver.particle.offsets
        law, dih, vol, area = self.flags_terms
        each = lambda name: [m[name] for m in per]  # noqa: E731
        if law is not None:
            mems = each(next(nm for nm in self.terms if TERMS[nm].law is not None))
            self._membrane_args[:2] = [arr(np.concatenate([t.dm_inv.numpy() for t in mems]), V4),
                                       arr(np.concatenate([t.area0.numpy() for t in mems]))]
            self._member_k1[:2] = [arr([t.shear_modulus for t in mems]), arr([t.law_parameter() for t in mems])]
        if dih:
            hs = each("dihedral_bending")
            self._dih_args[:2] = [
                arr(np.concatenate([t.hinges.numpy() + np.int32(o) for t, o in zip(hs, offsets)]), wp.vec4i),
                arr(np.concatenate([t.theta0.numpy() for t in hs]))]
            self._member_k1[2] = arr([t.kappa for t in hs])
            self.n_hinge = sum(t.count for t in hs)
        if vol:
            vs = each("volume")
            self._member_k2[:2] = [arr([t.modulus / t.v0 for t in vs]), arr([t.v0 for t in vs], wp.float64)]
        if area:
            a_s = each("area")
            self._member_k2[2:4] = [arr([t.modulus / t.a0 for t in a_s]), arr([t.a0 for t in a_s], wp.float64)]
        if self.has_ext:
            self._member_k2[4] = arr(np.stack([t.total_force / t.n_vertices for t in each("external_force")]),
                                     self.vec)

    # ---- per-state integer bounding boxes ----------------------------------------------------
    def bbox(self, state) -> wp.array:
        """The state's ``(6 S,)`` int32 bounding boxes, one per particle and with several their union
        (``S = bbox_slots(boxes)``, :func:`lbib.box.bbox_slots`; :attr:`lbib.coupled.IBMState.bbox`),
        allocated on first use."""
        size = BBOX_SIZE * bbox_slots(self.boxes)
        if state.bbox is None:
            state.bbox = wp.zeros(size, dtype=wp.int32, device=self.solver.device)
        elif state.bbox.shape != (size,):
            raise ValueError(f"FusedStep.bbox: the state's bbox has shape {state.bbox.shape}, this solver's "
                             f"{self.boxes} box(es) need ({size},)")
        return state.bbox

    def scratch_arrays(self) -> dict:
        """The solver-side buffers of the fused step that outlive a launch, by name (device arrays):
        ``boxinfo`` ``(5 boxes,)`` vec4i (per box :data:`lbib.box.BOXINFO_SIZE` entries: its origin
        as the fluid kernel reads it, the previous step's and its validity, the unwrapped origin, the
        previous bounding box), ``box_force`` ``(boxes B,)`` vec3 of the fluid dtype (zero between
        steps), ``overflow`` ``(1,)`` int32 (sticky: a particle outgrew its box).
        :meth:`refresh` recomputes all but ``overflow`` from the state at every ``run``/``step`` call,
        so a trajectory does not depend on them; checkpoints save them for a complete picture."""
        return {"boxinfo": self.boxinfo, "box_force": self.box_force, "overflow": self.overflow}

    def refresh(self, state) -> None:
        """Start of a run/step call: counters, bounding box of ``state``'s positions, the dense
        force field reset to the uniform part (so the field is exact whatever happened before)."""
        s = self.solver
        d = s.device
        bb = self.bbox(state)
        n = max(3 * bbox_slots(self.boxes), s.particle.n_vertices, self.boxes * self.nbox)
        wp.launch(_refresh_kernel, dim=n, inputs=[bb, self.sums, self.count, self.boxinfo, self.acc,
                                                  self.box_force, self.toggles, self.gvol, self.garea, self.boxes],
                  device=d)
        if s.particle.n_vertices > 0:
            self.reduce_bbox(state.positions, bb)
        force = state.fluid.force
        if any(v != 0.0 for v in self._counter):
            model = s.fluid.model
            wp.launch(_fill_kernel, dim=force.shape[0], inputs=[model.vec3(*self._counter), force], device=d)
        else:
            force.zero_()

    def reduce_bbox(self, positions: wp.array, bbox: wp.array) -> None:
        """Reduce ``positions`` ``(N,)`` vec3d (lattice units) into ``bbox`` ``(6 boxes,)`` int32, each
        particle's ``min ceil(X_a - o_a)`` and ``max floor(X_a - o_a)`` (node-index units; atomic min
        and max into what ``bbox`` holds, the reset's sentinels at the start of a call), with
        :func:`bbox_kernel` as ``launch.bbox_reduce`` says."""
        s = self.solver
        n = s.particle.n_vertices
        kernel = bbox_kernel(self.multi, self.bbox_reduce)
        inputs = [positions, s.geometry.origin_vec, bbox, self.vmember, n]
        if self.bbox_reduce == "block":
            wp.launch(kernel, dim=block_dim_round(n, s.device), inputs=inputs, device=s.device, block_dim=BLOCK)
        else:
            wp.launch(kernel, dim=n, inputs=inputs, device=s.device)

    # ---- recorded launches of one step ---------------------------------------------------------
    def plan(self, s_in, s_out, first: bool) -> list:
        s = self.solver
        g = s.geometry
        d = s.device
        p = s.particle
        model = s.fluid.model
        interior = s.marker is not None
        law, dih, vol, area = self.flags_terms
        bb_in, bb_out = self.bbox(s_in), self.bbox(s_out)
        n = wp.vec3i(g.nx, g.ny, g.nz)
        box = wp.vec3i(*self.box)
        origin = g.origin_vec
        nt = self.n_tri if (law is not None or vol or area or interior) else 0
        nh = self.n_hinge if dih else 0
        cp = s.launch.chain_pdl
        k1 = prep_kernel(law, dih, vol, area, interior, s.kernel, cp, self.multi)
        nv = p.n_vertices
        launches = [wp.launch(k1, dim=block_dim_round(k1_threads(nt, nh, nv, interior), d), inputs=[
            s_in.positions, self.acc, self.tris, *self._membrane_args, *self._dih_args, *self._member_k1,
            self.sums, self.gvol,
            self.garea, bb_in, bb_out, self.count, self.overflow, self.toggles, self.st_base, self.st_w,
            origin, n, box, g.x_bounded, nt, nh, nv, self.vmember, self.boxes],
            device=d, record_cmd=True, block_dim=BLOCK)]
        ncol = self.boxes * self.box[1] * self.box[2] if interior else 0
        coop = wp.get_device(d).is_cuda
        k2 = finish_kernel(s.kernel, vol, area, self.has_ext, interior, coop, self.overlap, cp, self.multi)
        width = KERNEL_WIDTHS[s.kernel]
        vert_threads = block_dim_round(width * width * nv, d)
        col_threads = ncol * (BLOCK if coop else 1)
        launches.append(wp.launch(k2, dim=max(1, vert_threads + col_threads), inputs=[
            s_in.positions, self.acc, s._forces, self.gvol, self.garea, self.sums, *self._vol_args,
            *self._area_args, self._f_each, *self._member_k2, bb_in, self.boxinfo, self.marker_lo, self.box_force,
            self.st_base, self.st_w, self.toggles, self.flags, self.count, self.overflow, origin, n, box,
            g.x_bounded, p.n_vertices, vert_threads, self.vmember, self.boxes], device=d, record_cmd=True,
            block_dim=BLOCK))

        def k3(part):  # the region launch is one of the particle's chain (LaunchConfig.coupled_fluid_launch)
            return record_ibm_stream_collide(
                model, s_in.fluid, s_out.fluid, self.box_force, self.u_box, self.boxinfo, self.box,
                counter=self._counter, interior=None if not interior else tuple(s.interior_total),
                flags=self.flags if interior else None, count=self.count if interior else None,
                part=part, bbox=bb_in if part != "all" else None, launch=s.launch.coupled_fluid_launch(part),
                boxes=self.boxes)

        launches.append(k3("region" if self.overlap else "all"))
        if p.n_vertices > 0:
            launches.append(self.move_launch(s_in, s_out, first, split=wp.get_device(d).is_cuda))
        if self.overlap:
            launches.append(k3("bulk"))  # last: :meth:`issue` runs it on the main stream
        return launches

    def issue(self, launches: list, s_in) -> None:
        """Run one step's recorded launches (:meth:`plan`) of the input state ``s_in``, after its
        :meth:`pre_launch`: in order; or, overlapped, the bulk (the last launch) on the device's
        current stream and :meth:`pre_launch` and the others on the side stream beside it, forked
        from and joined into the current stream (on the CPU: bulk first, then the rest). The bulk
        reads nothing :meth:`pre_launch` writes, so the force terms K1/K2 do not evaluate (a group's
        interactions and members, one launch per term) are the chain's, not a wait before the bulk."""
        if not self.overlap:
            self.pre_launch(s_in)
            for launch in launches:
                launch.launch()
            return
        *chain, bulk = launches
        if self.side is None:
            bulk.launch()
            self.pre_launch(s_in)
            for launch in chain:
                launch.launch()
            return
        main = wp.get_stream(self.solver.device)
        self.side.wait_stream(main)  # fork: the chain starts once the previous step is done
        with wp.ScopedStream(self.side, sync_enter=False):
            self.pre_launch(s_in)
        for launch in chain:
            launch.launch(stream=self.side)
        bulk.launch()
        main.wait_stream(self.side)  # join: the next step needs both

    def bulk_blocks(self) -> int:
        """CUDA blocks of the bulk launch (the fluid kernel over every node): the kernel nodes of a
        captured overlapped step with fewer blocks are the side stream's, given the high priority."""
        s = self.solver
        return -(-s.fluid.model.ncell // int(s.launch.block_dim))

    def move_launch(self, s_in, s_out, first: bool, split: bool):
        """The recorded K4 of ``s_in -> s_out`` (``split``: :func:`move_kernel`'s CUDA form)."""
        s = self.solver
        g = s.geometry
        d = s.device
        p = s.particle
        n = wp.vec3i(g.nx, g.ny, g.nz)
        box = wp.vec3i(*self.box)
        origin = g.origin_vec
        ab2 = s._ab2  # U^{n-1} is the input state's velocities (read only: the state holds the history)
        vel_prev = s_in.velocities
        bb_out = self.bbox(s_out)
        k4 = move_kernel(s.kernel, split, s.launch.chain_pdl, self.multi, self.bbox_reduce)
        return wp.launch(k4, dim=move_threads(p.n_vertices, s.kernel, split, d), inputs=[
            s_in.positions, s_out.positions, s_out.velocities, vel_prev, self.acc, self.gvol, self.garea,
            self.u_box, self.st_base, self.st_w, self.boxinfo, bb_out, self.sums, origin, n, box, g.x_bounded, int(ab2 and not first),
            p.n_vertices, self.vmember, self.boxes], device=d, record_cmd=True, block_dim=BLOCK)

    def pre_launch(self, s_in) -> None:
        """Force terms K1/K2 do not evaluate: ``particle.compute_forces`` into the accumulator (nothing
        where :attr:`native`, a group of copies without interactions included)."""
        if self.native:
            return
        p = self.solver.particle
        if self._pos_model is not None:
            copy_positions(s_in.positions, self._pos_model)
            p.compute_forces(self._pos_model, self.acc)
        else:
            p.compute_forces(s_in.positions, self.acc)
