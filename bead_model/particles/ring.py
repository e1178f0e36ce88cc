"""Ring polymer: reference geometry, harmonic bond springs and the paper's logarithmic bending.

Bead model units throughout (lengths in the units of the bond length b, energies in those of k b^2).
Beads are numbered 0..N-1 around the ring; bond i joins beads i and i+1 (mod N) (docs/conventions.md §2.3).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import warp as wp

from ._common import ForceTerm, check_arrays, check_dtype, host_positions, positive, replay_launch


def ring_radius(n_beads: int, bond_length: float) -> float:
    """Circumradius of the regular planar N-gon whose sides (chords) equal the bond length.

    ``R = b / (2 sin(pi/N))``. For N = 16, b = 2.5 this is 6.407; the paper's 6.36 is the
    perimeter estimate ``N b / (2 pi)`` (= 6.366), which would leave the springs compressed.
    """
    n_beads = int(n_beads)
    if n_beads < 3:
        raise ValueError(f"n_beads must be an integer >= 3, got n_beads={n_beads!r}")
    b = positive("bond_length", bond_length)
    return b / (2.0 * math.sin(math.pi / n_beads))


def ring_reference(n_beads: int, bond_length: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Reference (force-free) ring: a regular N-gon of chord b in the flow (x-y) plane, centred at 0.

    Why this is force free: the springs are at rest length (chord = b); the bending energy depends
    only on the angles between bonds, so it is invariant under scaling, and on a regular polygon the
    bending force on each bead is radial by symmetry; Euler's relation sum_i x_i . grad_i V_b = 0
    then makes that radial force vanish. (The regular polygon is a bending equilibrium at any radius.)

    Returns:
        positions: numpy (N, 3) float64, bead i at angle 2 pi i / N (counter-clockwise in x-y).
        bonds: numpy (N, 2) int32, bond i = (i, i+1 mod N).
        radius: float, ``ring_radius(n_beads, bond_length)``.
    """
    radius = ring_radius(n_beads, bond_length)
    n = int(n_beads)
    phi = 2.0 * np.pi * np.arange(n) / n
    positions = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(n)], axis=1)
    bonds = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1).astype(np.int32)
    return positions, bonds, radius


# ---------------------------------------------------------------------------------------------
# Harmonic springs
# ---------------------------------------------------------------------------------------------


@wp.kernel
def _ring_spring_kernel(
    x: wp.array(dtype=Any),
    bonds: wp.array(dtype=wp.vec2i),
    k: Any,
    rest: Any,
    f: wp.array(dtype=Any),
):
    t = wp.tid()
    i = bonds[t][0]
    j = bonds[t][1]
    d = x[j] - x[i]
    r = wp.length(d)
    # V = k/2 (r - b)^2  ->  F_j = -k (r - b) d/r,  F_i = -F_j
    fj = d * (-k * (r - rest) / r)
    wp.atomic_add(f, j, fj)
    wp.atomic_sub(f, i, fj)


def eval_ring_spring_forces(term: "RingSpring", positions: wp.array, forces: wp.array) -> None:
    """Accumulate the spring forces of ``term`` into ``forces`` (one thread per bond)."""
    replay_launch(term, _ring_spring_kernel, positions, forces, [term.bonds, term.dtype(term.k), term.dtype(term.rest_length)])


