"""Global volume and area conservation of a closed triangulated capsule.

Each term is one launch pair: a reduction kernel (atomic add of per-triangle contributions into a
one-element device array) followed by a force kernel that reads it; no host synchronisation.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from ._common import ForceTerm, check_arrays, check_dtype, host_positions, positive, recorded_launches
from .geometry import surface_area, volume


@wp.kernel
def _volume_sum_kernel(x: wp.array(dtype=Any), tris: wp.array(dtype=wp.vec3i), out: wp.array(dtype=wp.float64)):
    t = wp.tid()
    p = x[0]  # any fixed point gives the same closed-surface volume; a vertex avoids cancellation
    a = x[tris[t][0]] - p
    b = x[tris[t][1]] - p
    c = x[tris[t][2]] - p
    # accumulate in float64 whatever the position type: V - V0 is a small difference of large sums
    wp.atomic_add(out, 0, wp.float64(wp.dot(a, wp.cross(b, c))) / wp.float64(6.0))


@wp.kernel
def _volume_force_kernel(
    x: wp.array(dtype=Any),
    tris: wp.array(dtype=wp.vec3i),
    vol: wp.array(dtype=wp.float64),
    kv_over_v0: Any,
    v0: wp.float64,
    f: wp.array(dtype=Any),
):
    t = wp.tid()
    i0 = tris[t][0]
    i1 = tris[t][1]
    i2 = tris[t][2]
    p = x[0]
    a = x[i0] - p
    b = x[i1] - p
    c = x[i2] - p
    # E = k_v (V - V0)^2 / (2 V0);  F_i = -(k_v/V0)(V - V0) dV/dx_i,  dV/dx_a = (b x c)/6 (cyclic)
    s = -kv_over_v0 * type(kv_over_v0)(vol[0] - v0) / type(kv_over_v0)(6.0)
    wp.atomic_add(f, i0, wp.cross(b, c) * s)
    wp.atomic_add(f, i1, wp.cross(c, a) * s)
    wp.atomic_add(f, i2, wp.cross(a, b) * s)


def _eval_global_constraint(term, positions: wp.array, forces: wp.array, sum_kernel, force_kernel,
                            reference: float) -> None:
    """Forces of a global quadratic constraint ``k (Q - Q0)^2 / (2 Q0)`` on a triangle sum Q:
    ``sum_kernel`` reduces Q into ``term.scratch``, then ``force_kernel`` adds ``-(k/Q0)(Q - Q0) dQ/dx``
    (one thread per triangle each; no host synchronisation)."""
    if term.count == 0:
        return

    def record(x, f):
        return [
            wp.launch(sum_kernel, dim=term.count, inputs=[x, term.triangles], outputs=[term.scratch],
                      device=x.device, record_cmd=True),
            wp.launch(force_kernel, dim=term.count,
                      inputs=[x, term.triangles, term.scratch, term.dtype(term.modulus / reference),
                              wp.float64(reference)],
                      outputs=[f], device=x.device, record_cmd=True),
        ]

    term.scratch.zero_()
    for cmd in recorded_launches(term, positions, forces, record):
        cmd.launch()


def eval_volume_forces(term: "VolumeConservation", positions: wp.array, forces: wp.array) -> None:
    """Accumulate the volume-conservation forces: volume reduction, then force (one thread per triangle)."""
    _eval_global_constraint(term, positions, forces, _volume_sum_kernel, _volume_force_kernel, term.v0)


class VolumeConservation(ForceTerm):
    """Global volume constraint ``E_V = k_v (V - V0)^2 / (2 V0)``.

    V is the enclosed volume (divergence theorem, :func:`geometry.volume`), V0 that of the reference
    mesh (slightly below 4/3 pi R^3 for a polyhedron, so the reference shape is force free).
    Forces ``F_i = -(k_v / V0) (V - V0) dV/dx_i`` with ``dV/dx_a = (x_b x x_c)/6`` summed over the
    triangles (a, b, c) around vertex a: outward (along the area-weighted normals) when the capsule is
    deflated. The paper's printed ``-k_v/V0 (V - V0)^2`` has the wrong sign (docs/conventions.md §2.2); this is
    Krüger's form, which is minimal at V0 and whose relaxation rate is set by k_v.

    Attributes:
        name: ``"volume"``; modulus: k_v [energy / volume]; v0: V0 [volume].
        triangles: wp.array(dtype=wp.vec3i) (F,); scratch: wp.array(dtype=wp.float64) (1,), the current
        volume after an ``eval_forces`` call (float64 accumulation for either dtype); n_vertices; count (= F); dtype; device.
    """

    name = "volume"

    def __init__(self, reference_positions, triangles, modulus: float, dtype, device, v0: float | None = None):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.modulus = positive("volume_modulus", modulus)
        ref = np.asarray(reference_positions, dtype=np.float64)
        self.triangles_np = np.ascontiguousarray(triangles, dtype=np.int32)
        self.v0 = positive("v0", volume(ref, self.triangles_np) if v0 is None else v0)
        self.n_vertices = len(ref)
        self.count = len(self.triangles_np)
        self.triangles = wp.array(self.triangles_np, dtype=wp.vec3i, device=self.device)
        self.scratch = wp.zeros(1, dtype=wp.float64, device=self.device)
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad E_V`` into ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_volume_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Volume energy (host float64) at ``positions``."""
        v = volume(host_positions(positions), self.triangles_np)
        return float(0.5 * self.modulus * (v - self.v0) ** 2 / self.v0)


