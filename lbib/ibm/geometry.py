"""Lattice geometry as seen by the immersed boundary kernels (positions of nodes, periodicity).

The contract of docs/architecture.md: node ``(i, j, k)`` sits at the paper-frame position
``origin + (i, j, k)`` (lattice units, spacing 1), flat cell ``c = (i * ny + j) * nz + k``.
``origin = (-nx/2 + 1/2, 1/2, 1/2)`` for every wall option (for walls at x = +-d, nx = 2 d).
y and z are periodic; x is periodic only for ``walls = "none"``. With walls the wall planes lie
half a spacing outside the first and last node, at x = -nx/2 and x = +nx/2.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import warp as wp

_WALLS = ("two", "one", "none")


@dataclass(frozen=True)
class LatticeGeometry:
    """Node layout of the fluid lattice (static).

    Attributes:
        nx, ny, nz: number of nodes along x (wall-normal), y (flow), z (neutral); ints >= 1.
        walls: ``"two"`` (no-slip walls at x = +-nx/2), ``"one"`` (no-slip at -nx/2, free-slip at
            +nx/2) or ``"none"`` (x periodic).
    """

    nx: int
    ny: int
    nz: int
    walls: str = "two"

    def __post_init__(self):
        for name in ("nx", "ny", "nz"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"LatticeGeometry: {name} must be an int >= 1, got {v!r}")
        if self.walls not in _WALLS:
            raise ValueError(f"LatticeGeometry: walls must be one of {_WALLS}, got {self.walls!r}")

    @property
    def ncell(self) -> int:
        """Number of lattice nodes, nx * ny * nz."""
        return self.nx * self.ny * self.nz

    @property
    def x_bounded(self) -> int:
        """1 when x has walls (nodes beyond them are dropped from the stencils), else 0."""
        return 0 if self.walls == "none" else 1

    @property
    def origin(self) -> tuple[float, float, float]:
        """Paper-frame position of node (0, 0, 0), lattice units."""
        return (-0.5 * self.nx + 0.5, 0.5, 0.5)

    @property
    def origin_vec(self) -> wp.vec3d:
        """:attr:`origin` as ``wp.vec3d`` for kernel arguments."""
        return wp.vec3d(*self.origin)

    @classmethod
    def from_fluid_model(cls, model) -> "LatticeGeometry":
        """Geometry of a :class:`lbib.fluid.FluidModel` (reads ``nx, ny, nz, walls``)."""
        return cls(int(model.nx), int(model.ny), int(model.nz), str(model.walls))


@wp.kernel(enable_backward=False)
def _copy_positions_kernel(src: wp.array(dtype=wp.vec3d), dst: wp.array(dtype=Any)):
    # float64 master positions -> the particle model's precision (float32 models)
    i = wp.tid()
    dst[i] = dst.dtype(src[i])


def copy_positions(src: wp.array, dst: wp.array) -> None:
    """Convert ``(N,)`` ``wp.vec3d`` positions into ``dst`` (``wp.vec3f`` or ``wp.vec3d``): the
    float64 master positions of the coupled step as the particle model's force terms read them."""
    n = src.shape[0]
    if n == 0:
        return
    wp.launch(_copy_positions_kernel, dim=n, inputs=[src, dst], device=src.device)
