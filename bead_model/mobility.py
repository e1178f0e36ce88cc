"""Hydrodynamic mobility of a bead model: Oseen (unbounded) and Blake (no-slip plane walls).

Units are the bead model's own (the paper's: eta = 1, lengths in the units of d = 60). All
positions are in the paper frame: flow along y, walls normal to x.

The mobility maps bead forces to bead velocities, ``u_i = sum_j M_ij F_j`` with ``M_ij`` a 3x3
block. Two implementations of every mobility exist and are compared by the tests:

* :meth:`Mobility.velocities` -- a matrix-free Warp kernel, one thread per target bead ``i`` looping
  over all source beads ``j`` (O(N^2) work, O(N) memory), on the device of the arrays it gets;
* :meth:`Mobility.dense` -- a pure numpy reference that assembles the full ``(3N, 3N)`` float64
  matrix from the index formulas (for tests and small N).

Oseen (Dhont 1996, eq. in Sec. 2 of the paper)::

    M_ii = delta_ab / (6 pi eta a)
    M_ij = 1/(8 pi eta r) (delta_ab + r_a r_b / r^2),    r = r_i - r_j,  i != j

Blake (1971), derived here for a wall at local coordinate ``xl = 0`` with the fluid at ``xl > 0``
(``n`` = wall-normal index, i.e. x; ``s_b = 1 - 2 delta_bn``: +1 for force components parallel
to the wall, -1 for the normal one). Source bead ``j`` at height ``h = xl_j > 0``, its image at
``xl = -h``, ``R = r_i - r_j_image`` (so ``R_n = xl_i + h > 0``). Blake's paper form is::

    u_a = F_b/(8 pi eta) [ G_ab(r) - G_ab(R)
                           + 2h (d_bg d_gk - d_bn d_nk) d/dR_k { h R_a/R^3 - (d_an/R + R_a R_n/R^3) } ]

with ``G_ab(r) = d_ab/r + r_a r_b/r^3``, g summed over the two wall-parallel directions, so that
``(d_bg d_gk - d_bn d_nk) = s_b d_bk``. Carrying out the derivative::

    8 pi eta M_ab = G_ab(r) - G_ab(R)
        + 2 h^2 s_b (d_ab/R^3 - 3 R_a R_b/R^5)                                   (Stokes doublet)
        - 2 h   s_b (d_ab R_n - d_an R_b + d_bn R_a - 3 R_a R_b R_n/R^2) / R^3    (source doublet)

For ``i = j`` the Oseen part ``G(r)/(8 pi eta)`` is replaced by the self term ``d_ab/(6 pi eta a)``
and the wall part is evaluated at ``R = 2h e_n``; this gives the Faxen/Lorentz leading-order
self-mobilities ``(1 - 9/16 a/h)/(6 pi eta a)`` parallel and ``(1 - 9/8 a/h)/(6 pi eta a)`` normal.

Errors in the paper's printed Blake tensor (docs/conventions.md §2.1), and the test that catches each:

* the sign factor is printed ``(1 - 2 delta_{beta y})`` and the source doublet uses ``r^y``, the
  *flow* index; the correct index is the wall-normal one, x. With y the flow field of a point force
  does not vanish on the wall plane: ``test_mobility.py::test_blake_no_slip_on_wall`` (and the
  self-mobility limits, ``test_blake_self_mobility_leading_order``).
* the image is printed at ``x_j + 2 h_j`` for every wall; it is at ``x_j - 2 h_j`` for a wall at
  ``x = -d`` below the bead and ``x_j + 2 h_j`` for the wall at ``x = +d``. A wrong image point breaks
  no-slip and reciprocity (``test_blake_no_slip_on_wall``, ``test_blake_reciprocity``).
* ``h_j`` is the distance of the *source* bead j from *that* wall (per wall, not a global height);
  using the target's height breaks reciprocity (``test_blake_reciprocity``).

Real walls are mapped to the local frame: a wall at ``x = x_w`` with the fluid on side ``sigma``
(+1: fluid at ``x > x_w``; -1: fluid at ``x < x_w``) has ``xl = sigma (x - x_w)``. For ``sigma = -1``
(e.g. the wall at ``x = +d``) the x components of forces and velocities flip, so the blocks
``M_xy, M_yx, M_xz, M_zx`` change sign: ``M = P M_local P`` with ``P = diag(sigma, 1, 1)``.

Several walls (the channel, walls at ``x = -d`` and ``x = +d``) are treated, as in the paper, by
superposing the single-wall corrections::

    M = M_Oseen + sum_w (M_Blake,w - M_Oseen)

This is an approximation (the exact two-wall Green's function is not a superposition of images;
Jones 2004 finds it reasonable when the channel is more than about five particle sizes wide).
An unbounded :class:`Oseen` mobility never evaluates any wall code.

Rotne-Prager-Yamakawa (``RPY``; Rotne & Prager 1969, J. Chem. Phys. 50, 4831; Yamakawa 1970,
J. Chem. Phys. 53, 436). The beads are spheres of radius ``a`` (the mobility of two spheres to
O(a^2/r^2) beyond Oseen): ``M_ij = (1 + a^2/6 lap_i)(1 + a^2/6 lap_j) G(r_i - r_j)/(8 pi eta)``,
i.e. for ``r >= 2a``::

    M_ij = 1/(8 pi eta r) [ (1 + 2a^2/(3r^2)) I + (1 - 2a^2/r^2) rhat rhat ]
         = M_Oseen + a^2/3 lap M_Oseen           (lap G = 2I/r^3 - 6 r r/r^5; lap^2 G = 0)

and, for overlapping beads ``r < 2a`` (Rotne & Prager's regularisation: the average of the Oseen
flow over the surface of the overlapping sphere)::

    M_ij = 1/(6 pi eta a) [ (1 - 9r/(32a)) I + (3r/(32a)) rhat rhat ]

The two branches meet with equal value and first derivative at ``r = 2a`` and the second one gives
the self term ``I/(6 pi eta a)`` at ``r = 0``. The matrix is positive definite for any
configuration, overlaps included (it is the Gram matrix of the surface-averaged Stokeslets of the
beads; Wajnryb, Mizerski, Zuk & Szymczak 2013, J. Fluid Mech. 731 R3), so a capsule's bead radius
is not bounded by the Oseen positivity limit below.

RPY near a no-slip wall (``RPYWall``; Swan & Brady 2007, Phys. Fluids 19, 113306, App. C). The same
Faxen operators applied to the Blake tensor: ``M_ij = M_RPY,ij + (1 + a^2/6 lap_i)(1 + a^2/6 lap_j)
(M_Blake - M_Oseen)_ij``. In the local wall frame (wall at ``xl = 0``, normal ``n``), with
``R = r_i - image(r_j)`` measured in units of ``a``, ``e = R/|R|``, ``e_n = e . n`` and
``t = h_j / (xl_i + h_j)`` (the source's share of ``R_n``)::

    8 pi eta a (M_SB - M_RPY)_ab = A d_ab + B e_a e_b + C e_a n_b + D n_a e_b + E n_a n_b
    A = -[3 (1 + 2t(1-t) e_n^2)/R + 2 (1 - 3 e_n^2)/R^3 - 2 (1 - 5 e_n^2)/R^5] / 3
    B = -[3 (1 - 6t(1-t) e_n^2)/R - 6 (1 - 5 e_n^2)/R^3 + 10 (1 - 7 e_n^2)/R^5] / 3
    C = 2/3 e_n [3t (1 - 6(1-t) e_n^2)/R - 6 (1 - 5 e_n^2)/R^3 + 10 (2 - 7 e_n^2)/R^5]
    D = 2/3 e_n [3t/R - 10/R^5]
    E = -4/3 [3 t^2 e_n^2/R + 3 e_n^2/R^3 + (2 - 15 e_n^2)/R^5]

At ``i = j`` (``R = 2h n``, ``t = 1/2``) this reduces to the self term with the Faxen/Lorentz wall
corrections of a sphere to O((a/h)^5) at the RPY level, ``xi = a/h``::

    6 pi eta a M_ii,parallel = 1 - 9/16 xi + 1/8 xi^3 - 1/16 xi^5
    6 pi eta a M_ii,normal   = 1 - 9/8 xi  + 1/2 xi^3 - 1/8 xi^5

(Faxen's exact parallel series has a further -45/256 xi^4 from the sphere's higher multipoles,
outside the RPY approximation; tests/test_mobility_rpy.py checks both statements, and the whole
closed form against finite-difference Laplacians of :class:`Blake`). The walls are mapped to the
local frame and superposed exactly as for Blake: ``M = M_RPY + sum_w (M_SB,w - M_RPY)``. Beads must
be more than ``a`` from every wall (the formula assumes the sphere does not cut the wall).

Pair precision. ``pair_precision`` (:data:`PAIR_PRECISIONS`, every mobility's parameter) is an
accuracy/cost knob of :meth:`Mobility.velocities`. ``"float64"`` (default) does everything in the
arrays' precision. ``"float32"`` keeps the quantities formed from absolute positions in float64 --
``r = r_i - r_j`` and, per wall, the source height ``h = sig (x_j - x_w)`` and the image separation
``R`` -- then rounds r, R, h, a, 1/a and the (local) force to float32, evaluates the same bulk and
wall rules in float32 (:func:`float32_bulk`, :func:`float32_wall`) and adds each pair's result,
back in float64, to the float64 sum over sources; the self term and ``1/(8 pi eta)`` stay float64.
Rounding separations rather than positions keeps each pair's relative error near float32's 6e-8
wherever the particle is: on a 162-bead capsule in the channel the product differs from float64
by about 1e-7 of max|u| (``tests/test_mobility_f32pairs.py``). On a GPU, float64 square roots and
divisions are long instruction sequences and are what the wall kernels spend their time on. The
float32 kernels are ``<rule>_f32pair_accumulate_kernel`` (e.g. ``blake_f32pair_accumulate_kernel``);
:meth:`Mobility.dense` stays the float64 reference.

Positivity. Unlike Rotne-Prager, the Oseen matrix with the point self term is not positive
definite when beads are dense: for beads on a sphere its uniform-inflation mode has mobility about
``1/(6 pi eta a) - 1/(4 pi eta l)`` (``l`` the radius of a mesh cell; the continuum value is zero,
a uniform normal traction on a sphere drives no flow), negative for ``a > 2 l / 3``. A volume
constraint then drives that mode unstably. The paper's capsule (N = 642, b = 1, a = 0.4) is on the
wrong side (lowest eigenvalue -0.26/(6 pi eta a)); a <= 0.3 is positive. See
``tests/test_bead_capsule.py::test_oseen_capsule_positivity_depends_on_bead_radius``.
"""
from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import warp as wp