@wp.kernel
def _area_sum_kernel(x: wp.array(dtype=Any), tris: wp.array(dtype=wp.vec3i), out: wp.array(dtype=wp.float64)):
    t = wp.tid()
    a = x[tris[t][0]]
    n = wp.cross(x[tris[t][1]] - a, x[tris[t][2]] - a)
    wp.atomic_add(out, 0, wp.float64(wp.length(n)) / wp.float64(2.0))


@wp.kernel
def _area_force_kernel(
    x: wp.array(dtype=Any),
    tris: wp.array(dtype=wp.vec3i),
    area: wp.array(dtype=wp.float64),
    ka_over_a0: Any,
    a0: wp.float64,
    f: wp.array(dtype=Any),
):
    t = wp.tid()
    i0 = tris[t][0]
    i1 = tris[t][1]
    i2 = tris[t][2]
    a = x[i0]
    b = x[i1]
    c = x[i2]
    nhat = wp.normalize(wp.cross(b - a, c - a))
    # E = k_a (A - A0)^2 / (2 A0); dA_t/dx_a = (x_b - x_c) x nhat / 2 (cyclic)
    s = -ka_over_a0 * type(ka_over_a0)(area[0] - a0) / type(ka_over_a0)(2.0)
    wp.atomic_add(f, i0, wp.cross(b - c, nhat) * s)
    wp.atomic_add(f, i1, wp.cross(c - a, nhat) * s)
    wp.atomic_add(f, i2, wp.cross(a - b, nhat) * s)


def eval_area_forces(term: "AreaConservation", positions: wp.array, forces: wp.array) -> None:
    """Accumulate the area-conservation forces: area reduction, then force (one thread per triangle)."""
    _eval_global_constraint(term, positions, forces, _area_sum_kernel, _area_force_kernel, term.a0)


class AreaConservation(ForceTerm):
    """Global surface-area constraint ``E_A = k_a (A - A0)^2 / (2 A0)`` (optional).

    A is the sum of triangle areas, A0 that of the reference mesh. ``F_i = -(k_a/A0)(A - A0) dA/dx_i``
    with ``dA_t/dx_a = (x_b - x_c) x n_t / 2`` for triangle (a, b, c) of unit normal n_t.

    Attributes:
        name: ``"area"``; modulus: k_a [energy / area]; a0: A0 [area]; triangles; scratch (1,) float64, the
        current area after ``eval_forces``; n_vertices; count (= F); dtype; device.
    """

    name = "area"

    def __init__(self, reference_positions, triangles, modulus: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.modulus = positive("area_modulus", modulus)
        ref = np.asarray(reference_positions, dtype=np.float64)
        self.triangles_np = np.ascontiguousarray(triangles, dtype=np.int32)
        self.a0 = surface_area(ref, self.triangles_np)
        self.n_vertices = len(ref)
        self.count = len(self.triangles_np)
        self.triangles = wp.array(self.triangles_np, dtype=wp.vec3i, device=self.device)
        self.scratch = wp.zeros(1, dtype=wp.float64, device=self.device)
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad E_A`` into ``forces`` (wp.array of vec3, shape (N,))."""
        check_arrays(self, positions, forces)
        eval_area_forces(self, positions, forces)

    def energy(self, positions) -> float:
        """Area energy (host float64) at ``positions``."""
        a = surface_area(host_positions(positions), self.triangles_np)
        return float(0.5 * self.modulus * (a - self.a0) ** 2 / self.a0)
