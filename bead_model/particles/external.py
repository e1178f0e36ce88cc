"""Uniform external force (gravity minus buoyancy acting on the surface/beads), shared by both solvers."""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ._common import VEC_TYPES, ForceTerm, check_arrays, check_dtype, host_positions, recorded_launches, vector3


@wp.kernel
def _uniform_force_kernel(f_each: Any, f: wp.array(dtype=Any)):
    i = wp.tid()
    wp.atomic_add(f, i, f_each)


def eval_uniform_forces(term: "UniformForce", positions: wp.array, forces: wp.array) -> None:
    """Add ``F / N`` to every entry of ``forces`` (one thread per vertex)."""
    if term.count == 0:
        return
    def record(x, f):
        f_each = VEC_TYPES[term.dtype](*(term.total_force / term.n_vertices).tolist())
        return [wp.launch(_uniform_force_kernel, dim=term.count, inputs=[f_each], outputs=[f], device=x.device,
                          record_cmd=True)]

    for cmd in recorded_launches(term, positions, forces, record):
        cmd.launch()


class UniformForce(ForceTerm):
    """Total force ``F`` split equally over the N vertices: ``F_i = F / N`` (docs/conventions.md §1).

    Potential ``V = -F . sum_i x_i / N`` (= ``-F . x_c``), so that ``F_i = -grad_i V``.
    Not internal: it changes the net force (by exactly F) and exerts the torque ``(x_c) x F``.

    Attributes:
        name: ``"external_force"``.
        total_force: numpy (3,) float64, the total force F in the paper frame (e.g. ``(0, F_g, 0)``).
        n_vertices, count (= N), dtype, device.
    """

    name = "external_force"

    def __init__(self, n_vertices: int, total_force, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.total_force = vector3("external_force", total_force)
        self.total_force.setflags(write=False)
        self.n_vertices = int(n_vertices)
        if self.n_vertices < 1:
            raise ValueError(f"n_vertices must be >= 1, got n_vertices={n_vertices!r}")
        self.count = self.n_vertices
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``F / N`` into every vertex of ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_uniform_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Potential ``-F . sum(x) / N`` (host float64) of ``positions``."""
        x = host_positions(positions)
        return float(-np.dot(self.total_force, x.sum(axis=0)) / self.n_vertices)