from ._checks import positive

__all__ = [
    "Wall",
    "lower_wall",
    "upper_wall",
    "channel_walls",
    "Mobility",
    "Oseen",
    "Blake",
    "RPY",
    "RPYWall",
    "MOBILITIES",
    "make_mobility",
    "PAIR_PRECISIONS",
]

#: the arithmetic of each pair's tensor in :meth:`Mobility.velocities` (module docstring)
PAIR_PRECISIONS = ("float64", "float32")


# --------------------------------------------------------------------------------------------
# Walls
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Wall:
    """A no-slip plane wall normal to x (paper frame).

    Attributes:
        position: x coordinate of the wall plane (bead-model length units), float.
        fluid_side: +1 if the fluid (and the beads) are at ``x > position``, -1 if at ``x < position``.
    """

    position: float
    fluid_side: int = 1

    def __post_init__(self):
        if not math.isfinite(float(self.position)):
            raise ValueError(f"Wall: position must be finite, got {self.position!r}")
        if self.fluid_side not in (1, -1):
            raise ValueError(f"Wall: fluid_side must be +1 or -1, got {self.fluid_side!r}")

    def heights(self, x: np.ndarray) -> np.ndarray:
        """Distance ``h = fluid_side (x - position)`` of points from the wall; shape of ``x``."""
        return self.fluid_side * (np.asarray(x, dtype=np.float64) - float(self.position))


def lower_wall(d: float) -> Wall:
    """The wall at ``x = -d`` with the fluid above it (``x > -d``)."""
    positive("d", d)
    return Wall(position=-float(d), fluid_side=1)


def upper_wall(d: float) -> Wall:
    """The wall at ``x = +d`` with the fluid below it (``x < +d``)."""
    positive("d", d)
    return Wall(position=float(d), fluid_side=-1)


def channel_walls(d: float) -> list[Wall]:
    """The two walls of the paper's channel, at ``x = -d`` and ``x = +d``."""
    return [lower_wall(d), upper_wall(d)]


# --------------------------------------------------------------------------------------------
# Warp functions and kernels (matrix-free)
# --------------------------------------------------------------------------------------------
@wp.func
def _stokeslet_apply(r: Any, f: Any):
    """(I/|r| + r r^T/|r|^3) f, the Oseen tensor times 8 pi eta applied to f."""
    inv_r = type(r[0])(1.0) / wp.length(r)
    return (f + r * (wp.dot(r, f) * inv_r * inv_r)) * inv_r


@wp.func
def _blake_correction_apply(R: Any, h: Any, f: Any):
    """8 pi eta (M_Blake - M_Oseen) f in the local wall frame (wall-normal component 0).

    R = r_i - image of r_j (R[0] = xl_i + h > 0), h = height of the source bead, f the local force.
    """
    one = type(h)(1.0)
    two = type(h)(2.0)
    three = type(h)(3.0)
    inv_R = one / wp.length(R)
    inv_R2 = inv_R * inv_R
    inv_R3 = inv_R2 * inv_R
    # f with its wall-normal component negated: s_b f_b
    fs = type(f)(-f[0], f[1], f[2])
    Rfs = wp.dot(R, fs)
    Rn = R[0]
    en = type(f)(one, type(h)(0.0), type(h)(0.0))
    # the image Stokeslet -(I/R + R R^T/R^3) f, with the 1/|R| already at hand: fp64 square roots
    # and divisions are what this kernel spends its time on
    image = -(f * inv_R + R * (wp.dot(R, f) * inv_R3))
    doublet = (fs - R * (three * Rfs * inv_R2)) * (two * h * h * inv_R3)
    source = (fs * Rn - en * Rfs + R * fs[0] - R * (three * Rfs * Rn * inv_R2)) * (two * h * inv_R3)
    return image + doublet - source


