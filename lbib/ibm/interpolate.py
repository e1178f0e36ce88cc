"""Velocity interpolation to the membrane vertices and vertex advection.

Math (dx = 1)::

    U(X_v) = sum_nodes u(x_node) delta_h(x_node - X_v)

with the normalised stencils of :mod:`lbib.ibm.delta` (constants are interpolated exactly
everywhere, linear fields exactly wherever the support does not cross a wall; all three kernels
reproduce linear functions in the bulk). Accumulation is in float64 whatever the fluid precision.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from .delta import axis_stencil, delta_width, kernel_id, wrap_index
from .geometry import LatticeGeometry


@wp.kernel(enable_backward=False)
def interpolate_velocity_kernel(
    kind: int,
    positions: wp.array(dtype=wp.vec3d),
    u: wp.array(dtype=Any),
    origin: wp.vec3d,
    nx: int,
    ny: int,
    nz: int,
    x_bounded: int,
    out: wp.array(dtype=wp.vec3d),
):
    """One thread per vertex: ``out[v] = sum_c u[c] w_c``."""
    v = wp.tid()
    p = positions[v] - origin
    bx, wx = axis_stencil(kind, p[0], nx, x_bounded)
    by, wy = axis_stencil(kind, p[1], ny, 0)
    bz, wz = axis_stencil(kind, p[2], nz, 0)
    width = delta_width(kind)
    acc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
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
                    acc = acc + wp.vec3d(u[(i * ny + j) * nz + k]) * (wab * wz[c])
    out[v] = acc


def interpolate_velocity(geometry: LatticeGeometry, delta, positions: wp.array, u: wp.array,
                         out: wp.array, record_cmd: bool = False):
    """Interpolate the lattice velocity to the vertices (overwrites ``out``).

    Args:
        geometry: lattice layout.
        delta: kernel name/width or its int id.
        positions: ``(N,)`` ``wp.vec3d`` unwrapped paper-frame positions (lattice units).
        u: ``(ncell,)`` ``wp.vec3f``/``wp.vec3d`` fluid velocity (lattice units; the half-force
            corrected velocity when the fluid is forced).
        out: ``(N,)`` ``wp.vec3d`` vertex velocities (lattice units).
        record_cmd: do not launch; return the recorded ``wp.Launch`` for replay.
    """
    n = positions.shape[0]
    if n == 0:
        return None
    if u.shape[0] != geometry.ncell:
        raise ValueError(f"interpolate_velocity: u has {u.shape[0]} nodes, geometry {geometry.ncell}")
    if out.shape[0] != n:
        raise ValueError(f"interpolate_velocity: out has {out.shape[0]} entries, positions {n}")
    kid = delta if isinstance(delta, int) and not isinstance(delta, bool) and delta in (0, 1, 2) \
        else kernel_id(delta)
    return wp.launch(interpolate_velocity_kernel, dim=n,
                     inputs=[kid, positions, u, geometry.origin_vec, geometry.nx, geometry.ny,
                             geometry.nz, geometry.x_bounded, out],
                     device=positions.device, record_cmd=record_cmd)


@wp.kernel(enable_backward=False)
def advect_euler_kernel(x_in: wp.array(dtype=wp.vec3d), vel: wp.array(dtype=wp.vec3d),
                        dt: wp.float64, x_out: wp.array(dtype=wp.vec3d)):
    """``x_out = x_in + dt * vel`` (explicit Euler)."""
    v = wp.tid()
    x_out[v] = x_in[v] + dt * vel[v]


@wp.kernel(enable_backward=False)
def advect_ab2_kernel(x_in: wp.array(dtype=wp.vec3d), vel: wp.array(dtype=wp.vec3d),
                      vel_prev: wp.array(dtype=wp.vec3d), dt: wp.float64,
                      x_out: wp.array(dtype=wp.vec3d)):
    """``x_out = x_in + dt * (3/2 vel - 1/2 vel_prev)`` (second-order Adams-Bashforth)."""
    v = wp.tid()
    x_out[v] = x_in[v] + dt * (wp.float64(1.5) * vel[v] - wp.float64(0.5) * vel_prev[v])


def advect_vertices(x_in: wp.array, vel: wp.array, x_out: wp.array, dt: float = 1.0,
                    vel_prev: wp.array | None = None, record_cmd: bool = False):
    """Move the vertices with their interpolated velocity.

    Explicit Euler ``X' = X + dt U`` when ``vel_prev`` is None, else Adams-Bashforth 2
    ``X' = X + dt (3/2 U - 1/2 U_prev)``. All arrays ``(N,)`` ``wp.vec3d``; lattice units
    (dt = 1 for the coupled LBM step). ``x_out`` may be ``x_in``. With ``record_cmd`` nothing
    runs and the recorded ``wp.Launch`` is returned.
    """
    n = x_in.shape[0]
    if n == 0:
        return None
    if vel_prev is None:
        return wp.launch(advect_euler_kernel, dim=n, inputs=[x_in, vel, wp.float64(dt), x_out],
                         device=x_in.device, record_cmd=record_cmd)
    return wp.launch(advect_ab2_kernel, dim=n, inputs=[x_in, vel, vel_prev, wp.float64(dt), x_out],
                     device=x_in.device, record_cmd=record_cmd)
