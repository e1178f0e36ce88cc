"""Force spreading: vertex forces -> force density on the lattice nodes (the fluid's Guo field).

Math (dx = 1, so force per node = force density)::

    f(x_node) += sum_v F_v delta_h(x_node - X_v),   delta_h = phi(dx) phi(dy) phi(dz)

with the normalised one-dimensional stencils of :mod:`lbib.ibm.delta`, so that
``sum_nodes f = sum_v F_v`` to round-off for every kernel, also next to a wall (nodes beyond a wall
are dropped and the remaining weights renormalised). Periodic axes are wrapped; vertex positions are
unwrapped paper-frame coordinates (float64). The kernels accumulate with ``wp.atomic_add`` and do
not zero the output (the coupled step zeroes the force field first).
"""
from __future__ import annotations

from typing import Any

import warp as wp

from .delta import axis_stencil, delta_width, kernel_id, wrap_index
from .geometry import LatticeGeometry


@wp.kernel(enable_backward=False)
def spread_forces_kernel(
    kind: int,
    positions: wp.array(dtype=wp.vec3d),
    forces: wp.array(dtype=Any),
    origin: wp.vec3d,
    nx: int,
    ny: int,
    nz: int,
    x_bounded: int,
    out: wp.array(dtype=Any),
):
    """One thread per vertex: ``out[c] += F_v * w_c`` over the kernel's support (atomic)."""
    v = wp.tid()
    p = positions[v] - origin
    bx, wx = axis_stencil(kind, p[0], nx, x_bounded)
    by, wy = axis_stencil(kind, p[1], ny, 0)
    bz, wz = axis_stencil(kind, p[2], nz, 0)
    fv = wp.vec3d(forces[v])
    width = delta_width(kind)
    for a in range(width):
        wa = wx[a]
        if wa > wp.float64(0.0):
            i = bx + a
            if x_bounded == 0:
                i = wrap_index(i, nx)
            for b in range(width):
                j = wrap_index(by + b, ny)
                wab = wa * wy[b]
                for c in range(width):
                    k = wrap_index(bz + c, nz)
                    wp.atomic_add(out, (i * ny + j) * nz + k, out.dtype(fv * (wab * wz[c])))


def spread_forces(geometry: LatticeGeometry, delta, positions: wp.array, forces: wp.array,
                  out: wp.array, record_cmd: bool = False):
    """Add the spread vertex forces to a lattice force field (does not zero ``out``).

    Args:
        geometry: lattice layout.
        delta: kernel name/width (see :func:`lbib.ibm.delta.kernel_id`) or its int id.
        positions: ``(N,)`` ``wp.vec3d``, unwrapped paper-frame vertex positions (lattice units).
        forces: ``(N,)`` ``wp.vec3f`` or ``wp.vec3d``, force on each vertex (lattice units).
        out: ``(ncell,)`` ``wp.vec3f`` or ``wp.vec3d`` force density on the nodes, accumulated into.
        record_cmd: do not launch; return the recorded ``wp.Launch`` for replay (``.launch()``).

    Returns:
        None, or the recorded launch with ``record_cmd`` (None when there is nothing to launch).
    """
    n = positions.shape[0]
    if n == 0:
        return None
    if forces.shape[0] != n:
        raise ValueError(f"spread_forces: forces has {forces.shape[0]} entries, positions {n}")
    if out.shape[0] != geometry.ncell:
        raise ValueError(f"spread_forces: out has {out.shape[0]} nodes, geometry {geometry.ncell}")
    kid = delta if isinstance(delta, int) and not isinstance(delta, bool) and delta in (0, 1, 2) \
        else kernel_id(delta)
    return wp.launch(spread_forces_kernel, dim=n,
                     inputs=[kid, positions, forces, geometry.origin_vec, geometry.nx, geometry.ny,
                             geometry.nz, geometry.x_bounded, out],
                     device=positions.device, record_cmd=record_cmd)


@wp.kernel(enable_backward=False)
def add_uniform_force_kernel(value: wp.vec3d, out: wp.array(dtype=Any)):
    """``out[c] += value`` on every node."""
    c = wp.tid()
    out[c] = out[c] + out.dtype(value)


def add_uniform_force(value, out: wp.array, record_cmd: bool = False):
    """Add the same force density ``value`` (3 floats, lattice units) to every node of ``out``.

    Used for the counter body force ``-F_total / n_cell`` of a fully periodic box, which keeps the
    total momentum of fluid + particle bounded (Hasimoto's periodic-array problem).
    With ``record_cmd`` nothing runs and the recorded ``wp.Launch`` is returned.
    """
    n = out.shape[0]
    if n == 0:
        return None
    return wp.launch(add_uniform_force_kernel, dim=n, inputs=[wp.vec3d(*[float(x) for x in value]), out],
                     device=out.device, record_cmd=record_cmd)