@wp.func
def _store_velocity(out: wp.array(dtype=Any), i: int, s: int, nsplit: int, pair_sum: Any, self_term: Any):
    """Thread (i, s): its share of the pair sum, plus the self term once (s = 0); nsplit = 1 writes
    out[i] directly, otherwise the nsplit partial sums meet by atomic adds (out zeroed first)."""
    acc = pair_sum
    if s == 0:
        acc = acc + self_term
    if nsplit == 1:
        out[i] = acc
    else:
        wp.atomic_add(out, i, acc)


def bulk_accumulate(name: str, bulk):
    """The pair rule of an unbounded mobility: ``acc`` plus source j's bulk term
    ``bulk(r_i - r_j, a, f_j)`` (8 pi eta M_ij f_j at target i), skipped for j = i (``other`` = 0:
    the kernel adds the self term); no wall code. The signature every mobility's accumulate shares
    (:func:`pair_kernel`); called ``<name>_accumulate`` (its kernel ``<name>_accumulate_kernel``)."""

    @wp.func(name=f"{name}_accumulate")
    def accumulate(acc: Any, xi: Any, xj: Any, fj: Any, other: int, a: Any, wall_pos: wp.array(dtype=Any),
                   wall_side: wp.array(dtype=Any)):
        out = acc
        if other != 0:
            out = acc + bulk(xi - xj, a, fj)
        return out

    return accumulate


def wall_accumulate(name: str, bulk, correction):
    """The pair rule of a wall-bounded mobility: ``acc`` plus source j's bulk term
    ``bulk(r_i - r_j, a, f_j)`` (not for j = i: the kernel adds the self term) and, for every j (the
    self pair included: its image is elsewhere), each wall's correction
    ``correction(R, h, a, 1/a, f_local)`` in that wall's local frame: x components scaled by the
    wall's side sig (P = diag(sig, 1, 1)), R = r_i - image of r_j (R[0] = xl_i + h > 0), h the
    source's height. Superposing the walls this way is how Blake, the printed tensor and wall RPY
    treat two walls; the result has :func:`pair_kernel`'s accumulate signature and is called
    ``<name>_accumulate`` (its kernel ``<name>_accumulate_kernel``)."""
    unbounded = bulk_accumulate(f"{name}_bulk", bulk)

    @wp.func(name=f"{name}_accumulate")
    def accumulate(acc: Any, xi: Any, xj: Any, fj: Any, other: int, a: Any, wall_pos: wp.array(dtype=Any),
                   wall_side: wp.array(dtype=Any)):
        out = unbounded(acc, xi, xj, fj, other, a, wall_pos, wall_side)
        inv_a = type(a)(1.0) / a  # once per pair, not per wall (a correction that ignores it drops it)
        for w in range(wall_pos.shape[0]):
            sig = wall_side[w]
            xw = wall_pos[w]
            h = sig * (xj[0] - xw)
            R = type(xi)(sig * (xi[0] - xw) + h, xi[1] - xj[1], xi[2] - xj[2])
            fl = type(fj)(sig * fj[0], fj[1], fj[2])
            ul = correction(R, h, a, inv_a, fl)
            out = out + type(ul)(sig * ul[0], ul[1], ul[2])
        return out

    return accumulate


@functools.lru_cache(maxsize=None)
def float32_bulk(bulk):
    """``bulk(r, a, f)`` (a bulk pair rule, as :func:`bulk_accumulate` and :func:`wall_accumulate`
    take it: 8 pi eta M(r) f, vec3) evaluated in float32: r (formed from the absolute positions in
    the caller's precision), a and f are cast to float32 and the result back to the type of r.
    Called ``<bulk>_f32``; one per rule (cached), however many mobilities share it."""

    @wp.func(name=f"{bulk.key.strip('_')}_f32")
    def rule(r: Any, a: Any, f: Any):
        return type(r)(bulk(wp.vec3f(r), wp.float32(a), wp.vec3f(f)))

    return rule


@functools.lru_cache(maxsize=None)
def float32_wall(correction):
    """``correction(R, h, a, inv_a, f)`` (a wall rule of :func:`wall_accumulate`: 8 pi eta times a
    wall's correction applied to the local force, vec3) evaluated in float32: the image separation
    R and source height h (formed by :func:`wall_accumulate` from the absolute positions in the
    caller's precision), a, 1/a and the local force are cast to float32 and the result back to the
    type of R. Called ``<correction>_f32``; one per rule (cached)."""

    @wp.func(name=f"{correction.key.strip('_')}_f32")
    def rule(R: Any, h: Any, a: Any, inv_a: Any, f: Any):
        return type(R)(correction(wp.vec3f(R), wp.float32(h), wp.float32(a), wp.float32(inv_a), wp.vec3f(f)))

    return rule


@wp.func
def _oseen_pair(r: Any, a: Any, f: Any):
    """8 pi eta M_Oseen(r) f (the bead radius plays no part)."""
    return _stokeslet_apply(r, f)


@wp.func
def _blake_wall(R: Any, h: Any, a: Any, inv_a: Any, f: Any):
    """:func:`_blake_correction_apply` in :func:`wall_accumulate`'s signature (point forces: no radius)."""
    return _blake_correction_apply(R, h, f)


def pair_kernel(accumulate):
    """The matrix-free mobility kernel of one pair rule: thread (b, i, s) sums, for target bead i of
    member b (beads ``b n ... b n + n - 1`` of the flat arrays), the sources j = s, s + nsplit, ...
    of that member through ``accumulate(acc, x_i, x_j, f_j, j != i, a, wall_pos, wall_side)``,
    then adds the self term ``mu_self f_i`` once. Members whose ``active`` flag is 0 are skipped.
    One member (b = 0) is the plain N-bead product; a batch of independent particles is B members."""

    # named after the pair rule, so that a profile (and the effects test) can tell the mobilities apart
    @wp.kernel(name=f"{accumulate.key.strip('_')}_kernel", module="unique")
    def kernel(x: wp.array(dtype=Any), f: wp.array(dtype=Any), n: int, active: wp.array(dtype=wp.int32),
               wall_pos: wp.array(dtype=Any), wall_side: wp.array(dtype=Any), a: Any, mu_self: Any, c_pair: Any,
               nsplit: int, out: wp.array(dtype=Any)):
        b, i, s = wp.tid()
        if active[b] == 0:
            return
        o = b * n
        xi = x[o + i]
        acc = f[o + i] * type(c_pair)(0.0)
        for j in range(s, n, nsplit):
            acc = accumulate(acc, xi, x[o + j], f[o + j], wp.where(j != i, 1, 0), a, wall_pos, wall_side)
        _store_velocity(out, o + i, s, nsplit, acc * c_pair, f[o + i] * mu_self)

    return kernel


