"""A diagnostic mobility: the Blake tensor exactly as the paper prints it, with the flow index y
where the wall-normal index belongs. NOT a physical mobility and never a default: it exists to
measure what the paper's printed formula would do (docs/validation.md, why x_eq ~ 0.85 d).

The paper (its eq. for the Blake tensor, walls normal to x) writes the sign factor
``(1 - 2 delta_{beta y})`` and the source doublet with ``r^y``:

    8 pi eta M_ab = G_ab(r) - G_ab(R)
        + 2 h^2 s_b (d_ab/R^3 - 3 R_a R_b/R^5)                                   (Stokes doublet)
        - 2 h   s_b (d_ab R_y - d_ay R_b + d_by R_a - 3 R_a R_b R_y/R^2) / R^3    (source doublet)

with ``s_b = 1 - 2 d_by`` and ``R = r_i - image(r_j)``, the image at the wall-normal mirror point
(``x_j -+ 2 h_j`` for each wall, as in :class:`bead_model.mobility.Blake`: the index is the only
change). The correct tensor (Blake 1971) has the wall-normal index x in both places; with y the
flow of a point force does not vanish on the wall (``tests/test_mobility_printed.py`` measures by
how much) and the tensor is not the no-slip Green's function. Two walls superpose as for Blake.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from .mobility import MOBILITIES, Blake, _oseen_pair, _scalar_type, _stokeslet_apply, eval_pair_velocities, pair_kernels

__all__ = ["BlakePrinted"]


@wp.func
def _printed_correction_apply(R: Any, h: Any, f: Any):
    """8 pi eta (M_printed - M_Oseen) f in a wall's local frame (R[0] = xl_i + h > 0): the Blake
    correction with the sign factor and the source doublet on index y (1) instead of x (0)."""
    one = type(h)(1.0)
    two = type(h)(2.0)
    three = type(h)(3.0)
    inv_R = one / wp.length(R)
    inv_R2 = inv_R * inv_R
    inv_R3 = inv_R2 * inv_R
    fs = type(f)(f[0], -f[1], f[2])  # s_b f_b with s_b = 1 - 2 delta_{b y}
    Rfs = wp.dot(R, fs)
    Ry = R[1]
    ey = type(f)(type(h)(0.0), one, type(h)(0.0))
    image = -_stokeslet_apply(R, f)
    doublet = (fs - R * (three * Rfs * inv_R2)) * (two * h * h * inv_R3)
    source = (fs * Ry - ey * Rfs + R * fs[1] - R * (three * Rfs * Ry * inv_R2)) * (two * h * inv_R3)
    return image + doublet - source


@wp.func
def _printed_wall(R: Any, h: Any, a: Any, inv_a: Any, f: Any):
    """:func:`_printed_correction_apply` in :func:`bead_model.mobility.wall_accumulate`'s signature."""
    return _printed_correction_apply(R, h, f)


#: the kernels by ``pair_precision`` (float32: each pair's arithmetic, as for Blake)
_PRINTED_KERNELS = pair_kernels("printed", _oseen_pair, _printed_wall)
_PRINTED_KERNEL = _PRINTED_KERNELS["float64"]


class BlakePrinted(Blake):
    """The paper's printed Blake tensor (diagnostic; see the module docstring). Same arguments as
    :class:`bead_model.mobility.Blake`, ``pair_precision`` included."""

    name = "blake_printed"
    doublet_index = 1  # y: the dense reference (Blake.wall_correction) with the printed index

    def velocities(self, positions: wp.array, forces: wp.array, out: wp.array, members: int = 1,
                   active: wp.array | None = None) -> None:
        """Overwrite ``out`` with the printed tensor's velocities (:meth:`Mobility.velocities`)."""
        walls = self.wall_arrays(_scalar_type(positions), positions.device)
        eval_pair_velocities(self, _PRINTED_KERNELS[self.pair_precision], walls, positions, forces, out, members, active)


MOBILITIES[BlakePrinted.name] = BlakePrinted  # its one registration (the scene schema reads the registry)
