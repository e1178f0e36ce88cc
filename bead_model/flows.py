"""Imposed (unperturbed) flows u0(r) of the bead model, paper frame (flow along y, walls normal to x).

* :class:`PoiseuilleFlow`: ``u0(r) = u0 (1 - x^2/d^2) e_y`` between walls at ``x = +-d``
  (paper eq. for the Poiseuille flow; maximal velocity ``u0`` at the centre ``x = 0``).
* :class:`ShearFlow`: ``u0(r) = gammadot x e_y``.

"No flow" is expressed by passing ``flow=None`` to the solver: nothing is built or launched.

Each flow is an inert parameter holder with a ``@wp.func`` evaluating the velocity at one point, a
kernel that **adds** ``u0(r_i)`` to a velocity array (launcher :meth:`add_velocities`), and a numpy
:meth:`evaluate` used by the tests. Units: the bead model's own.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import warp as wp

from ._checks import finite, positive

__all__ = ["ImposedFlow", "PoiseuilleFlow", "ShearFlow"]


@wp.func
def poiseuille_velocity(r: Any, u0: Any, inv_d2: Any):
    """Poiseuille velocity ``u0 (1 - x^2/d^2) e_y`` at point ``r`` (vec3), ``inv_d2 = 1/d^2``."""
    zero = type(u0)(0.0)
    return type(r)(zero, u0 * (type(u0)(1.0) - r[0] * r[0] * inv_d2), zero)


@wp.func
def shear_velocity(r: Any, gammadot: Any):
    """Linear shear velocity ``gammadot x e_y`` at point ``r`` (vec3)."""
    zero = type(gammadot)(0.0)
    return type(r)(zero, gammadot * r[0], zero)


@wp.kernel
def _add_poiseuille_kernel(x: wp.array(dtype=Any), u0: Any, inv_d2: Any, vel: wp.array(dtype=Any)):
    i = wp.tid()
    vel[i] = vel[i] + poiseuille_velocity(x[i], u0, inv_d2)


@wp.kernel
def _add_shear_kernel(x: wp.array(dtype=Any), gammadot: Any, vel: wp.array(dtype=Any)):
    i = wp.tid()
    vel[i] = vel[i] + shear_velocity(x[i], gammadot)


_VEC_SCALAR = {wp.vec3d: wp.float64, wp.vec3f: wp.float32}


def _check(positions: wp.array, velocities: wp.array):
    if positions.dtype not in _VEC_SCALAR or velocities.dtype != positions.dtype:
        raise ValueError(
            f"positions and velocities must be wp.vec3d or wp.vec3f arrays of one dtype, got "
            f"{positions.dtype} and {velocities.dtype}"
        )
    if positions.shape != velocities.shape or positions.device != velocities.device:
        raise ValueError(
            f"positions and velocities must match in shape and device, got {positions.shape} on "
            f"{positions.device} and {velocities.shape} on {velocities.device}"
        )
    return _VEC_SCALAR[positions.dtype]


class ImposedFlow(ABC):
    """Interface of an imposed flow: ``add_velocities`` (Warp) and ``evaluate`` (numpy)."""

    name: str = ""
    _kernel = None  # Warp kernel (positions, *params, velocities) adding u0 at every bead

    def _params(self) -> tuple[float, ...]:
        """The kernel's scalar parameters (host floats, cast to the positions' precision)."""
        raise NotImplementedError

    def add_velocities(self, positions: wp.array, velocities: wp.array) -> None:
        """Add ``u0(r_i)`` to ``velocities[i]`` (both ``(N,)`` vec3 arrays, same dtype and device),
        one thread per bead on ``positions.device``."""
        st = _check(positions, velocities)
        n = positions.shape[0]
        if n == 0:
            return
        wp.launch(self._kernel, dim=n, inputs=[positions, *(st(v) for v in self._params())],
                  outputs=[velocities], device=positions.device)

    @abstractmethod
    def evaluate(self, r: np.ndarray) -> np.ndarray:
        """``u0`` at points ``r`` ``(..., 3)`` as a float64 array of the same shape."""

    @abstractmethod
    def shear_rate(self, x: float) -> float:
        """Local shear rate ``d u0_y / dx`` at lateral position ``x``."""


class PoiseuilleFlow(ImposedFlow):
    """Plane Poiseuille flow ``u0 (1 - x^2/d^2) e_y`` between walls at ``x = +-d``.

    Args:
        u0: centre-line velocity (either sign; ``u0 < 0`` is downward flow), finite float.
        d: half width of the channel (> 0).
    """

    name = "poiseuille"

    def __init__(self, u0: float, d: float):
        self.u0 = finite("u0", u0)
        self.d = positive("d", d)

    def __repr__(self):
        return f"PoiseuilleFlow(u0={self.u0}, d={self.d})"

    _kernel = _add_poiseuille_kernel

    def _params(self):
        return self.u0, 1.0 / self.d**2

    def evaluate(self, r: np.ndarray) -> np.ndarray:
        """``u0 (1 - x^2/d^2) e_y`` at ``r`` ``(..., 3)``; float64, same shape."""
        r = np.asarray(r, dtype=np.float64)
        u = np.zeros_like(r)
        u[..., 1] = self.u0 * (1.0 - r[..., 0] ** 2 / self.d**2)
        return u

    def shear_rate(self, x: float) -> float:
        """``-2 u0 x / d^2``."""
        return -2.0 * self.u0 * float(x) / self.d**2


class ShearFlow(ImposedFlow):
    """Linear shear flow ``gammadot x e_y``.

    Args:
        gammadot: shear rate (either sign), finite float.
    """

    name = "shear"

    def __init__(self, gammadot: float):
        self.gammadot = finite("gammadot", gammadot)

    def __repr__(self):
        return f"ShearFlow(gammadot={self.gammadot})"

    _kernel = _add_shear_kernel

    def _params(self):
        return (self.gammadot,)

    def evaluate(self, r: np.ndarray) -> np.ndarray:
        """``gammadot x e_y`` at ``r`` ``(..., 3)``; float64, same shape."""
        r = np.asarray(r, dtype=np.float64)
        u = np.zeros_like(r)
        u[..., 1] = self.gammadot * r[..., 0]
        return u

    def shear_rate(self, x: float) -> float:
        """``gammadot`` (uniform)."""
        return self.gammadot
