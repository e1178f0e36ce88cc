"""Dihedral bending of a triangulated membrane about its reference (spontaneous) angles."""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ._common import NP_TYPES, ForceTerm, check_arrays, check_dtype, host_positions, positive, replay_launch
from .mesh import edge_hinges


def dihedral_angles(positions, hinges: np.ndarray) -> np.ndarray:
    """Signed dihedral angles theta_e of the hinges, (E,) float64 in (-pi, pi].

    For hinge (i, j, k, l) (edge i->j in triangle (i, j, k), j->i in (j, i, l), outward normals
    n1, n2): ``theta = atan2((n1 x n2) . e, n1 . n2)`` with e the unit edge vector from i to j.
    theta is the angle between the two outward normals; positive where the surface is convex
    (a sphere has theta > 0 on every edge), negative where it is concave, 0 when flat.
    atan2 keeps it accurate near 0 and near pi.
    """
    x = host_positions(positions)
    h = np.asarray(hinges, dtype=np.int64)
    xi, xj, xk, xl = (x[h[:, c]] for c in range(4))
    n1 = np.cross(xj - xi, xk - xi)
    n2 = np.cross(xi - xj, xl - xj)
    e = xj - xi
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    n2 /= np.linalg.norm(n2, axis=1, keepdims=True)
    return np.arctan2(np.sum(np.cross(n1, n2) * e, axis=1), np.sum(n1 * n2, axis=1))


@wp.func
def dihedral_hinge_forces(xi: Any, xj: Any, xk: Any, xl: Any, kappa: Any, theta0: Any):
    """Forces ``(f_i, f_j, f_k, f_l)`` of the dihedral bending energy
    ``kappa (1 - cos(theta - theta0))`` of one hinge (edge i->j, opposite vertices k and l). The
    one implementation of the element, used by the particle kernel below and by the fused IBM step
    (lbib.ibm.fused)."""
    E = xj - xi
    n1 = wp.cross(E, xk - xi)
    n2 = wp.cross(xi - xj, xl - xj)
    el2 = wp.dot(E, E)
    el = wp.sqrt(el2)
    nn1 = wp.dot(n1, n1)
    nn2 = wp.dot(n2, n2)
    e = E / el
    sin_t = wp.dot(wp.cross(n1, n2), e)
    cos_t = wp.dot(n1, n2)
    theta = wp.atan2(sin_t, cos_t)  # the normalisations |n1||n2| cancel in atan2
    # grad theta: pushing an opposite vertex outward along its face normal flattens the hinge,
    # d theta/d x_k = -|E| n1/|n1|^2, d theta/d x_l = -|E| n2/|n2|^2; the edge vertices take minus
    # these, split by where the feet of the perpendiculars from x_k, x_l fall on the edge
    gk = n1 * (-el / nn1)
    gl = n2 * (-el / nn2)
    ak = wp.dot(xk - xi, E) / el2
    al = wp.dot(xl - xi, E) / el2
    one = type(kappa)(1.0)
    gi = -(gk * (one - ak) + gl * (one - al))
    gj = -(gk * ak + gl * al)
    # E_e = kappa (1 - cos(theta - theta0))  ->  F = -kappa sin(theta - theta0) grad theta
    c = -kappa * wp.sin(theta - theta0)
    return gi * c, gj * c, gk * c, gl * c


@wp.kernel
def _dihedral_kernel(
    x: wp.array(dtype=Any),
    hinges: wp.array(dtype=wp.vec4i),
    theta0: wp.array(dtype=Any),
    kappa: Any,
    f: wp.array(dtype=Any),
):
    t = wp.tid()
    h = hinges[t]
    fi, fj, fk, fl = dihedral_hinge_forces(x[h[0]], x[h[1]], x[h[2]], x[h[3]], kappa, theta0[t])
    wp.atomic_add(f, h[0], fi)
    wp.atomic_add(f, h[1], fj)
    wp.atomic_add(f, h[2], fk)
    wp.atomic_add(f, h[3], fl)


def eval_dihedral_forces(term: "DihedralBending", positions: wp.array, forces: wp.array) -> None:
    """Accumulate the dihedral bending forces of ``term`` into ``forces`` (one thread per edge)."""
    replay_launch(term, _dihedral_kernel, positions, forces, [term.hinges, term.theta0, term.dtype(term.kappa)])


class DihedralBending(ForceTerm):
    """Dihedral bending ``E = kappa sum_edges (1 - cos(theta_e - theta0_e))`` (Krüger's form).

    theta_e: signed angle between the outward normals of the two triangles of edge e
    (:func:`dihedral_angles`), theta0_e its value on the reference (stress-free) shape, so a sphere
    at rest is force free (the paper's printed ``-kappa/2 sum (1 - cos beta)`` has the wrong sign and
    no rest angle, docs/conventions.md §2.2). Small deviations: ``E ~ kappa/2 sum (theta - theta0)^2``.
    Relation to the Helfrich modulus k_c (``k_c/2 integral (2H)^2 dA``): an equilateral triangulation
    of edge b bent (small angles) into a cylinder of radius R about an axis along one edge family has
    dihedral angle b sqrt(3)/(2 R) on the axis-parallel edges and 0 on the others, so its energy per
    area is ``sqrt(3) kappa / (4 R^2)``, i.e. ``k_c = sqrt(3)/2 kappa`` (Gompper & Kroll, J. Phys. I 6,
    1305 (1996)); about the perpendicular axis we measure k_c = 0.88 kappa. The mapping depends on the
    lattice orientation at the percent level; the paper's capsule kappa is used as the kappa here.

    Attributes:
        name: ``"dihedral_bending"``; kappa [energy].
        hinges: wp.array(dtype=wp.vec4i) (E,) rows (i, j, k, l) as in :func:`mesh.edge_hinges`;
        hinges_np: numpy (E, 4) int32; theta0: wp.array(dtype) (E,) rest angles; theta0_np (E,) float64;
        n_vertices; count (= E); dtype; device.
    ``allow_boundary=True`` accepts open patches (boundary edges carry no bending).
    """

    name = "dihedral_bending"

    def __init__(self, reference_positions, triangles, kappa: float, dtype, device, allow_boundary: bool = False):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.kappa = positive("bending", kappa)
        ref = np.asarray(reference_positions, dtype=np.float64)
        self.n_vertices = len(ref)
        self.hinges_np = edge_hinges(triangles, allow_boundary=allow_boundary)
        self.theta0_np = dihedral_angles(ref, self.hinges_np)
        self.count = len(self.hinges_np)
        self.hinges = wp.array(self.hinges_np, dtype=wp.vec4i, device=self.device)
        self.theta0 = wp.array(self.theta0_np.astype(NP_TYPES[self.dtype]), dtype=self.dtype, device=self.device)
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad E`` into ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_dihedral_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Bending energy (host float64) at ``positions``."""
        theta = dihedral_angles(positions, self.hinges_np)
        return float(self.kappa * np.sum(1.0 - np.cos(theta - self.theta0_np)))
