"""Membrane elements on linear triangles (reference data, strain invariants) and the neo-Hookean law
(Krüger's formulation); the Skalak law on the same elements is :mod:`.skalak`.

References:
    T. Krüger, F. Varnik, D. Raabe, Comput. Math. Appl. 61, 3485 (2011), and T. Krüger, PhD thesis
    (Bochum 2011 / Springer 2012): constant-strain triangles, in-plane deformation gradient from the
    reference to the deformed triangle, nodal forces as derivatives of the element energy.
    D. Barthès-Biesel, A. Diaz, E. Dhenin, J. Fluid Mech. 460, 211 (2002): the 2D neo-Hookean law.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ._common import NP_TYPES, VEC4_TYPES, ForceTerm, check_arrays, check_dtype, host_positions, positive, recorded_launches


def reference_triangle_data(reference_positions: np.ndarray, triangles: np.ndarray):
    """Per-triangle reference data: inverse edge matrix and reference area.

    Each reference triangle (X0, X1, X2) gets a local orthonormal frame (e1 along X1 - X0, e2 in its
    plane); ``Dm = [[E1.e1, E2.e1], [E1.e2, E2.e2]]`` with E1 = X1 - X0, E2 = X2 - X0.

    Returns:
        dm_inv: numpy (F, 4) float64, ``Dm^-1`` row-major (m00, m01, m10, m11).
        area0: numpy (F,) float64, reference areas A0.
    """
    X = np.asarray(reference_positions, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    E1 = X[t[:, 1]] - X[t[:, 0]]
    E2 = X[t[:, 2]] - X[t[:, 0]]
    n = np.cross(E1, E2)
    nn = np.linalg.norm(n, axis=1)
    if np.any(nn <= 0):
        raise ValueError("reference mesh has a degenerate (zero-area) triangle")
    l1 = np.linalg.norm(E1, axis=1)
    a = l1
    b = np.sum(E2 * E1, axis=1) / l1
    d = nn / l1  # = E2 . e2 > 0
    # Dm = [[a, b], [0, d]]  ->  Dm^-1 = [[1/a, -b/(a d)], [0, 1/d]]
    dm_inv = np.stack([1.0 / a, -b / (a * d), np.zeros_like(a), 1.0 / d], axis=1)
    return dm_inv, 0.5 * nn


@wp.func
def neo_hookean_triangle_forces(x0: Any, x1: Any, x2: Any, m: Any, area0: Any, g: Any):
    """Minus the neo-Hookean forces on vertices 1 and 2 of one triangle, ``(h1, h2)`` (vertex 0
    gets ``h1 + h2``): the gradient of ``A0 w`` (the docstring of :class:`NeoHookeanMembrane`)
    with respect to x1 and x2. ``m`` = Dm^-1 as a vec4 (row-major 2x2), ``area0`` the reference
    area, ``g`` the shear modulus. The one implementation of the element, used (through
    :func:`neo_hookean_element`) by the particle kernel below and by the fused IBM step (lbib.ibm.fused)."""
    e1 = x1 - x0
    e2 = x2 - x0
    # deformation gradient F = Ds Dm^-1 (3x2), columns c1, c2
    c1 = e1 * m[0] + e2 * m[2]
    c2 = e1 * m[1] + e2 * m[3]
    C00 = wp.dot(c1, c1)
    C01 = wp.dot(c1, c2)
    C11 = wp.dot(c2, c2)
    J2 = C00 * C11 - C01 * C01  # det C = (l1 l2)^2
    s = type(g)(1.0) / (J2 * J2)
    # dW/dF = A0 G (F - F adj(C) / det(C)^2)
    p1 = (c1 - (c1 * C11 - c2 * C01) * s) * (area0 * g)
    p2 = (c2 - (c2 * C00 - c1 * C01) * s) * (area0 * g)
    # dW/dDs = P Dm^-T: gradient w.r.t. x1 and x2; x0 gets minus their sum
    h1 = p1 * m[0] + p2 * m[1]
    h2 = p1 * m[2] + p2 * m[3]
    return h1, h2


def triangle_law_kernel(element):
    """The force kernel of one membrane law on linear triangles, from its element function
    ``element(x0, x1, x2, dm_inv, area0, g, c) -> (h1, h2)`` (the energy gradients on vertices 1 and
    2; vertex 0 takes minus their sum, so the element's forces sum to zero): thread t is triangle t,
    ``g`` the shear modulus and ``c`` the law's second parameter (unused by neo-Hookean). Inputs:
    positions ``x`` (N,) vec, ``tris`` (F,) vec3i, ``dm_inv`` (F,) vec4 (reference Dm^-1), ``area0``
    (F,) reference areas; ``f`` (N,) forces, accumulated (atomics)."""

    # named after the element, so that a profile can tell the laws apart
    @wp.kernel(name=f"{element.key.strip('_')}_kernel", module="unique")
    def kernel(x: wp.array(dtype=Any), tris: wp.array(dtype=wp.vec3i), dm_inv: wp.array(dtype=Any),
               area0: wp.array(dtype=Any), g: Any, c: Any, f: wp.array(dtype=Any)):
        t = wp.tid()
        i0 = tris[t][0]
        i1 = tris[t][1]
        i2 = tris[t][2]
        h1, h2 = element(x[i0], x[i1], x[i2], dm_inv[t], area0[t], g, c)
        wp.atomic_sub(f, i1, h1)
        wp.atomic_sub(f, i2, h2)
        wp.atomic_add(f, i0, h1 + h2)

    return kernel


def eval_triangle_law(term: "TriangleMembrane", kernel, positions: wp.array, forces: wp.array,
                      c: float = 0.0) -> None:
    """Accumulate the forces of membrane term ``term`` into ``forces`` with its law's ``kernel``
    (:func:`triangle_law_kernel`; one thread per triangle, recorded launches per array pair);
    ``c`` the law's second parameter. Returns at once without triangles."""
    if term.count == 0:
        return

    def record(x, f):
        return [wp.launch(kernel, dim=term.count,
                          inputs=[x, term.triangles, term.dm_inv, term.area0, term.dtype(term.shear_modulus),
                                  term.dtype(c)],
                          outputs=[f], device=x.device, record_cmd=True)]

    for cmd in recorded_launches(term, positions, forces, record):
        cmd.launch()


@wp.func
def neo_hookean_element(x0: Any, x1: Any, x2: Any, m: Any, area0: Any, g: Any, c: Any):
    """:func:`neo_hookean_triangle_forces` in the element signature of :func:`triangle_law_kernel`
    (the law has no second parameter: ``c`` is unused)."""
    return neo_hookean_triangle_forces(x0, x1, x2, m, area0, g)


class TriangleMembrane(ForceTerm):
    """Base of the in-plane membrane laws on linear (constant-strain) triangles: the reference data of
    every element, the strain invariants of a configuration and the force evaluation. A law adds
    its parameters, its ``kernel`` (:func:`triangle_law_kernel` of its element function), its
    :meth:`law_parameter` and its energy density.

    Attributes set by :meth:`_set_reference`: reference_positions (N, 3) float64; triangles_np (F, 3)
    int32; n_vertices; count (= F); dm_inv_np (F, 4) / area0_np (F,) float64
    (:func:`reference_triangle_data`); triangles wp.array(vec3i) (F,); dm_inv wp.array(vec4) (F,);
    area0 wp.array(dtype) (F,) on ``device``.
    """

    #: the law's element function ``(x0, x1, x2, dm_inv, area0, g, c) -> (h1, h2)`` and its force
    #: kernel (:func:`triangle_law_kernel`); the batched model builds its kernel from the element too
    element = None
    kernel = None

    def law_parameter(self) -> float:
        """The law's second parameter passed to its kernel after the shear modulus (none: 0)."""
        return 0.0

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad W`` into ``forces`` (wp.array of vec3, shape (N,)), one thread per triangle."""
        check_arrays(self, positions, forces)
        eval_triangle_law(self, self.kernel, positions, forces, self.law_parameter())

    def _set_reference(self, reference_positions, triangles) -> None:
        self.reference_positions = np.asarray(reference_positions, dtype=np.float64)
        self.triangles_np = np.ascontiguousarray(triangles, dtype=np.int32)
        self.n_vertices = len(self.reference_positions)
        self.count = len(self.triangles_np)
        self.dm_inv_np, self.area0_np = reference_triangle_data(self.reference_positions, self.triangles_np)
        npt = NP_TYPES[self.dtype]
        self.triangles = wp.array(self.triangles_np, dtype=wp.vec3i, device=self.device)
        self.dm_inv = wp.array(self.dm_inv_np.astype(npt), dtype=VEC4_TYPES[self.dtype], device=self.device)
        self.area0 = wp.array(self.area0_np.astype(npt), dtype=self.dtype, device=self.device)

    def invariants(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """Per-triangle strain invariants ``(I1, I2)`` (each (F,) float64) at ``positions``:
        ``I1 = tr C - 2 = l1^2 + l2^2 - 2``, ``I2 = det C - 1 = l1^2 l2^2 - 1``."""
        x = host_positions(positions)
        t = self.triangles_np
        e1 = x[t[:, 1]] - x[t[:, 0]]
        e2 = x[t[:, 2]] - x[t[:, 0]]
        m = self.dm_inv_np
        c1 = e1 * m[:, 0:1] + e2 * m[:, 2:3]
        c2 = e1 * m[:, 1:2] + e2 * m[:, 3:4]
        C00 = np.sum(c1 * c1, axis=1)
        C01 = np.sum(c1 * c2, axis=1)
        C11 = np.sum(c2 * c2, axis=1)
        return C00 + C11 - 2.0, C00 * C11 - C01**2 - 1.0


class NeoHookeanMembrane(TriangleMembrane):
    """2D neo-Hookean membrane, linear (constant-strain) triangles about a stored reference shape.

    Strain energy per reference area (Barthès-Biesel et al. 2002; Krüger et al. 2011):
        ``w = G/2 (I1 - 1 + 1/(I2 + 1))``,  ``I1 = l1^2 + l2^2 - 2``,  ``I2 = l1^2 l2^2 - 1``,
    with l1, l2 the principal stretches of the triangle. In terms of the 3x2 deformation gradient
    F = Ds Dm^-1 (deformed edges over reference edges, any in-plane frame) and C = F^T F:
    ``I1 + 2 = tr C``, ``I2 + 1 = det C``, so ``W_t = A0_t G/2 (tr C - 3 + 1/det C)`` and the nodal
    forces are ``-dW_t/dx = -A0 G (F - F C^-1 / det C) Dm^-T`` (exact derivative of W, no small-strain
    approximation). Cauchy tension (force per deformed length) of a homogeneously stretched patch:
        ``T1 = G / (l1 l2) (l1^2 - 1/(l1 l2)^2)``  (and 1 <-> 2);
    small strain: surface shear modulus G, area-dilation modulus 3 G.

    Attributes:
        name: ``"neo_hookean"``; shear_modulus: G [energy / area].
        triangles: wp.array(dtype=wp.vec3i) (F,); dm_inv: wp.array(vec4) (F,) reference ``Dm^-1``;
        area0: wp.array(dtype) (F,) reference areas; n_vertices; count (= F); dtype; device.
    """

    name = "neo_hookean"
    element = neo_hookean_element
    kernel = triangle_law_kernel(neo_hookean_element)

    def __init__(self, reference_positions, triangles, shear_modulus: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.shear_modulus = positive("shear_modulus", shear_modulus)
        self._set_reference(reference_positions, triangles)
        self._freeze()

    def energy(self, positions) -> float:
        """Membrane energy ``sum_t A0_t w(I1, I2)`` (host float64) at ``positions``."""
        i1, i2 = self.invariants(positions)
        w = 0.5 * self.shear_modulus * (i1 - 1.0 + 1.0 / (i2 + 1.0))
        return float(np.sum(self.area0_np * w))