@wp.func
def _rpy_apply(r: Any, a: Any, f: Any):
    """8 pi eta M_RPY(r) f for a pair at separation r = r_i - r_j (any |r| >= 0; |r| < 2a overlapping,
    |r| = 0 gives the self term 4/(3a) f); a the bead radius."""
    one = type(a)(1.0)
    rn = wp.length(r)
    out = f * type(a)(0.0)
    if rn >= type(a)(2.0) * a:
        inv_r = one / rn
        s = a * a * inv_r * inv_r
        out = (f * (one + (type(a)(2.0) / type(a)(3.0)) * s) + r * (wp.dot(r, f) * inv_r * inv_r * (one - type(a)(2.0) * s))) * inv_r
    else:
        inv_a = one / a
        c = (type(a)(4.0) / type(a)(3.0)) * inv_a
        out = f * (c * (one - (type(a)(9.0) / type(a)(32.0)) * rn * inv_a))
        if rn > type(a)(0.0):
            out = out + r * (wp.dot(r, f) * c * (type(a)(3.0) / type(a)(32.0)) * inv_a / rn)
    return out


@wp.func
def _rpy_wall_correction_apply(R: Any, h: Any, a: Any, inv_a: Any, f: Any):
    """8 pi eta (M_SwanBrady - M_RPY) f in the local wall frame (wall-normal component 0).

    R = r_i - image of r_j (R[0] = xl_i + h > 0), h = height of the source bead, a the radius and
    inv_a = 1/a (computed once per pair, outside the wall loop), f the local force. The closed form
    of the module docstring (coefficients A..E), lengths in units of a.
    """
    one = type(h)(1.0)
    two = type(h)(2.0)
    three = type(h)(3.0)
    inv_len = one / wp.length(R)
    iq = a * inv_len
    iq3 = iq * iq * iq
    iq5 = iq3 * iq * iq
    e = R * inv_len
    en = e[0]
    en2 = en * en
    t = h / R[0]
    # a product with 1/3 rather than a division by 3: fp64 divisions are not folded by the compiler
    third = one / three
    ca = -(three * (one + two * t * (one - t) * en2) * iq + two * (one - three * en2) * iq3
           - two * (one - type(h)(5.0) * en2) * iq5) * third
    cb = -(three * (one - type(h)(6.0) * t * (one - t) * en2) * iq - type(h)(6.0) * (one - type(h)(5.0) * en2) * iq3
           + type(h)(10.0) * (one - type(h)(7.0) * en2) * iq5) * third
    cc = (type(h)(2.0) / type(h)(3.0)) * en * (three * t * (one - type(h)(6.0) * (one - t) * en2) * iq
                                     - type(h)(6.0) * (one - type(h)(5.0) * en2) * iq3
                                     + type(h)(10.0) * (two - type(h)(7.0) * en2) * iq5)
    cd = (type(h)(2.0) / type(h)(3.0)) * en * (three * t * iq - type(h)(10.0) * iq5)
    ce = -(type(h)(4.0) / type(h)(3.0)) * (three * t * t * en2 * iq + three * en2 * iq3 + (two - type(h)(15.0) * en2) * iq5)
    ef = wp.dot(e, f)
    nvec = type(f)(one, type(h)(0.0), type(h)(0.0))
    return (f * ca + e * (cb * ef + cc * f[0]) + nvec * (cd * ef + ce * f[0])) * inv_a


def pair_kernels(name: str, bulk, correction=None) -> dict:
    """The pair kernels of one mobility by ``pair_precision`` (:data:`PAIR_PRECISIONS`), from its bulk
    rule ``bulk(r, a, f)`` and, for a wall-bounded one, its wall rule ``correction(R, h, a, inv_a,
    f)``: "float64" the rules in the arrays' precision (kernel ``<name>_accumulate_kernel``),
    "float32" the same rules through :func:`float32_bulk` / :func:`float32_wall`
    (``<name>_f32pair_accumulate_kernel``)."""
    if correction is None:
        return {"float64": pair_kernel(bulk_accumulate(name, bulk)),
                "float32": pair_kernel(bulk_accumulate(f"{name}_f32pair", float32_bulk(bulk)))}
    return {"float64": pair_kernel(wall_accumulate(name, bulk, correction)),
            "float32": pair_kernel(wall_accumulate(f"{name}_f32pair", float32_bulk(bulk), float32_wall(correction)))}


#: the pair kernels of each mobility by ``pair_precision``
_OSEEN_KERNELS = pair_kernels("oseen", _oseen_pair)
_BLAKE_KERNELS = pair_kernels("blake", _oseen_pair, _blake_wall)
_RPY_KERNELS = pair_kernels("rpy", _rpy_apply)
_RPY_WALL_KERNELS = pair_kernels("rpy_wall", _rpy_apply, _rpy_wall_correction_apply)
_OSEEN_KERNEL, _BLAKE_KERNEL, _RPY_KERNEL, _RPY_WALL_KERNEL = (
    k["float64"] for k in (_OSEEN_KERNELS, _BLAKE_KERNELS, _RPY_KERNELS, _RPY_WALL_KERNELS))


_VEC_SCALAR = {wp.vec3d: wp.float64, wp.vec3f: wp.float32}


def _scalar_type(arr: wp.array):
    return _VEC_SCALAR[arr.dtype]


def _check_arrays(positions: wp.array, forces: wp.array, out: wp.array):
    for name, arr in (("positions", positions), ("forces", forces), ("out", out)):
        if not isinstance(arr, wp.array):
            raise ValueError(f"{name} must be a wp.array of vec3, got {type(arr).__name__}")
        if arr.dtype not in _VEC_SCALAR or arr.ndim != 1:
            raise ValueError(
                f"{name} must be a 1-d wp.array of wp.vec3d or wp.vec3f, got dtype {arr.dtype} ndim {arr.ndim}"
            )
    if forces.shape != positions.shape or out.shape != positions.shape:
        raise ValueError(
            f"positions, forces and out must have the same shape, got {positions.shape}, "
            f"{forces.shape}, {out.shape}"
        )
    if not (forces.dtype == positions.dtype == out.dtype):
        raise ValueError(
            f"positions, forces and out must share a dtype, got {positions.dtype}, {forces.dtype}, {out.dtype}"
        )
    if forces.device != positions.device or out.device != positions.device:
        raise ValueError(
            f"positions, forces and out must be on one device, got {positions.device}, "
            f"{forces.device}, {out.device}"
        )


#: threads the CUDA pair kernels aim for (target beads x members x source split): the pair sum is
#: float64 arithmetic with few loads and wants many warps in flight (the split against the batch
#: size is measured in docs/performance.md)
CUDA_PAIR_THREADS = 1 << 19


