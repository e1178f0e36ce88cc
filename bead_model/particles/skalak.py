"""Skalak membrane law on linear (constant-strain) triangles, beside the neo-Hookean law.

References:
    R. Skalak, A. Tozeren, R. P. Zarda, S. Chien, "Strain energy function of red blood cell
    membranes", Biophys. J. 13, 245 (1973): the law.
    D. Barthès-Biesel, A. Diaz, E. Dhenin, J. Fluid Mech. 460, 211 (2002): the form
    ``w = G_s/4 (I1^2 + 2 I1 - 2 I2 + C I2^2)`` with C > -1/2, its small-strain moduli and its
    principal tensions.
    T. Krüger, F. Varnik, D. Raabe, Comput. Math. Appl. 61, 3485 (2011): the element (the
    deformation gradient of each triangle, nodal forces as derivatives of the element energy), as
    in :mod:`.membrane`.
"""
from __future__ import annotations

import math
from numbers import Real
from typing import Any

import numpy as np
import warp as wp

from ._common import check_dtype, positive
from .membrane import TriangleMembrane, triangle_law_kernel

#: the least area-dilation parameter: K = G_s (1 + 2 C) must be positive
SKALAK_C_MIN = -0.5


@wp.func
def skalak_triangle_forces(x0: Any, x1: Any, x2: Any, m: Any, area0: Any, g: Any, c: Any):
    """Minus the Skalak forces on vertices 1 and 2 of one triangle, ``(h1, h2)`` (vertex 0 gets
    ``h1 + h2``): the gradient of ``A0 w`` (:class:`SkalakMembrane`) with respect to x1 and x2.
    ``m`` = Dm^-1 as a vec4 (row-major 2x2), ``area0`` the reference area, ``g`` the shear modulus
    G_s, ``c`` the area-dilation parameter C. The one implementation of the element, used by the
    particle kernel and by the fused IBM step (lbib.ibm.fused)."""
    e1 = x1 - x0
    e2 = x2 - x0
    # deformation gradient F = Ds Dm^-1 (3x2), columns c1, c2; C = F^T F
    c1 = e1 * m[0] + e2 * m[2]
    c2 = e1 * m[1] + e2 * m[3]
    C00 = wp.dot(c1, c1)
    C01 = wp.dot(c1, c2)
    C11 = wp.dot(c2, c2)
    one = type(g)(1.0)
    a = C00 + C11 - one  # I1 + 1
    b = c * (C00 * C11 - C01 * C01 - one) - one  # C I2 - 1
    # dW/dF = A0 G_s ((I1 + 1) F + (C I2 - 1) F adj(C))
    p1 = (c1 * a + (c1 * C11 - c2 * C01) * b) * (area0 * g)
    p2 = (c2 * a + (c2 * C00 - c1 * C01) * b) * (area0 * g)
    # dW/dDs = P Dm^-T: gradient w.r.t. x1 and x2; x0 gets minus their sum
    h1 = p1 * m[0] + p2 * m[1]
    h2 = p1 * m[2] + p2 * m[3]
    return h1, h2


def check_skalak_C(value) -> float:
    """``float(value)`` if it is a finite real number > -1/2, else ``ValueError`` naming ``skalak_C``."""
    if (isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value))
            or value <= SKALAK_C_MIN):
        raise ValueError(f"skalak_C must be a finite number > {SKALAK_C_MIN} (area-dilation modulus "
                         f"G_s (1 + 2 C) > 0), got skalak_C={value!r}")
    return float(value)


