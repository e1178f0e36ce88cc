"""The fluid's Warp kernels: the fused pull stream-collide step, built from one operator per concern.

One step is a single pass: every node pulls f_q from node x - c_q (or the bounce-back/specular
partner where x - c_q lies beyond a wall), computes rho and the half-force-corrected velocity

    rho = sum_q f_q,    u = (sum_q c_q f_q + F/2) / rho,    F = g + force(x),

collides (BGK or TRT with Guo forcing, :mod:`lbib.collision`) and writes f_q*. Per node it reads 19
and writes 19 populations, plus the force field when the model has one and rho, u only when asked.

:func:`stream_collide_kernel` composes the step from operators, each a Warp function built for one
static configuration and called through ``wp.static``, so that a kernel compiles exactly the code of
its configuration and never branches on it at run time (the operators of XLB's Warp backend are
fused the same way):

1. :func:`node_operator`: which node a thread updates (the lattice in either sweep direction, or
   the particle's region, :mod:`lbib.fluid.region`);
2. :func:`box_force_operator`: the force the particle's box puts on the node (IBM modes);
3. :func:`pull_operator`: the pull of the 19 populations with the wall conditions;
4. :func:`collide_operator`: moments, the node's force and the collision;
5. :func:`bulk_skip_operator`: whether a bulk launch leaves the node to the region launch;
6. :func:`write_operator`: the populations, rho and u, and the box's write-back.

Every kernel is generic over the arithmetic dtype float32/float64; populations go through the
storage format's load and store functions (:mod:`lbib.storage`), element (q, c) at
``data[q * ncell + c]``.
"""
from __future__ import annotations

import functools
from typing import Any

import warp as wp

from ..box import BOXINFO_SIZE
from ..collision import get_collision
from ..graph_priority import grid_dependency_wait, grid_launch_dependents
from ..lattice import CX, CY, CZ, MIRROR_X, OPP, W_DEN, density_shift, equilibrium, half_force_momentum, momentum
from ..storage import get_storage, static_accessors
from .indexing import exact_quotient
from .region import (IBM_BOX_INTERIOR, IBM_NONE, IBM_PARTS, PART_ALL, PART_BULK, PART_REGION, ibm_region_lo,
                     ibm_region_size, region_test, union_test)


def _accessors(storage: str, access: tuple, static_ncell: int):
    # the storage's population accessors, or with static_ncell > 0 the native ones with it compiled in
    if static_ncell:
        return static_accessors(access[0], access[1], static_ncell)
    return get_storage(storage).accessors(*access)