# --------------------------------------------------------------------------------------------
# Mobility objects
# --------------------------------------------------------------------------------------------
class Mobility(ABC):
    """Common interface of the bead mobilities (inert parameter holder, no device state).

    Attributes:
        a: bead (hydrodynamic) radius, bead-model length units, float > 0.
        eta: dynamic viscosity, bead-model units, float > 0.
        walls: tuple of :class:`Wall` (empty for the unbounded Oseen mobility).
        pair_precision: the arithmetic of each pair's tensor in :meth:`velocities`, one of
            :data:`PAIR_PRECISIONS` (module docstring, "Pair precision"); :meth:`dense` is float64.
    """

    walls: tuple = ()
    #: registry name (the scene's ``solver.mobility``), see :data:`MOBILITIES`
    name: str = ""
    #: whether the mobility is built with walls (Blake, RPYWall) or without (Oseen, RPY)
    needs_walls: bool = False
    #: the registry name of the wall-bounded form of an unbounded mobility (Oseen: "blake"), or None
    wall_form: str | None = None
    #: whether the matrix stays positive definite for overlapping beads (2 a > their spacing: RPY)
    overlap_safe: bool = False

    def __init__(self, a: float, eta: float = 1.0, split: int | None = None, pair_precision: str = "float64"):
        self.a = positive("a", a)
        self.eta = positive("eta", eta)
        if split is not None and (isinstance(split, bool) or not isinstance(split, int) or split < 1):
            raise ValueError(f"split must be None or an integer >= 1, got {split!r}")
        self.split = split
        if not isinstance(pair_precision, str) or pair_precision not in PAIR_PRECISIONS:
            raise ValueError(f"pair_precision must be one of {PAIR_PRECISIONS}, got {pair_precision!r}")
        self.pair_precision = pair_precision

    def _precision_repr(self) -> str:
        """``", pair_precision='float32'"`` for float32 pairs, nothing for the default (its repr unchanged)."""
        return "" if self.pair_precision == "float64" else f", pair_precision={self.pair_precision!r}"

    def source_split(self, n: int, device, members: int = 1) -> int:
        """Number of threads sharing one target bead's sum over sources (``split`` if given).

        Default: 1 on the CPU (Warp runs CPU kernels serially); on CUDA enough to give about
        :data:`CUDA_PAIR_THREADS` threads over the ``members`` particles of ``n`` beads (at most 64,
        at most n), so that a few hundred beads still fill the GPU. With more than one, partial sums
        are combined by atomic adds (summation order not fixed).
        """
        if self.split is not None:
            return max(1, min(int(self.split), n))
        if not wp.get_device(device).is_cuda:
            return 1
        return max(1, min(64, n, -(-CUDA_PAIR_THREADS // (n * max(1, int(members))))))

    def no_walls(self, dtype, device) -> tuple:
        """Empty wall arrays of ``dtype`` on ``device`` (what an unbounded pair kernel is passed)."""
        key = ("none", dtype, str(device))
        cache = self.__dict__.setdefault("_empty_walls", {})
        if key not in cache:
            cache[key] = (wp.zeros(0, dtype=dtype, device=device), wp.zeros(0, dtype=dtype, device=device))
        return cache[key]

    @property
    def self_mobility(self) -> float:
        """Bulk self-mobility ``1/(6 pi eta a)`` (velocity per force)."""
        return 1.0 / (6.0 * math.pi * self.eta * self.a)

    @abstractmethod
    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Bead velocities from bead forces, ``out_i = sum_j M_ij F_j`` (overwrites ``out``).

        Args:
            positions: ``(N,)`` wp.array of ``wp.vec3d`` (or ``wp.vec3f``), paper frame.
            forces: ``(N,)`` array, same dtype and device, force on each bead.
            out: ``(N,)`` array, same dtype and device; overwritten with the velocities.
            members: the arrays hold this many independent particles of ``N / members`` beads each
                (member-major); beads of different members do not interact (a batch).
            active: ``(members,)`` wp.int32 flags; a member flagged 0 is skipped (``out`` untouched).

        Runs on ``positions.device``; no host synchronisation. Beads must lie in the fluid
        (checked by :meth:`check_positions` on the host, not inside this call).
        """

    @abstractmethod
    def dense(self, positions: np.ndarray) -> np.ndarray:
        """The full mobility matrix, ``(3N, 3N)`` float64, row ``3 i + a``, column ``3 j + b``.

        Pure numpy reference, written from the index formulas independently of the kernels.
        ``positions`` is an ``(N, 3)`` array (paper frame).
        """

    def check_positions(self, positions: np.ndarray, min_height: float | None = None) -> None:
        """Raise ValueError if positions are non-finite or a bead is not in the fluid (host-side).

        A bead must be more than ``min_height`` (default the bead radius ``a``) from every wall:
        a bead overlapping a wall is unphysical, and below ``h = 9a/8`` the point-particle
        normal self-mobility ``(1 - 9a/(8h))/(6 pi eta a)`` turns negative. ``positions`` ``(N, 3)``.
        """
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions contain non-finite values")
        hmin = self.a if min_height is None else float(min_height)
        for w in self.walls:
            h = w.heights(p[:, 0])
            if np.any(h <= hmin):
                k = int(np.argmin(h))
                where = "is not in the fluid of" if h[k] <= 0.0 else f"overlaps (h = {h[k]:.4g} <= {hmin:.4g})"
                raise ValueError(
                    f"bead {k} at x = {float(p[k, 0])!r} {where} the wall at x = {w.position} "
                    f"(fluid_side {w.fluid_side})"
                )

    def _coefficients(self, dtype):
        """Self mobility and 1/(8 pi eta) as scalars of ``dtype``."""
        return dtype(self.self_mobility), dtype(1.0 / (8.0 * math.pi * self.eta))

    def field(self, targets: np.ndarray, sources: np.ndarray) -> np.ndarray:
        """Flow of point forces: ``(T, 3, S, 3)`` float64 tensor ``K[t, a, s, b]``, the velocity
        component ``a`` at target point ``t`` per unit force component ``b`` at source ``s``.

        No self term: every target must differ from every source. Targets may lie anywhere in the
        fluid or on a wall plane; sources (point forces) must be strictly inside the fluid. Numpy reference.
        ``targets`` ``(T, 3)``, ``sources`` ``(S, 3)``, paper frame.
        """
        t = _as_positions(targets)
        src = _as_positions(sources)
        self.check_positions(src, min_height=0.0)
        K = self._pairs(t, src)
        for w in self.walls:
            K += self.wall_correction(t, src, w)
        return K

    def _pairs(self, t: np.ndarray, src: np.ndarray) -> np.ndarray:
        """``(T, 3, S, 3)`` unbounded pair blocks between targets and sources (Oseen here)."""
        return self._oseen_pairs(t, src)

    def _oseen_pairs(self, t: np.ndarray, src: np.ndarray) -> np.ndarray:
        """``(T, 3, S, 3)`` Oseen blocks ``(delta_ab + r_a r_b / r^2) / (8 pi eta r)``, r = t - s."""
        r = t[:, None, :] - src[None, :, :]  # (T, S, 3)
        rn = np.linalg.norm(r, axis=-1)
        if np.any(rn == 0.0):
            i, j = np.argwhere(rn == 0.0)[0]
            raise ValueError(f"target {i} coincides with source {j} at {t[i].tolist()}")
        rr = r[..., :, None] * r[..., None, :] / rn[..., None, None] ** 2
        K = (np.eye(3) + rr) / (8.0 * math.pi * self.eta * rn[..., None, None])  # (T, S, 3, 3)
        return np.transpose(K, (0, 2, 1, 3))

    def _dense_unbounded(self, p: np.ndarray) -> np.ndarray:
        """Oseen blocks off the diagonal, the self term on it; ``(N, 3, N, 3)``."""
        n = p.shape[0]
        r = p[:, None, :] - p[None, :, :]
        off = ~np.eye(n, dtype=bool)
        rn = np.linalg.norm(r, axis=-1)
        if np.any(rn[off] == 0.0):
            raise ValueError("two beads coincide; the Oseen tensor is singular there")
        rn_safe = np.where(off, rn, 1.0)
        rr = r[..., :, None] * r[..., None, :] / rn_safe[..., None, None] ** 2
        K = (np.eye(3) + rr) / (8.0 * math.pi * self.eta * rn_safe[..., None, None])
        K[~off] = np.eye(3) * self.self_mobility
        return np.transpose(K, (0, 2, 1, 3))


class Oseen(Mobility):
    """Unbounded mobility: self term ``delta/(6 pi eta a)``, Oseen tensor between beads.

    ``M_ij = 1/(8 pi eta r) (I + r r^T / r^2)``, ``r = r_i - r_j``. See the module docstring.

    Args:
        a: bead radius (> 0).
        eta: viscosity (> 0), default 1.
        split: threads per target bead sharing the source sum (None: automatic, see
            :meth:`Mobility.source_split`).
        pair_precision: "float64" (default) or "float32": each pair's tensor arithmetic in
            :meth:`velocities` (module docstring, "Pair precision").
    """

    name = "oseen"
    wall_form = "blake"

    def __repr__(self):
        return f"Oseen(a={self.a}, eta={self.eta}{self._precision_repr()})"

    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Overwrite ``out`` with the Oseen velocities; see :meth:`Mobility.velocities`."""
        eval_oseen_velocities(self, positions, forces, out, members, active)

    def dense(self, positions: np.ndarray) -> np.ndarray:
        """Full ``(3N, 3N)`` float64 Oseen matrix; see :meth:`Mobility.dense`."""
        p = _as_positions(positions)
        n = p.shape[0]
        return self._dense_unbounded(p).reshape(3 * n, 3 * n)


class _WallMobility(Mobility):
    """Common part of the wall-bounded mobilities (:class:`Blake`, :class:`RPYWall`): the walls,
    their device arrays, and the dense matrix ``M_unbounded + sum_w wall_correction(w)``.
    Subclasses give ``_dense_unbounded``, ``wall_correction`` and the kernel launch."""

    needs_walls = True

    def __init__(self, a: float, eta: float = 1.0, walls: Wall | Sequence[Wall] = (), split: int | None = None,
                 pair_precision: str = "float64"):
        super().__init__(a, eta, split, pair_precision)
        cls = type(self).__name__
        if isinstance(walls, Wall):
            walls = (walls,)
        walls = tuple(walls)
        if len(walls) == 0:
            raise ValueError(f"{cls}: walls must contain at least one Wall (use the unbounded mobility for no walls), got ()")
        for w in walls:
            if not isinstance(w, Wall):
                raise ValueError(f"{cls}: walls must be Wall objects, got {w!r}")
        self.walls = walls
        self._wall_arrays = {}

    @classmethod
    def one_wall(cls, a: float, eta: float = 1.0, d: float = 60.0, side: str = "lower"):
        """One wall: ``side="lower"`` puts it at ``x = -d`` (fluid above), ``"upper"`` at ``x = +d``."""
        if side == "lower":
            return cls(a, eta, lower_wall(d))
        if side == "upper":
            return cls(a, eta, upper_wall(d))
        raise ValueError(f"{cls.__name__}.one_wall: side must be 'lower' or 'upper', got {side!r}")

    @classmethod
    def channel(cls, a: float, eta: float = 1.0, d: float = 60.0):
        """Two walls at ``x = -d`` and ``x = +d`` (superposition of the two single-wall corrections)."""
        return cls(a, eta, channel_walls(d))

    def __repr__(self):
        return f"{type(self).__name__}(a={self.a}, eta={self.eta}, walls={list(self.walls)}{self._precision_repr()})"

    def wall_arrays(self, dtype, device):
        """Wall positions and fluid sides as ``(n_walls,)`` Warp arrays of ``dtype`` on ``device``
        (cached per dtype and device)."""
        key = (dtype, str(device))
        if key not in self._wall_arrays:
            pos = wp.array([w.position for w in self.walls], dtype=dtype, device=device)
            side = wp.array([float(w.fluid_side) for w in self.walls], dtype=dtype, device=device)
            self._wall_arrays[key] = (pos, side)
        return self._wall_arrays[key]

    def dense(self, positions: np.ndarray) -> np.ndarray:
        """Full ``(3N, 3N)`` float64 matrix ``M_unbounded + sum_w (M_wall,w - M_unbounded)``.

        Raises ValueError if a bead is within ``a`` of a wall (see :meth:`check_positions`).
        """
        p = _as_positions(positions)
        self.check_positions(p)
        n = p.shape[0]
        M = self._dense_unbounded(p)
        for w in self.walls:
            M += self.wall_correction(p, p, w)
        return M.reshape(3 * n, 3 * n)

    @abstractmethod
    def wall_correction(self, targets: np.ndarray, sources: np.ndarray, wall: Wall) -> np.ndarray:
        """``M_wall,w - M_unbounded`` of one wall, ``(T, 3, S, 3)`` float64 (numpy reference)."""


class Blake(_WallMobility):
    """Mobility near no-slip plane walls normal to x: Oseen plus the Blake (1971) image system
    of each wall, superposed for several walls (an approximation for a channel; Jones 2004).

    The formulas, the mapping of each wall to its local frame and the printed errata are in the
    module docstring.

    Args:
        a: bead radius (> 0).
        eta: viscosity (> 0).
        walls: one :class:`Wall` or a non-empty sequence of them. The constructors
            :meth:`one_wall` (default: the wall at ``x = -d``) and :meth:`channel` (walls at
            ``x = -d`` and ``x = +d``) build the paper's cases.
        split, pair_precision: as for :class:`Oseen`.
    """

    name = "blake"
    #: the index of the doublets' sign factor and of the source doublet's R_n: 0, the wall normal
    #: (:class:`bead_model.mobility_printed.BlakePrinted` puts the paper's printed y here)
    doublet_index = 0

    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Overwrite ``out`` with the wall-bounded velocities; see :meth:`Mobility.velocities`."""
        eval_blake_velocities(self, positions, forces, out, members, active)

    def wall_correction(self, targets: np.ndarray, sources: np.ndarray, wall: Wall) -> np.ndarray:
        """``M_Blake,w - M_Oseen`` of one wall as a ``(T, 3, S, 3)`` float64 array (numpy reference),
        targets ``(T, 3)``, sources ``(S, 3)`` (a target may equal a source: the image is elsewhere).

        Built component by component from
        ``8 pi eta dM_ab = -G_ab(R) + 2h^2 s_b (d_ab/R^3 - 3R_aR_b/R^5)
        - 2h s_b (d_ab R_n - d_an R_b + d_bn R_a - 3R_aR_bR_n/R^2)/R^3`` in the local frame,
        then ``P dM P`` with ``P = diag(fluid_side, 1, 1)``.
        """
        tl = _as_positions(targets).copy()
        xl = _as_positions(sources).copy()
        sig = float(wall.fluid_side)
        P = np.diag([sig, 1.0, 1.0])
        # local coordinates, wall at xl = 0, fluid at xl > 0
        tl[:, 0] = sig * (tl[:, 0] - wall.position)
        xl[:, 0] = sig * (xl[:, 0] - wall.position)
        d = np.eye(3)
        nrm = self.doublet_index  # the wall-normal index (BlakePrinted's diagnostic: the printed y)
        s = np.array([1.0 - 2.0 * d[b, nrm] for b in range(3)])
        c = 1.0 / (8.0 * math.pi * self.eta)
        out = np.zeros((tl.shape[0], 3, xl.shape[0], 3))
        for j in range(xl.shape[0]):
            h = xl[j, 0]
            image = xl[j].copy()
            image[0] = -h
            for i in range(tl.shape[0]):
                R = tl[i] - image
                Rm = np.linalg.norm(R)
                blk = np.zeros((3, 3))
                for a_ in range(3):
                    for b in range(3):
                        G = d[a_, b] / Rm + R[a_] * R[b] / Rm**3
                        D = 2.0 * h * h * s[b] * (d[a_, b] / Rm**3 - 3.0 * R[a_] * R[b] / Rm**5)
                        SD = 2.0 * h * s[b] * (
                            d[a_, b] * R[nrm] - d[a_, nrm] * R[b] + d[b, nrm] * R[a_]
                            - 3.0 * R[a_] * R[b] * R[nrm] / Rm**2
                        ) / Rm**3
                        blk[a_, b] = -G + D - SD
                out[i, :, j, :] = c * (P @ blk @ P)
        return out


class _RPYPairs:
    """The unbounded Rotne-Prager-Yamakawa pair blocks (numpy reference), shared by :class:`RPY` and
    :class:`RPYWall`. Needs ``self.a``, ``self.eta``."""

    overlap_safe = True  # the Gram matrix of the surface-averaged Stokeslets (module docstring)

    def _pairs(self, t: np.ndarray, src: np.ndarray) -> np.ndarray:
        """``(T, 3, S, 3)`` RPY blocks between targets ``t`` (T, 3) and sources ``src`` (S, 3), r = t - s:
        ``(1 + 2a^2/3r^2) I + (1 - 2a^2/r^2) rhat rhat`` over ``8 pi eta r`` for ``r >= 2a``,
        ``[(1 - 9r/32a) I + (3r/32a) rhat rhat] / (6 pi eta a)`` below (``I/(6 pi eta a)`` at r = 0)."""
        a = self.a
        r = t[:, None, :] - src[None, :, :]  # (T, S, 3)
        rn = np.linalg.norm(r, axis=-1)
        far = rn >= 2.0 * a
        rs = np.where(rn > 0.0, rn, 1.0)
        rr = r[..., :, None] * r[..., None, :] / rs[..., None, None] ** 2  # rhat rhat (0 at r = 0)
        eye = np.eye(3)
        c_far = 1.0 / (8.0 * math.pi * self.eta * rs)
        K_far = c_far[..., None, None] * ((1.0 + 2.0 * a * a / (3.0 * rs * rs))[..., None, None] * eye
                                          + (1.0 - 2.0 * a * a / (rs * rs))[..., None, None] * rr)
        mu0 = 1.0 / (6.0 * math.pi * self.eta * a)
        K_near = mu0 * ((1.0 - 9.0 * rn / (32.0 * a))[..., None, None] * eye
                        + (3.0 * rn / (32.0 * a))[..., None, None] * rr)
        K = np.where(far[..., None, None], K_far, K_near)
        return np.transpose(K, (0, 2, 1, 3))

    def _dense_unbounded(self, p: np.ndarray) -> np.ndarray:
        """``(N, 3, N, 3)``: the RPY pair blocks, whose value at r = 0 is the self term."""
        return self._pairs(p, p)


class RPY(_RPYPairs, Mobility):
    """Unbounded Rotne-Prager-Yamakawa mobility of beads of radius ``a`` (overlaps regularised):
    positive definite for any configuration. Formulas in the module docstring.

    Args:
        a: bead radius (> 0), float [length].
        eta: viscosity (> 0), float.
        split, pair_precision: as for :class:`Oseen`.
    """

    name = "rpy"
    wall_form = "rpy_wall"

    def __repr__(self):
        return f"RPY(a={self.a}, eta={self.eta}{self._precision_repr()})"

    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Overwrite ``out`` with the RPY velocities; see :meth:`Mobility.velocities`."""
        eval_rpy_velocities(self, positions, forces, out, members, active)

    def dense(self, positions: np.ndarray) -> np.ndarray:
        """Full ``(3N, 3N)`` float64 RPY matrix; see :meth:`Mobility.dense`."""
        p = _as_positions(positions)
        n = p.shape[0]
        return self._dense_unbounded(p).reshape(3 * n, 3 * n)


class RPYWall(_RPYPairs, _WallMobility):
    """Rotne-Prager-Yamakawa mobility near no-slip plane walls normal to x (Swan & Brady 2007):
    RPY between the beads plus each wall's Faxen-corrected Blake image system, superposed for
    several walls as in :class:`Blake`. Formulas in the module docstring.

    Args:
        a: bead radius (> 0), float [length]; beads must stay more than ``a`` from every wall.
        eta: viscosity (> 0), float.
        walls: one :class:`Wall` or a non-empty sequence (:meth:`one_wall`, :meth:`channel`).
        split, pair_precision: as for :class:`Oseen`.
    """

    name = "rpy_wall"

    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Overwrite ``out`` with the wall-bounded RPY velocities; see :meth:`Mobility.velocities`."""
        eval_rpy_wall_velocities(self, positions, forces, out, members, active)

    def wall_correction(self, targets: np.ndarray, sources: np.ndarray, wall: Wall) -> np.ndarray:
        """``M_SB,w - M_RPY`` of one wall, ``(T, 3, S, 3)`` float64 (numpy reference), targets (T, 3),
        sources (S, 3), paper frame.

        Pairs: ``(A I + B e e^T + C e n^T + D n e^T + E n n^T) / (8 pi eta a)`` in the local frame
        (module docstring), then ``P . P`` with ``P = diag(fluid_side, 1, 1)``. A target equal to a
        source gets the self term instead, written from its series: ``-(9/16 xi - 1/8 xi^3 +
        1/16 xi^5)`` parallel and ``-(9/8 xi - 1/2 xi^3 + 1/8 xi^5)`` normal, times ``1/(6 pi eta a)``,
        ``xi = a/h`` (the pair formula reaches the same values at R = 2h n; the kernels use it).
        """
        a = self.a
        tl = _as_positions(targets).copy()
        xl = _as_positions(sources).copy()
        same = np.all(tl[:, None, :] == xl[None, :, :], axis=-1)  # (T, S)
        sig = float(wall.fluid_side)
        tl[:, 0] = sig * (tl[:, 0] - wall.position)
        xl[:, 0] = sig * (xl[:, 0] - wall.position)
        h = xl[:, 0]  # source heights (S,)
        img = xl * np.array([-1.0, 1.0, 1.0])
        R = (tl[:, None, :] - img[None, :, :]) / a  # (T, S, 3), units of a
        q = np.linalg.norm(R, axis=-1)
        e = R / q[..., None]
        en = e[..., 0]
        en2 = en * en
        t = h[None, :] / (a * R[..., 0])
        A = -(3 * (1 + 2 * t * (1 - t) * en2) / q + 2 * (1 - 3 * en2) / q**3 - 2 * (1 - 5 * en2) / q**5) / 3
        B = -(3 * (1 - 6 * t * (1 - t) * en2) / q - 6 * (1 - 5 * en2) / q**3 + 10 * (1 - 7 * en2) / q**5) / 3
        C = 2 / 3 * en * (3 * t * (1 - 6 * (1 - t) * en2) / q - 6 * (1 - 5 * en2) / q**3 + 10 * (2 - 7 * en2) / q**5)
        D = 2 / 3 * en * (3 * t / q - 10 / q**5)
        E = -4 / 3 * (3 * t * t * en2 / q + 3 * en2 / q**3 + (2 - 15 * en2) / q**5)
        n = np.array([1.0, 0.0, 0.0])
        blk = (A[..., None, None] * np.eye(3)
               + B[..., None, None] * np.einsum("tsa,tsb->tsab", e, e)
               + C[..., None, None] * np.einsum("tsa,b->tsab", e, n)
               + D[..., None, None] * np.einsum("a,tsb->tsab", n, e)
               + E[..., None, None] * np.outer(n, n))
        blk = blk / (8.0 * math.pi * self.eta * a)
        if np.any(same):
            mu0 = self.self_mobility
            for i, j in np.argwhere(same):
                xi = a / h[j]
                par = -mu0 * (9 / 16 * xi - 1 / 8 * xi**3 + 1 / 16 * xi**5)
                nor = -mu0 * (9 / 8 * xi - 1 / 2 * xi**3 + 1 / 8 * xi**5)
                blk[i, j] = np.diag([nor, par, par])
        P = np.diag([sig, 1.0, 1.0])
        blk = P @ blk @ P
        return np.transpose(blk, (0, 2, 1, 3))


#: the registry of bead mobilities: the scene's ``solver.mobility`` name -> class
MOBILITIES: dict[str, type] = {cls.name: cls for cls in (Oseen, Blake, RPY, RPYWall)}


def make_mobility(name: str, a: float, eta: float = 1.0, walls: Sequence[Wall] = (),
                  pair_precision: str = "float64") -> Mobility:
    """The mobility registered as ``name`` (:data:`MOBILITIES`) for bead radius ``a`` and viscosity
    ``eta``; ``walls`` must be non-empty for a wall-bounded one and empty for an unbounded one;
    ``pair_precision`` one of :data:`PAIR_PRECISIONS` (the arithmetic of each pair in
    :meth:`Mobility.velocities`; ValueError naming it otherwise)."""
    if name not in MOBILITIES:
        raise ValueError(f"unknown mobility {name!r}; known: {sorted(MOBILITIES)}")
    cls = MOBILITIES[name]
    walls = tuple(walls)
    if cls.needs_walls:
        return cls(a, eta, walls, pair_precision=pair_precision)
    if walls:
        raise ValueError(f"mobility {name!r} is unbounded; it takes no walls, got {list(walls)}")
    return cls(a, eta, pair_precision=pair_precision)


def _as_positions(positions) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {p.shape}")
    return p


# --------------------------------------------------------------------------------------------
# Launchers
# --------------------------------------------------------------------------------------------
_ONE_MEMBER: dict = {}


def _all_active(members: int, device) -> wp.array:
    """A cached ``(members,)`` int32 array of ones on ``device`` (every member active)."""
    key = (int(members), str(device))
    arr = _ONE_MEMBER.get(key)
    if arr is None:
        arr = _ONE_MEMBER[key] = wp.ones(int(members), dtype=wp.int32, device=device)
    return arr


def eval_pair_velocities(mobility: Mobility, kernel, walls, positions: wp.array, forces: wp.array, out: wp.array,
                         members: int = 1, active: wp.array | None = None) -> None:
    """Launch a :func:`pair_kernel`: overwrite ``out`` with ``sum_j M_ij F_j`` for each of ``members``
    independent sets of ``N / members`` beads (flat ``(N,)`` arrays, member-major), on
    ``positions.device``; ``walls`` = (wall positions, sides) arrays or None (unbounded);
    ``active``: ``(members,)`` int32, 0 leaves that member's ``out`` untouched (default: all).
    Returns at once for N = 0."""
    _check_arrays(positions, forces, out)
    total = positions.shape[0]
    if total == 0:
        return
    members = int(members)
    if members < 1 or total % members:
        raise ValueError(f"members must be >= 1 and divide the {total} beads, got members={members!r}")
    n = total // members
    st = _scalar_type(positions)
    mu_self, c_pair = mobility._coefficients(st)
    dev = positions.device
    if walls is None:
        walls = mobility.no_walls(st, dev)
    if active is None:
        active = _all_active(members, dev)
    nsplit = mobility.source_split(n, dev, members)
    if nsplit > 1:
        out.zero_()
    wp.launch(kernel, dim=(members, n, nsplit),
              inputs=[positions, forces, n, active, walls[0], walls[1], st(mobility.a), mu_self, c_pair, nsplit],
              outputs=[out], device=dev)


def eval_oseen_velocities(mobility: Mobility, positions: wp.array, forces: wp.array, out: wp.array,
                          members: int = 1, active: wp.array | None = None) -> None:
    """The Oseen velocities (:func:`eval_pair_velocities`); touches no wall code."""
    eval_pair_velocities(mobility, _OSEEN_KERNELS[mobility.pair_precision], None, positions, forces, out, members,
                         active)


def eval_blake_velocities(mobility: Blake, positions: wp.array, forces: wp.array, out: wp.array,
                          members: int = 1, active: wp.array | None = None) -> None:
    """The wall-bounded velocities (Oseen + every wall's Blake image correction)."""
    walls = mobility.wall_arrays(_scalar_type(positions), positions.device)
    eval_pair_velocities(mobility, _BLAKE_KERNELS[mobility.pair_precision], walls, positions, forces, out, members,
                         active)


def eval_rpy_velocities(mobility: RPY, positions: wp.array, forces: wp.array, out: wp.array,
                        members: int = 1, active: wp.array | None = None) -> None:
    """The unbounded RPY velocities (:func:`eval_pair_velocities`)."""
    eval_pair_velocities(mobility, _RPY_KERNELS[mobility.pair_precision], None, positions, forces, out, members,
                         active)


def eval_rpy_wall_velocities(mobility: RPYWall, positions: wp.array, forces: wp.array, out: wp.array,
                             members: int = 1, active: wp.array | None = None) -> None:
    """RPY + every wall's Swan-Brady correction (:func:`eval_pair_velocities`)."""
    walls = mobility.wall_arrays(_scalar_type(positions), positions.device)
    eval_pair_velocities(mobility, _RPY_WALL_KERNELS[mobility.pair_precision], walls, positions, forces, out, members,
                         active)