def skalak_tension(shear_modulus: float, skalak_C: float, l1, l2):
    """Principal Cauchy tensions ``(T1, T2)`` (force per deformed length) of a homogeneous stretch
    ``(l1, l2)`` (floats or numpy arrays): ``T1 = G_s l1/l2 (l1^2 - 1 + C l2^2 (l1^2 l2^2 - 1))``
    (and 1 <-> 2), ``T_i = (1/l_j) dw/dl_i`` of :class:`SkalakMembrane`'s w."""
    g, c = float(shear_modulus), float(skalak_C)
    i2 = l1**2 * l2**2 - 1.0
    return (g * l1 / l2 * (l1**2 - 1.0 + c * l2**2 * i2), g * l2 / l1 * (l2**2 - 1.0 + c * l1**2 * i2))


class SkalakMembrane(TriangleMembrane):
    """2D Skalak membrane, linear (constant-strain) triangles about a stored reference shape.

    Strain energy per reference area (Skalak et al. 1973, in the form of Barthès-Biesel et al. 2002):
        ``w = G_s/4 (I1^2 + 2 I1 - 2 I2 + C I2^2)``,  ``I1 = l1^2 + l2^2 - 2``,  ``I2 = l1^2 l2^2 - 1``,
    l1, l2 the principal stretches, G_s the surface shear modulus, C > -1/2 the (dimensionless)
    area-dilation parameter. With F = Ds Dm^-1 and C_R = F^T F as in :class:`NeoHookeanMembrane`
    (``I1 = tr C_R - 2``, ``I2 = det C_R - 1``, ``d I2 / d C_R = adj C_R``), the nodal forces are
    ``-dW_t/dx = -A0 G_s ((I1 + 1) F + (C I2 - 1) F adj(C_R)) Dm^-T`` (exact derivative of W).

    Principal Cauchy tensions (force per deformed length) of a homogeneous stretch
    (:func:`skalak_tension`):
        ``T1 = G_s l1/l2 (l1^2 - 1 + C l2^2 (l1^2 l2^2 - 1))``  (and 1 <-> 2).

    Small strain (l_i = 1 + e_i): ``w = K/2 (e1 + e2)^2 + G_s/2 (e1 - e2)^2 + O(e^3)`` with the
    area-dilation modulus ``K = G_s (1 + 2 C)`` and the shear modulus G_s, the same as the
    neo-Hookean law of G = G_s, whose K is 3 G (Skalak with C = 1 is its small-strain twin). For an
    isotropic stretch ``w = K/2 alpha^2 + O(alpha^3)``, alpha = l^2 - 1 the area strain.

    Inflated sphere: a uniform isotropic stretch l of every triangle (the reference sphere scaled by
    l) carries the isotropic tension ``T = (1/(2 l)) dw/dl = G_s (l^2 - 1)(1 + C l^2 (l^2 + 1))``, the
    Laplace pressure across the sphere of radius r = l R is ``2 T / r``, and the nodal forces of the
    linear elements are exactly ``f_i = -T dA/dx_i`` (A the deformed polyhedron's area: every element
    carries the same in-plane stress, and ``dA_t/dF = A0_t J F^-T``).

    Attributes:
        name: ``"skalak"``; shear_modulus: G_s [energy / area]; skalak_C: C [1].
        triangles, dm_inv, area0, n_vertices, count, dtype, device: as :class:`TriangleMembrane`.
    """

    name = "skalak"
    element = skalak_triangle_forces
    kernel = triangle_law_kernel(skalak_triangle_forces)

    def __init__(self, reference_positions, triangles, shear_modulus: float, skalak_C: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.shear_modulus = positive("shear_modulus", shear_modulus)
        self.skalak_C = check_skalak_C(skalak_C)
        self._set_reference(reference_positions, triangles)
        self._freeze()

    def law_parameter(self) -> float:
        """C, the area-dilation parameter."""
        return self.skalak_C

    def energy(self, positions) -> float:
        """Membrane energy ``sum_t A0_t w(I1, I2)`` (host float64) at ``positions``."""
        i1, i2 = self.invariants(positions)
        w = 0.25 * self.shear_modulus * (i1**2 + 2.0 * i1 - 2.0 * i2 + self.skalak_C * i2**2)
        return float(np.sum(self.area0_np * w))
