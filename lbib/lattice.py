"""The D3Q19 velocity set: velocities, weights, opposite and mirror directions, equilibrium.

Lattice units: dx = dt = 1, speed of sound c_s^2 = 1/3. Components are in the paper frame
(x wall-normal, y flow direction, z neutral).

Ordering of the 19 directions ``q`` (chosen so that the opposite of an odd ``q`` is ``q + 1``,
which lets the TRT operator walk over the 9 pairs ``(2p + 1, 2p + 2)`` without a table)::

    q :  0   1   2   3   4   5   6   7   8   9  10  11  12  13  14  15  16  17  18
    cx:  0   1  -1   0   0   0   0   1  -1   1  -1   1  -1   1  -1   0   0   0   0
    cy:  0   0   0   1  -1   0   0   1  -1  -1   1   0   0   0   0   1  -1   1  -1
    cz:  0   0   0   0   0   1  -1   0   0   0   0   1  -1  -1   1   1  -1  -1   1

Weights: w_0 = 1/3, w_q = 1/18 for the 6 axis directions, 1/36 for the 12 face diagonals.

Second-order equilibrium (e.g. Krüger et al., *The Lattice Boltzmann Method*, Springer 2017, eq. 3.54):

    f_q^eq(rho, u) = w_q rho [1 + 3 (c_q . u) + 9/2 (c_q . u)^2 - 3/2 u . u].

The solver stores populations *shifted* by their rest-state value, ``f_q - w_q`` (rho0 = 1), so that
float32 keeps the small deviations that carry the physics (as in FluidX3D, Lehmann 2022). The Warp
functions below therefore return the shifted equilibrium ``f_q^eq - w_q`` from ``drho = rho - 1``.

Warp-side constants are plain Python tuples used through ``wp.static`` inside unrolled loops, so a
kernel that calls these functions sees every velocity component as a compile-time constant.
Weights are formed in the kernel's own precision as ``1 / W_DEN[q]`` (a float literal would be
float32 and would spoil float64 round-off).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

Q = 19
"""Number of discrete velocities."""

CS2 = 1.0 / 3.0
"""Squared lattice speed of sound c_s^2 (lattice units)."""

CX = (0, 1, -1, 0, 0, 0, 0, 1, -1, 1, -1, 1, -1, 1, -1, 0, 0, 0, 0)
CY = (0, 0, 0, 1, -1, 0, 0, 1, -1, -1, 1, 0, 0, 0, 0, 1, -1, 1, -1)
CZ = (0, 0, 0, 0, 0, 1, -1, 0, 0, 0, 0, 1, -1, -1, 1, 1, -1, -1, 1)
W_DEN = (3,) + (18,) * 6 + (36,) * 12
"""Weight denominators: w_q = 1 / W_DEN[q] (exact integers, see module docstring)."""
OPP = tuple([0] + [q + 1 if q % 2 == 1 else q - 1 for q in range(1, Q)])
"""Index of the opposite direction, c[OPP[q]] = -c[q]."""


def _mirror(axis: int) -> tuple[int, ...]:
    comps = np.array([CX, CY, CZ]).T
    out = []
    for q in range(Q):
        target = comps[q].copy()
        target[axis] = -target[axis]
        out.append(int(np.flatnonzero((comps == target).all(axis=1))[0]))
    return tuple(out)


MIRROR_X = _mirror(0)
"""Index of the direction reflected in the x = const plane: c[MIRROR_X[q]] = (-cx, cy, cz)[q]
(specular, free-slip reflection at a wall normal to x)."""

C = np.array([CX, CY, CZ], dtype=np.int32).T.copy()
"""Velocities, numpy int32 array of shape (19, 3), paper-frame components."""
W = 1.0 / np.array(W_DEN, dtype=np.float64)
"""Weights, numpy float64 array of shape (19,)."""
OPP_NP = np.array(OPP, dtype=np.int32)
"""Opposite directions, numpy int32 array of shape (19,)."""
MIRROR_X_NP = np.array(MIRROR_X, dtype=np.int32)
"""x-mirrored directions, numpy int32 array of shape (19,)."""

vec19f = wp.types.vector(length=Q, dtype=wp.float32)
"""Warp vector of 19 float32 populations of one node."""
vec19d = wp.types.vector(length=Q, dtype=wp.float64)
"""Warp vector of 19 float64 populations of one node."""


def equilibrium_np(rho: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Second-order equilibrium populations (unshifted), numpy float64 reference.

    Args:
        rho: density, shape (...,), lattice units.
        u: velocity, shape (..., 3), lattice units, paper-frame components.

    Returns:
        f_eq of shape (19, ...): w_q rho [1 + 3 c.u + 9/2 (c.u)^2 - 3/2 u.u].
    """
    rho = np.asarray(rho, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    cu = np.einsum("qa,...a->q...", C.astype(np.float64), u)
    uu = np.einsum("...a,...a->...", u, u)
    w = W.reshape((Q,) + (1,) * rho.ndim)
    return w * rho * (1.0 + 3.0 * cu + 4.5 * cu * cu - 1.5 * uu)


@wp.func
def c_dot(q_cx: int, q_cy: int, q_cz: int, v: Any):
    """c_q . v for a velocity given by its integer components (compile-time constants when
    called with ``wp.static`` values, so the zero terms fold away). v: vec3 of float."""
    zero = type(v[0])(0.0)
    s = zero
    if q_cx == 1:
        s = s + v[0]
    elif q_cx == -1:
        s = s - v[0]
    if q_cy == 1:
        s = s + v[1]
    elif q_cy == -1:
        s = s - v[1]
    if q_cz == 1:
        s = s + v[2]
    elif q_cz == -1:
        s = s - v[2]
    return s


@wp.func
def density_shift(fl: Any):
    """drho = rho - 1 = sum_q (f_q - w_q) from the 19 shifted populations ``fl`` (vec19), summed over
    the opposite pairs (q, q+1), q odd, as f_0 + sum_p (f_q + f_{q+1}): the pair sums are the
    collision's even parts too, so a kernel computes each once."""
    s = fl[0]
    # wp.static in the range forces unrolling (9 pairs): constant indices keep fl in registers
    for p in range(wp.static(9)):
        s = s + (fl[wp.static(2 * p + 1)] + fl[wp.static(2 * p + 2)])
    return s


@wp.func
def _signed_add(s: Any, d: Any, sign: int):
    """s + sign d for a compile-time sign in {-1, 0, 1} (the zero case folds away)."""
    if sign == 1:
        return s + d
    if sign == -1:
        return s - d
    return s


@wp.func
def momentum(fl: Any):
    """Momentum sum_q c_q f_q (vec3, lattice units) of the shifted populations ``fl`` (vec19), from
    the pair differences f_q - f_{q+1} (q odd; c_{q+1} = -c_q), the collision's odd parts; the
    shift does not change it since sum_q w_q c_q = 0."""
    zero = type(fl[0])(0.0)
    mx = zero
    my = zero
    mz = zero
    for p in range(wp.static(9)):
        d = fl[wp.static(2 * p + 1)] - fl[wp.static(2 * p + 2)]
        mx = _signed_add(mx, d, wp.static(CX[2 * p + 1]))
        my = _signed_add(my, d, wp.static(CY[2 * p + 1]))
        mz = _signed_add(mz, d, wp.static(CZ[2 * p + 1]))
    return wp.vector(mx, my, mz)


@wp.func
def half_force_momentum(mom: Any, g: Any, force: wp.array(dtype=Any), c: int):
    """``mom - F/2`` with ``F = g + force[c]`` (``force`` empty: ``F = g``): the momentum of the
    half-force corrected velocity ``u = (sum_q c_q f*_q - F/2) / rho`` of a cell's post-collision
    populations (Guo forcing; ``mom`` from :func:`momentum`, ``g`` the body force, ``force`` the
    per-node force field, ``c`` the cell). Lattice units."""
    F = g
    if force.shape[0] > 0:
        F = F + force[c]
    return mom - type(g[0])(0.5) * F


@wp.func
def equilibrium(drho: Any, u: Any):
    """Shifted second-order equilibrium f_q^eq(rho, u) - w_q, rho = 1 + drho (vec19 of the
    precision of ``drho``):

        f_q^eq - w_q = w_q [drho + rho (3 c.u + 9/2 (c.u)^2 - 3/2 u.u)].
    """
    one = type(drho)(1.0)
    rho = one + drho
    usq = type(drho)(1.5) * wp.dot(u, u)
    feq = wp.vector(length=19, dtype=type(drho))
    for q in range(19):
        w = one / type(drho)(wp.static(W_DEN[q]))
        cu = c_dot(wp.static(CX[q]), wp.static(CY[q]), wp.static(CZ[q]), u)
        feq[q] = w * (drho + rho * (type(drho)(3.0) * cu + type(drho)(4.5) * cu * cu - usq))
    return feq