class RingSpring(ForceTerm):
    """Harmonic bond springs ``V = k/2 sum_bonds (b - r_ij)^2`` (paper eq. for V_spr).

    Attributes:
        name: ``"ring_spring"``.
        k: spring constant [energy / length^2].
        rest_length: b [length].
        bonds: wp.array(dtype=wp.vec2i), shape (n_bonds,), on ``device``.
        bonds_np: numpy (n_bonds, 2) int32.
        n_vertices, count (= n_bonds), dtype, device.
    """

    name = "ring_spring"

    def __init__(self, bonds: np.ndarray, n_vertices: int, k: float, rest_length: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.k = positive("spring_k", k)
        self.rest_length = positive("bond_length", rest_length)
        self.bonds_np = np.ascontiguousarray(bonds, dtype=np.int32).reshape(-1, 2)
        self.n_vertices = int(n_vertices)
        if self.bonds_np.size and (self.bonds_np.min() < 0 or self.bonds_np.max() >= self.n_vertices):
            raise ValueError(f"bonds index outside 0..{self.n_vertices - 1}")
        self.count = len(self.bonds_np)
        self.bonds = wp.array(self.bonds_np, dtype=wp.vec2i, device=self.device)
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad V`` into ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_ring_spring_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Spring energy (host float64) of ``positions`` (Warp vec3 array or numpy (N, 3))."""
        x = host_positions(positions)
        r = np.linalg.norm(x[self.bonds_np[:, 1]] - x[self.bonds_np[:, 0]], axis=1)
        return float(0.5 * self.k * np.sum((r - self.rest_length) ** 2))


# ---------------------------------------------------------------------------------------------
# Logarithmic bending
# ---------------------------------------------------------------------------------------------


@wp.kernel
def _ring_bending_kernel(x: wp.array(dtype=Any), n: int, kappa: Any, f: wp.array(dtype=Any)):
    i = wp.tid()
    im = (i + n - 1) % n
    ip = (i + 1) % n
    ua = x[i] - x[im]
    ub = x[ip] - x[i]
    la = wp.length(ua)
    lb = wp.length(ub)
    ea = ua / la
    eb = ub / lb
    c = wp.dot(ea, eb)
    # V = -kappa/2 ln(1 + c);  dV/dc = -kappa / (2 (1 + c))
    dvdc = -kappa / (type(kappa)(2.0) * (type(kappa)(1.0) + c))
    dc_dua = (eb - ea * c) / la
    dc_dub = (ea - eb * c) / lb
    # ua = x_i - x_{i-1}, ub = x_{i+1} - x_i; force = -grad V
    wp.atomic_add(f, im, dc_dua * dvdc)
    wp.atomic_add(f, i, (dc_dub - dc_dua) * dvdc)
    wp.atomic_sub(f, ip, dc_dub * dvdc)


def eval_ring_bending_forces(term: "RingBending", positions: wp.array, forces: wp.array) -> None:
    """Accumulate the bending forces of ``term`` into ``forces`` (one thread per bending angle)."""
    replay_launch(term, _ring_bending_kernel, positions, forces, [term.count, term.dtype(term.kappa)])


class RingBending(ForceTerm):
    """Paper's ring bending ``V_b = -kappa/2 sum_i ln(1 + cos beta_i)``.

    ``cos beta_i = rhat_{i-1,i} . rhat_{i,i+1}``, the angle between consecutive bonds at bead i
    (indices mod N). Minimal (``-kappa/2 ln 2`` per bead) for straight bonds; for small angles it is
    ``kappa/4 beta^2 + const``, i.e. a worm-like chain of bending stiffness kappa/(2 b).
    Singular when a bond folds back (cos beta = -1).

    Attributes: ``name = "ring_bending"``, ``kappa`` [energy], ``n_vertices``, ``count`` (= N),
    ``dtype``, ``device``.
    """

    name = "ring_bending"

    def __init__(self, n_vertices: int, kappa: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.kappa = positive("bending", kappa)
        self.n_vertices = int(n_vertices)
        if self.n_vertices < 3:
            raise ValueError(f"n_beads must be an integer >= 3, got n_beads={n_vertices!r}")
        self.count = self.n_vertices
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad V_b`` into ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_ring_bending_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Bending energy (host float64) of ``positions`` (Warp vec3 array or numpy (N, 3))."""
        x = host_positions(positions)
        u = np.roll(x, -1, axis=0) - x  # u_i = x_{i+1} - x_i
        e = u / np.linalg.norm(u, axis=1, keepdims=True)
        c = np.sum(np.roll(e, 1, axis=0) * e, axis=1)  # angle at bead i between u_{i-1} and u_i
        return float(-0.5 * self.kappa * np.sum(np.log1p(c)))