# ----------------------------------------------------------------------------------------------
# 1. The node of a thread
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def node_operator(part: int, x_periodic: bool, boxes: int = 1, static_shape: bool = False):
    """``node(t, nx, ny, nz, inv_nz, inv_ny, inv_nx, reverse, box, bbox) -> (c, i, j, k, live)``: the
    flat index and the (i, j, k) of the node thread ``t`` updates; ``live = 0`` where the thread has
    none (a constant on each path, so that the kernel's test of it compiles into the branch itself).

    ``part`` "all" or "bulk" (:data:`lbib.fluid.region.IBM_PARTS`): thread t updates node t, or node
    ncell - 1 - t with ``reverse`` != 0 (:data:`lbib.launch.SWEEPS`); c -> (i, j, k) by two exact
    float64 products (:func:`lbib.fluid.indexing.exact_quotient`, ``inv_* = division_factor(n_*)``)
    instead of two integer divisions (a few instructions instead of about forty). ``part`` "region":
    thread t -> node of this step's region, z fastest as the lattice, whose origin and size follow
    from the input state's integer bounding box ``bbox`` and the box size ``box``; the launch has the
    threads of the largest region, the rest (and, on a walled x axis, nodes beyond a wall) get none.
    With ``boxes`` = P > 1 particles the region launch has P times those threads, thread t one of
    region ``m = t // prod(min(box_a + 2, n_a))`` (particle m's bounding box at ``bbox[6 m]``), and
    a node that also lies in the region of a particle ``q < m`` is left to that region's thread
    (none here): each node is updated once. ``static_shape`` ("all" and "bulk"): the sizes are
    compile-time constants and c -> (i, j, k) two integer divisions by constants (the same exact
    quotients, which the compiler turns into multiplications)."""
    if part == PART_REGION:
        in_region = region_test(x_periodic)

        @wp.func
        def member_region_node(t: int, m: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                               inv_nx: wp.float64, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
            xb = int(1)
            if wp.static(x_periodic):
                xb = 0
            rx = ibm_region_size(bbox, m, 0, nx, box[0])
            ry = ibm_region_size(bbox, m, 1, ny, box[1])
            rz = ibm_region_size(bbox, m, 2, nz, box[2])
            if t >= rx * ry * rz:
                return 0, 0, 0, 0, 0
            kk = t % rz
            tt = t // rz
            jj = tt % ry
            i = ibm_region_lo(bbox, m, 0, nx, box[0], xb, inv_nx) + tt // ry
            if wp.static(x_periodic):
                i = wp.where(i >= nx, i - nx, i)
            else:
                if i < 0 or i >= nx:
                    return 0, 0, 0, 0, 0
            j = ibm_region_lo(bbox, m, 1, ny, box[1], 0, inv_ny) + jj
            j = wp.where(j >= ny, j - ny, j)
            k = ibm_region_lo(bbox, m, 2, nz, box[2], 0, inv_nz) + kk
            k = wp.where(k >= nz, k - nz, k)
            return (i * ny + j) * nz + k, i, j, k, 1

        if boxes == 1:

            @wp.func
            def region_node(t: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                            inv_nx: wp.float64, reverse: int, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
                return member_region_node(t, 0, nx, ny, nz, inv_nz, inv_ny, inv_nx, box, bbox)

            return region_node

        @wp.func
        def owned_region_node(t: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                              inv_nx: wp.float64, reverse: int, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
            per = wp.min(box[0] + 2, nx) * wp.min(box[1] + 2, ny) * wp.min(box[2] + 2, nz)
            m = t // per
            if m >= wp.static(boxes):
                return 0, 0, 0, 0, 0
            c, i, j, k, live = member_region_node(t - m * per, m, nx, ny, nz, inv_nz, inv_ny, inv_nx, box, bbox)
            for q in range(wp.static(boxes - 1)):
                if q < m and live != 0:
                    if in_region(bbox, q, i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box) != 0:
                        live = 0  # owned by the lower-index region q
            return c, i, j, k, live

        return owned_region_node

    @wp.func
    def lattice_node(t: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                     inv_nx: wp.float64, reverse: int, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
        c = t
        if reverse != 0:
            c = nx * ny * nz - 1 - c
        if wp.static(static_shape):
            q = c // nz
            k = c - q * nz
            i = q // ny
            return c, i, q - i * ny, k, 1
        q = exact_quotient(c, inv_nz)
        k = c - q * nz
        i = exact_quotient(q, inv_ny)
        j = q - i * ny
        return c, i, j, k, 1

    return lattice_node


# ----------------------------------------------------------------------------------------------
# 2. The particle box's force on the node
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def box_force_operator(ibm: int, part: int, x_periodic: bool, boxes: int = 1):
    """``force_at(i, j, k, nx, ny, nz, box_force, flags, count, boxinfo, box, interior, counter) ->
    (lidx, in_prev, field)``: the node's box-local index (-1 outside this step's box), whether it lay
    in the previous step's box (1) and the force density the box adds to g there.

    Inside the box (origin ``boxinfo[0]``, periodic axes stored wrapped; size ``box``): the spread
    force ``box_force[lidx]``, plus ``interior / count[0]`` on the enclosed nodes (``flags[lidx] ==
    1``, mode :data:`~lbib.fluid.region.IBM_BOX_INTERIOR`), plus the uniform ``counter``; elsewhere
    ``counter``. ``in_prev`` tests the previous step's box (``boxinfo[1]``, valid where its w is 1).
    Without the box (no IBM mode, or a bulk launch, which adds only ``counter``): (-1, 0, counter).

    ``boxes`` = P > 1 particle boxes (box m: origins ``boxinfo[5 m]``, ``boxinfo[5 m + 1]``, its
    ``B = box_x box_y box_z`` entries of ``box_force`` and ``flags`` at ``[m B, (m + 1) B)``): ``lidx``
    is a vector of P indices into those arrays (-1 where the node is outside box m), the force the
    sum over the boxes holding the node, in box order, plus ``counter``; ``in_prev`` is 1 where the
    node lies in no box of this step but in one of the previous step's."""
    if ibm == IBM_NONE or part == PART_BULK:

        @wp.func
        def uniform_force(i: int, j: int, k: int, nx: int, ny: int, nz: int, box_force: wp.array(dtype=Any),
                          flags: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                          boxinfo: wp.array(dtype=wp.vec4i), box: wp.vec3i, interior: wp.vec3d, counter: Any):
            return int(-1), int(0), counter

        return uniform_force

    interior_mode = ibm == IBM_BOX_INTERIOR

    @wp.func
    def box_local(i: int, j: int, k: int, nx: int, ny: int, nz: int, b0: wp.vec4i, box: wp.vec3i):
        # box-local index of node (i, j, k) in the box of origin b0 (periodic axes wrapped), or -1
        r = int(-1)
        li = i - b0[0]
        if wp.static(x_periodic):
            li = wp.where(li < 0, li + nx, li)
        lj = j - b0[1]
        lj = wp.where(lj < 0, lj + ny, lj)
        lk = k - b0[2]
        lk = wp.where(lk < 0, lk + nz, lk)
        if li >= 0 and li < box[0] and lj < box[1] and lk < box[2]:
            r = (lj * box[2] + lk) * box[0] + li
        return r

    if boxes == 1:

        @wp.func
        def force_at(i: int, j: int, k: int, nx: int, ny: int, nz: int, box_force: wp.array(dtype=Any),
                     flags: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     boxinfo: wp.array(dtype=wp.vec4i), box: wp.vec3i, interior: wp.vec3d, counter: Any):
            in_prev = int(0)
            field = counter
            b1 = boxinfo[1]
            lidx = box_local(i, j, k, nx, ny, nz, boxinfo[0], box)
            if lidx >= 0:
                fb = box_force[lidx]
                if wp.static(interior_mode):
                    if flags[lidx] == 1:
                        fb = fb + type(fb)(interior / wp.float64(count[0]))
                field = fb + counter
            elif b1[3] != 0:
                if box_local(i, j, k, nx, ny, nz, b1, box) >= 0:
                    in_prev = 1
            return lidx, in_prev, field

        return force_at

    @wp.func
    def force_at_boxes(i: int, j: int, k: int, nx: int, ny: int, nz: int, box_force: wp.array(dtype=Any),
                       flags: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                       boxinfo: wp.array(dtype=wp.vec4i), box: wp.vec3i, interior: wp.vec3d, counter: Any):
        nb = box[0] * box[1] * box[2]
        lidx = wp.vector(length=wp.static(boxes), dtype=int)
        hit = int(0)
        prev = int(0)
        total = counter
        for m in range(wp.static(boxes)):
            lm = box_local(i, j, k, nx, ny, nz, boxinfo[wp.static(BOXINFO_SIZE) * m], box)
            lidx[m] = -1
            if lm >= 0:
                lidx[m] = m * nb + lm
                fb = box_force[m * nb + lm]
                if wp.static(interior_mode):
                    if flags[m * nb + lm] == 1:
                        fb = fb + type(fb)(interior / wp.float64(count[0]))
                if hit == 0:
                    total = fb
                else:
                    total = total + fb
                hit = 1
            else:
                b1 = boxinfo[wp.static(BOXINFO_SIZE) * m + 1]
                if b1[3] != 0:
                    if box_local(i, j, k, nx, ny, nz, b1, box) >= 0:
                        prev = 1
        field = counter
        in_prev = int(0)
        if hit != 0:
            field = total + counter
        else:
            in_prev = prev
        return lidx, in_prev, field

    return force_at_boxes


# ----------------------------------------------------------------------------------------------
# 3. Pull streaming with the wall conditions
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def pull_operator(walls: str, storage: str, access: tuple, static_ncell: int = 0):
    """``pull(f_in, c, i, j, k, nx, ny, nz, uw_lo, uw_hi) -> vec19``: the 19 populations node c pulls
    from ``f_in``, in the arithmetic precision (the type of ``uw_lo``).

    f_q comes from node x - c_q: periodic wrap along y and z (and x with ``walls="none"``) by offsets
    chosen without '%'. Beyond x = -d (``walls`` "two" or "one"): halfway bounce-back, the partner
    f*_{opp q} of this node plus the moving-wall term 6 w_q c_qy ``uw_lo`` (``uw_lo = rho_w u_w``);
    beyond x = +d: the same with ``uw_hi`` ("two"), or the specular partner with c_x = +1 from
    (i, j - c_qy, k - c_qz) ("one"). Each wall population is one load of either element
    (``load_select``). ``static_ncell`` > 0: the native storage's accessors with that node count
    compiled in (:func:`lbib.storage.static_accessors`)."""
    load, load_select, _ = _accessors(storage, access, static_ncell)
    lo_wall = walls != "none"
    hi_bounce = walls == "two"
    hi_mirror = walls == "one"
    x_periodic = walls == "none"

    @wp.func
    def pull(f_in: wp.array2d(dtype=Any), c: int, i: int, j: int, k: int, nx: int, ny: int, nz: int,
             uw_lo: Any, uw_hi: Any):
        syz = ny * nz
        # offsets c(source) - c of the pull x - c_q along each axis, periodic wrap without '%'
        oz_p = wp.where(k == 0, nz - 1, -1)  # cz = +1: source k - 1
        oz_m = wp.where(k == nz - 1, 1 - nz, 1)  # cz = -1: source k + 1
        oy_p = wp.where(j == 0, syz - nz, -nz)
        oy_m = wp.where(j == ny - 1, nz - syz, nz)
        ox_p = -syz
        ox_m = syz
        if wp.static(x_periodic):
            ox_p = wp.where(i == 0, (nx - 1) * syz, -syz)
            ox_m = wp.where(i == nx - 1, (1 - nx) * syz, syz)
        at_lo = i == 0
        at_hi = i == nx - 1
        fl = wp.vector(length=19, dtype=type(uw_lo))
        for q in range(wp.static(19)):
            off_yz = 0
            if wp.static(CY[q] == 1):
                off_yz = off_yz + oy_p
            if wp.static(CY[q] == -1):
                off_yz = off_yz + oy_m
            if wp.static(CZ[q] == 1):
                off_yz = off_yz + oz_p
            if wp.static(CZ[q] == -1):
                off_yz = off_yz + oz_m
            if wp.static(CX[q] == 1 and lo_wall):
                # beyond x = -d: bounce-back of the partner at this node (+ moving-wall term)
                val = wp.static(load_select)(f_in, q, c + ox_p + off_yz, wp.static(OPP[q]), c, at_lo)
                if wp.static(CY[q] != 0):
                    mw = type(uw_lo)(wp.static(6.0 * CY[q])) / type(uw_lo)(wp.static(W_DEN[q])) * uw_lo
                    val = val + wp.where(at_lo, mw, type(uw_lo)(0.0))
                fl[q] = val
            elif wp.static(CX[q] == -1 and hi_bounce):
                val = wp.static(load_select)(f_in, q, c + ox_m + off_yz, wp.static(OPP[q]), c, at_hi)
                if wp.static(CY[q] != 0):
                    mw = type(uw_lo)(wp.static(6.0 * CY[q])) / type(uw_lo)(wp.static(W_DEN[q])) * uw_hi
                    val = val + wp.where(at_hi, mw, type(uw_lo)(0.0))
                fl[q] = val
            elif wp.static(CX[q] == -1 and hi_mirror):
                # beyond x = +d: specular reflection, the partner with cx = +1 from (i, j - cy, k - cz)
                fl[q] = wp.static(load_select)(f_in, q, c + ox_m + off_yz, wp.static(MIRROR_X[q]), c + off_yz, at_hi)
            else:
                off = off_yz
                if wp.static(CX[q] == 1):
                    off = off + ox_p
                if wp.static(CX[q] == -1):
                    off = off + ox_m
                fl[q] = wp.static(load)(f_in, q, c + off)
        return fl

    return pull


# ----------------------------------------------------------------------------------------------
# 4. Moments, force and collision
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def collide_operator(collision: str, forcing: bool, dense_field: bool, box_field: bool):
    """``collide(fl, c, force, field, g, om_p, om_m) -> (rho, u, post)``: rho = 1 + sum (f_q - w_q),
    the half-force-corrected u and the post-collision populations of :mod:`lbib.collision`'s
    ``collision`` operator. With ``forcing`` (Guo forcing compiled in) the force is F = g, plus the
    dense field ``force[c]`` (``dense_field``), plus the box's ``field`` (``box_field``, the IBM
    modes); without it u = sum c_q f_q / rho."""
    op = get_collision(collision)
    collide_fn = op.collide_forced if forcing else op.collide

    @wp.func
    def collide(fl: Any, c: int, force: wp.array(dtype=Any), field: Any, g: Any, om_p: Any, om_m: Any):
        drho = density_shift(fl)
        rho = type(om_p)(1.0) + drho
        inv_rho = type(om_p)(1.0) / rho
        mom = momentum(fl)
        if wp.static(forcing):
            F = g
            if wp.static(dense_field):
                F = F + force[c]
            if wp.static(box_field):
                F = F + field
            u = (mom + type(om_p)(0.5) * F) * inv_rho
            post = wp.static(collide_fn)(fl, drho, u, F, om_p, om_m)
        else:
            u = mom * inv_rho
            post = wp.static(collide_fn)(fl, drho, u, om_p, om_m)
        return rho, u, post

    return collide


# ----------------------------------------------------------------------------------------------
# 5. The bulk launch leaves the region's nodes to the region launch
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def bulk_skip_operator(part: int, x_periodic: bool, boxes: int = 1):
    """``skip(i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box, bbox) -> int``: 1 where a bulk launch
    must not store the node because it lies in a particle's region (:data:`IBM_PARTS`; of any of
    the ``boxes`` particles), else 0; always 0 for the other parts. With several particles the
    union of their boxes (:func:`lbib.fluid.region.union_test`, slot ``boxes`` of ``bbox``) is tested
    first, and a node outside it needs no test of a region. The kernel calls it after the
    collision, so that on CUDA the bounding-box loads do not delay the pull (their values are not
    live across the collision), or, in its ``early_exit`` form (the CPU's, whose threads run one
    after the other), before the pull, returning at once at a region's node."""
    if part != PART_BULK:

        @wp.func
        def store_all(i: int, j: int, k: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                      inv_nx: wp.float64, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
            return int(0)

        return store_all

    in_region = region_test(x_periodic)
    in_union = union_test(x_periodic)

    @wp.func
    def in_any_region(i: int, j: int, k: int, nx: int, ny: int, nz: int, inv_nz: wp.float64, inv_ny: wp.float64,
                      inv_nx: wp.float64, box: wp.vec3i, bbox: wp.array(dtype=wp.int32)):
        r = int(0)
        near = int(1)
        if wp.static(boxes > 1):  # outside the union's nodes (most of the lattice) no region needs a test
            near = in_union(bbox, wp.static(boxes), i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box)
        if near != 0:
            for m in range(wp.static(boxes)):
                if r == 0:  # the first region holding the node settles it
                    r = in_region(bbox, m, i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box)
        return r

    return in_any_region


# ----------------------------------------------------------------------------------------------
# 6. The node's outputs
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def write_operator(storage: str, access: tuple, write_macro: bool, box_field: bool, boxes: int = 1,
                   static_ncell: int = 0):
    """``write(f_out, c, post, skip, rho_out, u_out, rho, u, force, box_force, lidx, in_prev, field,
    counter)``: store the post-collision populations of node c unless ``skip``; with
    ``write_macro`` rho and u at c; with ``box_field`` (the IBM modes but the bulk) the box's
    write-back: inside this step's box (``lidx`` >= 0) the box force is zeroed after reading, the
    dense ``force[c]`` gets the force this step used and the box-local ``u_out[lidx]`` the velocity;
    in the previous step's box (``in_prev``) ``force[c]`` goes back to the uniform ``counter``.
    ``boxes`` > 1: ``lidx`` holds the node's index in each particle box (:func:`box_force_operator`)
    and every box holding the node gets the write-back, so that each box has u at all its nodes.
    ``static_ncell``: as :func:`pull_operator`'s."""
    store = _accessors(storage, access, static_ncell)[2]

    if box_field and boxes > 1:

        @wp.func
        def write_boxes(f_out: wp.array2d(dtype=Any), c: int, post: Any, skip: int, rho_out: wp.array(dtype=Any),
                        u_out: wp.array(dtype=Any), rho: Any, u: Any, force: wp.array(dtype=Any),
                        box_force: wp.array(dtype=Any), lidx: Any, in_prev: int, field: Any, counter: Any):
            if skip == 0:
                for q in range(wp.static(19)):
                    wp.static(store)(f_out, q, c, post[q])
            if wp.static(write_macro):
                rho_out[c] = rho
                u_out[c] = u
            hit = int(0)
            for m in range(wp.static(boxes)):
                if lidx[m] >= 0:
                    box_force[lidx[m]] = type(field)()
                    u_out[lidx[m]] = u
                    hit = 1
            if hit != 0:
                force[c] = field
            elif in_prev != 0:
                force[c] = counter  # previous step's boxes only: back to the uniform part

        return write_boxes

    @wp.func
    def write(f_out: wp.array2d(dtype=Any), c: int, post: Any, skip: int, rho_out: wp.array(dtype=Any),
              u_out: wp.array(dtype=Any), rho: Any, u: Any, force: wp.array(dtype=Any), box_force: wp.array(dtype=Any),
              lidx: int, in_prev: int, field: Any, counter: Any):
        if skip == 0:  # always, but in the bulk launch
            for q in range(wp.static(19)):
                wp.static(store)(f_out, q, c, post[q])
        if wp.static(write_macro):
            rho_out[c] = rho
            u_out[c] = u
        if wp.static(box_field):
            if lidx >= 0:
                box_force[lidx] = type(field)()
                force[c] = field
                u_out[lidx] = u
            elif in_prev != 0:
                force[c] = counter  # previous step's box: back to the uniform part

    return write


# ----------------------------------------------------------------------------------------------
# The kernels
# ----------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def stream_collide_kernel(collision: str, walls: str, forcing: bool, has_field: bool, write_macro: bool,
                          ibm: int = IBM_NONE, launch_bounds=None, lean: bool = False, storage: str = "native",
                          part: int = PART_ALL, pdl: bool = False, boxes: int = 1, early_exit: bool = False,
                          shape: tuple | None = None, *, access: tuple):
    """The fused pull stream-collide kernel for one static configuration (its arguments:
    :func:`lbib.fluid.launchers.stream_collide_inputs`).

    ``ibm`` != IBM_NONE builds the immersed-boundary variant: the per-node force is read only
    inside the particle's box (``box_force``, box-local, zeroed after reading, plus
    ``interior / count`` on the enclosed nodes flagged in ``flags``, plus the uniform ``counter``
    force everywhere); the dense field ``force`` is *written* there (and reset to ``counter`` in
    the previous step's box), so that it holds the force of the last step as in the dense mode;
    u is written only inside the box (``u_out`` box-local). Box origin: ``boxinfo`` (device).
    ``launch_bounds``: CUDA ``__launch_bounds__`` (threads, min blocks per SM) or None. ``lean``:
    one thread per node without Warp's grid-stride loop (fewer instructions and registers).
    ``storage``: the population format of :mod:`lbib.storage` (every population is loaded into
    the arithmetic precision, the type of ``om_p``, and stored back through it). ``reverse`` (run
    time): the order in which the launch's threads meet the nodes; each node's update is the same
    arithmetic either way, so the populations do not depend on it (see :data:`lbib.launch.SWEEPS`).
    ``part`` (IBM modes only, :data:`IBM_PARTS`): the bulk launch (one thread per node) does not store
    the region's nodes and, outside the particle's boxes, has only the uniform force to add; the
    region launch (one thread per node of the largest region, ``reverse`` ignored) maps its thread to
    a node of this step's region, whose origin and size both compute from ``bbox``, the input state's
    integer bounding box; box nodes outside the region (their force is zero) keep their u and dense
    force. ``pdl``: the kernel may run behind a programmatic graph edge
    (:func:`lbib.graph_priority.programmatic_chain`): each block first lets the next launch start,
    then waits for the previous one to complete before its first load. ``boxes`` (IBM modes): the
    number P of particle boxes, one per particle of a group, of one size ``box`` (box m's entries of
    ``box_force``, ``u_out`` and ``flags`` at ``[m B, (m + 1) B)``, ``B = box_x box_y box_z``, its
    origins at ``boxinfo[5 m]``, its particle's bounding box at ``bbox[6 m]``): the force at a node
    is the sum over the boxes holding it, u is written into each, the bulk skips every region and
    the region launch visits each node of the regions once (:func:`node_operator`). ``access``:
    (arithmetic dtype, 32-bit element index) of the population accessors,
    :attr:`lbib.fluid.FluidModel.access`. ``early_exit`` (the bulk launch only,
    :attr:`lbib.launch.LaunchConfig.bulk_early_exit`): a thread at a region's node returns before its
    pull instead of computing the node and skipping its store; the same populations either way.
    ``shape`` (native storage only, :attr:`lbib.launch.LaunchConfig.static_shape`): the lattice's
    (nx, ny, nz) compiled in, the run-time sizes ignored: the node index split, the pull's offsets and
    every population address fold into constants (the same integer values, so the same populations);
    one kernel per lattice shape, of the same name as the run-time form (like ``lean``)."""
    if early_exit and part != PART_BULK:
        raise ValueError("internal: early_exit is a form of the bulk launch")
    if shape is not None and (storage != "native" or len(shape) != 3):
        raise ValueError(f"internal: a static shape needs the native storage and three sizes, got {shape!r}")
    if part != PART_ALL and ibm == IBM_NONE:
        raise ValueError("internal: a bulk or region launch needs an IBM mode")
    if boxes < 1 or (boxes > 1 and ibm == IBM_NONE):
        raise ValueError(f"internal: boxes={boxes!r} needs an IBM mode and at least one box")
    x_periodic = walls == "none"
    box_field = ibm != IBM_NONE and part != PART_BULK
    snx, sny, snz = (0, 0, 0) if shape is None else (int(v) for v in shape)
    static_ncell = snx * sny * snz
    node = node_operator(part, x_periodic, boxes, shape is not None and part != PART_REGION)
    force_at = box_force_operator(ibm, part, x_periodic, boxes)
    pull = pull_operator(walls, storage, access, static_ncell)
    collide = collide_operator(collision, forcing, has_field and ibm == IBM_NONE, ibm != IBM_NONE)
    skip_node = bulk_skip_operator(part, x_periodic, boxes)
    write = write_operator(storage, access, write_macro, box_field, boxes, static_ncell)

    def stream_collide(
        f_in: wp.array2d(dtype=Any),
        f_out: wp.array2d(dtype=Any),
        force: wp.array(dtype=Any),
        rho_out: wp.array(dtype=Any),
        u_out: wp.array(dtype=Any),
        nx: int,
        ny: int,
        nz: int,
        inv_nz: wp.float64,  # (1 + 2^-40) / nz: c // nz as a float64 product (division_factor)
        inv_ny: wp.float64,
        inv_nx: wp.float64,
        om_p: Any,
        om_m: Any,
        g: Any,
        uw_lo: Any,  # rho_w * wall y-velocity at x = -d
        uw_hi: Any,  # rho_w * wall y-velocity at x = +d
        box_force: wp.array(dtype=Any),  # IBM: box-local spread force (zeroed here after reading)
        flags: wp.array(dtype=wp.int32),  # IBM interior: 1 on enclosed nodes (box-local)
        count: wp.array(dtype=wp.int32),  # IBM interior: number of enclosed nodes
        boxinfo: wp.array(dtype=wp.vec4i),  # IBM: [0] box origin, [1] previous box origin + valid flag
        box: wp.vec3i,  # IBM: box size
        interior: wp.vec3d,  # IBM interior: total interior force F_g
        counter: Any,  # IBM: uniform counter force (zero if none)
        reverse: int,  # 1: thread t updates node ncell - 1 - t (the sweep runs from the last node down)
        bbox: wp.array(dtype=wp.int32),  # IBM bulk/region: the input state's integer bounding box
    ):
        t = wp.tid()
        if wp.static(shape is not None):  # the sizes as constants (the launch passes the same values)
            nx = wp.static(snx)
            ny = wp.static(sny)
            nz = wp.static(snz)
        if wp.static(pdl):
            grid_launch_dependents()
            grid_dependency_wait()  # before any load: the previous step writes f_in and reads f_out
        c, i, j, k, live = wp.static(node)(t, nx, ny, nz, inv_nz, inv_ny, inv_nx, reverse, box, bbox)
        if wp.static(part == PART_REGION):
            if live == 0:
                return
        if wp.static(early_exit):
            if wp.static(skip_node)(i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box, bbox) != 0:
                return  # a region's node: the region launch updates it
        # first, so that these loads overlap the populations' (a dependent load after the pull would
        # lengthen every thread's life)
        lidx, in_prev, field = wp.static(force_at)(i, j, k, nx, ny, nz, box_force, flags, count, boxinfo, box,
                                                   interior, counter)
        fl = wp.static(pull)(f_in, c, i, j, k, nx, ny, nz, uw_lo, uw_hi)
        rho, u, post = wp.static(collide)(fl, c, force, field, g, om_p, om_m)
        skip = int(0)
        if wp.static(not early_exit):
            skip = wp.static(skip_node)(i, j, k, nx, ny, nz, inv_nz, inv_ny, inv_nx, box, bbox)
        wp.static(write)(f_out, c, post, skip, rho_out, u_out, rho, u, force, box_force, lidx, in_prev, field,
                         counter)

    name = "stream_collide" if ibm == IBM_NONE else "stream_collide_ibm_box"
    if part != PART_ALL:
        name += "_" + IBM_PARTS[part]
    if early_exit:
        name += "_early_exit"
    if boxes > 1:
        name += f"_{boxes}boxes"
    if storage != "native":
        name += "_" + get_storage(storage).name
    if pdl:
        name += "_pdl"
    return wp.kernel(stream_collide, enable_backward=False, module="unique", name=name,
                     launch_bounds=launch_bounds, grid_stride=not lean)


@functools.lru_cache(maxsize=None)
def macroscopic_kernel(forcing: bool, storage: str, access: tuple):
    """rho, u from stored post-collision populations: u = (sum c f* - F/2) / rho (in the arithmetic
    precision, the type of ``g``; populations loaded through the ``storage`` format)."""
    load = get_storage(storage).accessors(*access)[0]

    def macroscopic(
        f: wp.array2d(dtype=Any),
        force: wp.array(dtype=Any),
        g: Any,
        rho_out: wp.array(dtype=Any),
        u_out: wp.array(dtype=Any),
    ):
        c = wp.tid()
        fl = wp.vector(length=19, dtype=type(g[0]))
        for q in range(wp.static(19)):
            fl[q] = wp.static(load)(f, q, c)
        rho = type(g[0])(1.0) + density_shift(fl)
        mom = momentum(fl)
        if wp.static(forcing):
            mom = half_force_momentum(mom, g, force, c)
        rho_out[c] = rho
        u_out[c] = mom / rho

    return wp.kernel(macroscopic, enable_backward=False, module="unique")


@functools.lru_cache(maxsize=None)
def init_kernel(has_field: bool, storage: str, access: tuple):
    """Post-collision populations of a fluid at equilibrium with (rho, u) under the force F:
    f* - w = f^eq(rho, u) - w + (3/2) w c.F (so that the first moment is rho u + F/2), computed in
    the precision of ``rho`` and stored through the ``storage`` format."""
    store = get_storage(storage).accessors(*access)[2]

    def init_equilibrium(
        rho: wp.array(dtype=Any),
        u: wp.array(dtype=Any),
        force: wp.array(dtype=Any),
        g: Any,
        f: wp.array2d(dtype=Any),
    ):
        c = wp.tid()
        F = g
        if wp.static(has_field):
            F = F + force[c]
        feq = equilibrium(rho[c] - type(g[0])(1.0), u[c])
        for q in range(wp.static(19)):
            cF = type(g[0])(0.0)
            if wp.static(CX[q] != 0):
                cF = cF + type(g[0])(wp.static(float(CX[q]))) * F[0]
            if wp.static(CY[q] != 0):
                cF = cF + type(g[0])(wp.static(float(CY[q]))) * F[1]
            if wp.static(CZ[q] != 0):
                cF = cF + type(g[0])(wp.static(float(CZ[q]))) * F[2]
            wp.static(store)(f, q, c, feq[q] + type(g[0])(1.5) / type(g[0])(wp.static(W_DEN[q])) * cF)

    return wp.kernel(init_equilibrium, enable_backward=False, module="unique")
