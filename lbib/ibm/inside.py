"""Fluid nodes enclosed by the membrane, and the interior variant of the external force.

Marking (ray parity along x, cost O(triangles x columns per triangle + box nodes), only near the
capsule):

1. The axis-aligned bounding box of the vertices is reduced on the device (atomic min/max) and
   turned into the index range of the lattice nodes it contains. The marking works in a local
   box of fixed size ``box = (bx, by, bz)`` nodes (set at construction from the largest expected
   extent of the capsule) whose first node follows the capsule, so that launch sizes never change
   (needed for CUDA graph capture). If the capsule outgrows the box an overflow flag is raised on
   the device; :meth:`InteriorMarker.check` reads it on the host (at check cadence only).
2. One thread per triangle, over the node columns (y_j, z_k) inside the triangle's (y, z) bounding
   box (a few per triangle at the usual edge length ~1): the line through the column along x is
   intersected with the triangle. The 2-D point-in-triangle test in the (y, z) projection uses
   edge functions computed in a canonical vertex order (so the two triangles sharing an edge see
   exactly opposite values) and a top-left tie rule, so a ray through an edge or vertex of a
   closed mesh is counted exactly once. A crossing at x* toggles the parity of every node of the
   column with x > x* (an atomic increment at the first such node).
3. One thread per column: a running sum along x; a node is inside when the number of crossings
   below it is odd. Nodes beyond a wall are never inside.

Interior force: each enclosed node receives ``F_g / n_inside``, so the total is exactly ``F_g``.
Since each node stands for a unit volume, this is the paper's force density ``F_g / V`` with the
enclosed volume ``V`` replaced by its lattice estimate ``n_inside`` (``n_inside -> V`` as the
resolution grows; the difference is a surface term of order area x spacing). The count is read on
the device by the spreading kernel: no host synchronisation.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import warp as wp

from .delta import wrap_index
from .geometry import LatticeGeometry


@wp.kernel(enable_backward=False)
def _reset_kernel(bbox: wp.array(dtype=wp.float64), count: wp.array(dtype=wp.int32)):
    # bbox = (xmin, ymin, zmin, -xmax, -ymax, -zmax): all reduced with atomic_min
    t = wp.tid()
    bbox[t] = wp.float64(1.0e300)
    if t == 0:
        count[0] = 0


@wp.kernel(enable_backward=False)
def _bbox_kernel(positions: wp.array(dtype=wp.vec3d), bbox: wp.array(dtype=wp.float64)):
    v = wp.tid()
    p = positions[v]
    for a in range(3):
        wp.atomic_min(bbox, a, p[a])
        wp.atomic_min(bbox, a + 3, -p[a])


@wp.kernel(enable_backward=False)
def _box_origin_kernel(bbox: wp.array(dtype=wp.float64), origin: wp.vec3d, box: wp.vec3i,
                       lo: wp.array(dtype=wp.int32), overflow: wp.array(dtype=wp.int32)):
    # lo[a]: unwrapped index of the first node at or above the bounding-box minimum along a
    for a in range(3):
        first = int(wp.ceil(bbox[a] - origin[a]))
        last = int(wp.floor(-bbox[a + 3] - origin[a]))
        lo[a] = first
        if last - first + 1 > box[a]:
            overflow[0] = 1


@wp.func
def _edge(p: wp.vec3d, q: wp.vec3d, ip: int, iq: int, y: wp.float64, z: wp.float64):
    # edge function in the (y, z) plane, computed in canonical (lower index first) order so that
    # the same edge seen from its two triangles gives exactly opposite values
    val = wp.float64(0.0)
    if ip < iq:
        val = (q[1] - p[1]) * (z - p[2]) - (q[2] - p[2]) * (y - p[1])
    else:
        val = -((p[1] - q[1]) * (z - q[2]) - (p[2] - q[2]) * (y - q[1]))
    return val


@wp.func
def _owned(p: wp.vec3d, q: wp.vec3d, sgn: wp.float64):
    # top-left style tie rule: an edge of a positively oriented triangle owns the points on it
    # when its direction is "up" (dy > 0, or dy == 0 and dz > 0); the reversed edge does not
    dy = sgn * (q[1] - p[1])
    dz = sgn * (q[2] - p[2])
    res = 0
    if dy > wp.float64(0.0):
        res = 1
    elif dy == wp.float64(0.0) and dz > wp.float64(0.0):
        res = 1
    return res


@wp.func
def _accept(e: wp.float64, own: int):
    res = 0
    if e > wp.float64(0.0):
        res = 1
    elif e == wp.float64(0.0) and own == 1:
        res = 1
    return res


@wp.func
def mark_triangle_crossings(p0: wp.vec3d, p1: wp.vec3d, p2: wp.vec3d, i0: int, i1: int, i2: int,
                            origin: wp.vec3d, lo: wp.vec3i, box: wp.vec3i, toggles: wp.array(dtype=wp.int32),
                            base: int):
    """Toggle, for every lattice node column (y, z) of the marking box inside the triangle's
    (y, z) bounding box, the first node beyond the point where the ray along +x crosses the
    triangle (exact edge-function test with a tie-break rule, barycentric x of the crossing).
    The box's toggles start at ``toggles[base]`` (0, or the box of one particle of several).
    The one implementation, used by :func:`_crossing_kernel` and by the fused IBM step."""
    j_first = int(wp.ceil(wp.min(wp.min(p0[1], p1[1]), p2[1]) - origin[1]))
    j_last = int(wp.floor(wp.max(wp.max(p0[1], p1[1]), p2[1]) - origin[1]))
    k_first = int(wp.ceil(wp.min(wp.min(p0[2], p1[2]), p2[2]) - origin[2]))
    k_last = int(wp.floor(wp.max(wp.max(p0[2], p1[2]), p2[2]) - origin[2]))
    for j in range(j_first, j_last + 1):
        jj = j - lo[1]
        if jj >= 0 and jj < box[1]:
            y = origin[1] + wp.float64(j)
            for k in range(k_first, k_last + 1):
                kk = k - lo[2]
                if kk >= 0 and kk < box[2]:
                    z = origin[2] + wp.float64(k)
                    e01 = _edge(p0, p1, i0, i1, y, z)
                    e12 = _edge(p1, p2, i1, i2, y, z)
                    e20 = _edge(p2, p0, i2, i0, y, z)
                    area = e01 + e12 + e20  # twice the signed projected area
                    if area != wp.float64(0.0):
                        sgn = wp.float64(1.0)
                        if area < wp.float64(0.0):
                            sgn = wp.float64(-1.0)
                        ok = _accept(sgn * e01, _owned(p0, p1, sgn)) \
                            * _accept(sgn * e12, _owned(p1, p2, sgn)) \
                            * _accept(sgn * e20, _owned(p2, p0, sgn))
                        if ok == 1:
                            # barycentric interpolation of x at the crossing
                            xs = (e12 * p0[0] + e20 * p1[0] + e01 * p2[0]) / area
                            ii = int(wp.floor(xs - origin[0])) + 1 - lo[0]
                            if ii < 0:
                                ii = 0
                            if ii < box[0]:
                                wp.atomic_add(toggles, base + (jj * box[2] + kk) * box[0] + ii, 1)


@wp.kernel(enable_backward=False)
def _crossing_kernel(positions: wp.array(dtype=wp.vec3d), triangles: wp.array(dtype=wp.vec3i),
                     lo: wp.array(dtype=wp.int32), origin: wp.vec3d, box: wp.vec3i,
                     toggles: wp.array(dtype=wp.int32)):
    # one thread per triangle, visiting only the node columns inside its (y, z) bounding box
    t = wp.tid()
    tri = triangles[t]
    i0 = tri[0]
    i1 = tri[1]
    i2 = tri[2]
    mark_triangle_crossings(positions[i0], positions[i1], positions[i2], i0, i1, i2, origin,
                            wp.vec3i(lo[0], lo[1], lo[2]), box, toggles, 0)


@wp.func
def parity_step(toggles: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32), idx: int, run: int,
                gi: int, nx: int, x_bounded: int):
    """One node of a column's parity walk: add the node's crossing count ``toggles[idx]`` to the
    running count ``run``, clear it for the next marking, flag the node inside when the count is
    odd (never beyond a wall: ``gi`` is its x node index on a walled axis); returns
    ``(run, inside)``."""
    r = run + toggles[idx]
    toggles[idx] = 0
    inside = r % 2
    if x_bounded != 0:
        if gi < 0 or gi >= nx:
            inside = 0
    flags[idx] = inside
    return r, inside


@wp.kernel(enable_backward=False)
def _parity_kernel(toggles: wp.array(dtype=wp.int32), lo: wp.array(dtype=wp.int32), box: wp.vec3i,
                   nx: int, x_bounded: int, flags: wp.array(dtype=wp.int32),
                   count: wp.array(dtype=wp.int32)):
    col = wp.tid()
    run = int(0)
    n_in = int(0)
    for ii in range(box[0]):
        run, inside = parity_step(toggles, flags, col * box[0] + ii, run, lo[0] + ii, nx, x_bounded)
        n_in += inside
    if n_in > 0:
        wp.atomic_add(count, 0, n_in)


@wp.kernel(enable_backward=False)
def _interior_force_kernel(flags: wp.array(dtype=wp.int32), lo: wp.array(dtype=wp.int32),
                           box: wp.vec3i, nx: int, ny: int, nz: int, x_bounded: int,
                           count: wp.array(dtype=wp.int32), total: wp.vec3d,
                           out: wp.array(dtype=Any)):
    col, ii = wp.tid()
    if flags[col * box[0] + ii] == 1:
        n = count[0]
        jj = col // box[2]
        kk = col - jj * box[2]
        i = lo[0] + ii
        if x_bounded == 0:
            i = wrap_index(i, nx)
        j = wrap_index(lo[1] + jj, ny)
        k = wrap_index(lo[2] + kk, nz)
        f = total / wp.float64(n)
        wp.atomic_add(out, (i * ny + j) * nz + k, out.dtype(f))


class InteriorMarker:
    """Marks the lattice nodes enclosed by a closed triangulated membrane; spreads an interior force.

    Args:
        geometry: lattice layout.
        triangles: ``(T, 3)`` int array of vertex indices of a closed, consistently triangulated
            surface (orientation does not matter).
        max_extent: largest extent (lattice units) the capsule's bounding box may reach along any
            axis during the run (e.g. 3 R for a capsule of radius R that may stretch); the local
            box has ``ceil(max_extent) + 2`` nodes per axis (capped at the lattice size).
        device: Warp device of the positions and of the fluid.
        boxes: the number of marking boxes of that size the flags hold (an int >= 1): 1 for
            :meth:`mark`, which marks every triangle in one box; the fused IBM step of P particles
            marks each particle's triangles in a box of its own (:mod:`lbib.ibm.fused`) and keeps
            its flags, origins and count here (P boxes).

    Attributes:
        box: (bx, by, bz) nodes of each local marking box.
        flags: ``(boxes*bx*by*bz,)`` int32 device array, 1 for enclosed nodes, box m's node
            ``(ii, jj, kk)`` at ``m bx by bz + (jj * bz + kk) * bx + ii`` (x fastest) relative to its
            origin ``lo[3 m : 3 m + 3]``.
        lo: ``(3 boxes,)`` int32 device array, unwrapped lattice index of each box's first node.
        count: ``(1,)`` int32 device array, number of enclosed nodes (of all boxes) after marking.
    """

    def __init__(self, geometry: LatticeGeometry, triangles, max_extent: float, device=None, boxes: int = 1):
        tri = np.asarray(triangles)
        if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] == 0:
            raise ValueError(f"InteriorMarker: triangles must have shape (T, 3), got {tri.shape}")
        if not (np.isfinite(max_extent) and max_extent > 0):
            raise ValueError(f"InteriorMarker: max_extent must be > 0, got {max_extent!r}")
        if isinstance(boxes, bool) or not isinstance(boxes, (int, np.integer)) or boxes < 1:
            raise ValueError(f"InteriorMarker: boxes must be an int >= 1, got boxes={boxes!r}")
        self.boxes = int(boxes)
        self.geometry = geometry
        self.device = wp.get_device(device)
        n = int(math.ceil(max_extent)) + 2
        self.box = (min(n, geometry.nx), min(n, geometry.ny), min(n, geometry.nz))
        self.n_triangles = tri.shape[0]
        d = self.device
        self.triangles = wp.array(tri.astype(np.int32), dtype=wp.vec3i, device=d)
        self._bbox = wp.zeros(6, dtype=wp.float64, device=d)
        self.lo = wp.zeros(3 * self.boxes, dtype=wp.int32, device=d)
        self.count = wp.zeros(1, dtype=wp.int32, device=d)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=d)
        bx, by, bz = self.box
        self._toggles = wp.zeros(bx * by * bz if self.boxes == 1 else 0, dtype=wp.int32, device=d)
        self.flags = wp.zeros(self.boxes * bx * by * bz, dtype=wp.int32, device=d)

    def mark(self, positions: wp.array, record_cmd: bool = False):
        """Recompute the enclosed nodes for the vertex positions ``(N,)`` ``wp.vec3d`` (no host sync).

        With ``record_cmd`` nothing runs and the list of recorded ``wp.Launch`` is returned (replay
        them in order). Needs ``boxes == 1`` (ValueError otherwise)."""
        self._one_box("mark")
        if positions.shape[0] == 0:
            return []
        g = self.geometry
        d = self.device
        box = wp.vec3i(*self.box)
        ncol = self.box[1] * self.box[2]
        launches = [
            wp.launch(_reset_kernel, dim=6, inputs=[self._bbox, self.count], device=d,
                      record_cmd=record_cmd),
            wp.launch(_bbox_kernel, dim=positions.shape[0], inputs=[positions, self._bbox], device=d,
                      record_cmd=record_cmd),
            wp.launch(_box_origin_kernel, dim=1,
                      inputs=[self._bbox, g.origin_vec, box, self.lo, self.overflow], device=d,
                      record_cmd=record_cmd),
            wp.launch(_crossing_kernel, dim=self.n_triangles,
                      inputs=[positions, self.triangles, self.lo, g.origin_vec, box, self._toggles],
                      device=d, record_cmd=record_cmd),
            wp.launch(_parity_kernel, dim=ncol,
                      inputs=[self._toggles, self.lo, box, g.nx, g.x_bounded, self.flags, self.count],
                      device=d, record_cmd=record_cmd),
        ]
        return launches if record_cmd else None

    def add_interior_force(self, total, out: wp.array, record_cmd: bool = False):
        """Add ``total / n_inside`` to every enclosed node of the force field ``out``.

        Args:
            total: 3 floats, the total force F_g (lattice units).
            out: ``(ncell,)`` ``wp.vec3f``/``wp.vec3d`` force density, accumulated into.
            record_cmd: do not launch; return the recorded ``wp.Launch``.
        Call after :meth:`mark`; a capsule enclosing no node adds nothing. Needs ``boxes == 1``.
        """
        self._one_box("add_interior_force")
        g = self.geometry
        ncol = self.box[1] * self.box[2]
        return wp.launch(_interior_force_kernel, dim=(ncol, self.box[0]),
                         inputs=[self.flags, self.lo, wp.vec3i(*self.box), g.nx, g.ny, g.nz,
                                 g.x_bounded, self.count, wp.vec3d(*[float(x) for x in total]), out],
                         device=self.device, record_cmd=record_cmd)

    def _one_box(self, what: str) -> None:
        if self.boxes != 1:
            raise ValueError(f"InteriorMarker.{what}: marks one box over all triangles, this marker holds "
                             f"boxes={self.boxes} (the fused IBM step's, which marks them itself)")

    # ---- host-side readers (output / check cadence only) ----------------------------------------
    def n_inside(self) -> int:
        """Number of enclosed nodes (host read)."""
        return int(self.count.numpy()[0])

    def check(self) -> None:
        """Raise RuntimeError if the capsule outgrew the marking box since construction (host read)."""
        if int(self.overflow.numpy()[0]) != 0:
            raise RuntimeError(
                f"InteriorMarker: the capsule's bounding box exceeded the marking box {self.box}; "
                "increase max_extent")

    def inside_mask(self) -> np.ndarray:
        """Boolean ``(ncell,)`` mask of the enclosed nodes (in any box) in flat cell order (host, for
        output/tests)."""
        g = self.geometry
        bx, by, bz = self.box
        all_flags = self.flags.numpy().reshape(self.boxes, by, bz, bx)
        all_lo = self.lo.numpy().reshape(self.boxes, 3)
        mask = np.zeros((g.nx, g.ny, g.nz), dtype=bool)
        for flags, lo in zip(all_flags, all_lo):
            ii = lo[0] + np.arange(bx)
            jj = np.mod(lo[1] + np.arange(by), g.ny)
            kk = np.mod(lo[2] + np.arange(bz), g.nz)
            if g.x_bounded:
                okx = (ii >= 0) & (ii < g.nx)
            else:
                okx = np.ones(bx, dtype=bool)
            ii = np.mod(ii, g.nx)
            sel = np.transpose(flags, (2, 0, 1)).astype(bool) & okx[:, None, None]
            I, J, K = np.meshgrid(ii, jj, kk, indexing="ij")
            mask[I[sel], J[sel], K[sel]] = True
        return mask.reshape(-1)
