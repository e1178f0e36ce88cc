"""Vertex and enclosed-volume moments of B configurations of one particle, as Warp kernels run on
the host (the positions are there for the records anyway).

Per member b (positions ``x[b]``, (N, 3) float64, paper frame):

- pass 1, :func:`vertex_sums`: ``S = sum_i x_i`` (the vertex mean ``p = S / N``);
- pass 2, :func:`moments_about`: about the points p, the vertex second moments
  ``G = sum_i (x_i - p)(x_i - p)^T`` and the volume moments of the tetrahedra (p, a, b, c) over the
  outward triangles (a, b, c) (:mod:`.shape` has the formulas): ``m0 = sum V_t``,
  ``m1 = sum V_t (a' + b' + c') / 4`` and ``m2 = sum V_t / 20 (a'a'^T + b'b'^T + c'c'^T + s s^T)``.

Every sum is a float64 atomic add; on the CPU Warp runs a launch's threads in order (member-major,
then element), so member b's sums are the same additions in the same order whatever B is: a batch
member's observables are bitwise its single run's.
"""
from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["vertex_sums", "moments_about", "MOMENT_COLUMNS"]

#: the columns of :func:`moments_about`: volume m0, m1 (3), m2 (xx, xy, xz, yy, yz, zz), vertex G (xx, xy, yy)
MOMENT_COLUMNS = 13


@wp.kernel
def _vertex_sum_kernel(x: wp.array2d(dtype=wp.vec3d), out: wp.array2d(dtype=wp.float64)):
    b, i = wp.tid()
    v = x[b, i]
    wp.atomic_add(out, b, 0, v[0])
    wp.atomic_add(out, b, 1, v[1])
    wp.atomic_add(out, b, 2, v[2])


@wp.kernel
def _vertex_moment_kernel(x: wp.array2d(dtype=wp.vec3d), p: wp.array(dtype=wp.vec3d), out: wp.array2d(dtype=wp.float64)):
    b, i = wp.tid()
    q = x[b, i] - p[b]
    wp.atomic_add(out, b, 10, q[0] * q[0])
    wp.atomic_add(out, b, 11, q[0] * q[1])
    wp.atomic_add(out, b, 12, q[1] * q[1])


@wp.kernel
def _volume_moment_kernel(x: wp.array2d(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i), p: wp.array(dtype=wp.vec3d),
                          out: wp.array2d(dtype=wp.float64)):
    b, t = wp.tid()
    tri = tris[t]
    a = x[b, tri[0]] - p[b]
    bb = x[b, tri[1]] - p[b]
    c = x[b, tri[2]] - p[b]
    vt = wp.dot(a, wp.cross(bb, c)) / wp.float64(6.0)
    s = a + bb + c
    wp.atomic_add(out, b, 0, vt)
    wp.atomic_add(out, b, 1, vt * s[0] / wp.float64(4.0))
    wp.atomic_add(out, b, 2, vt * s[1] / wp.float64(4.0))
    wp.atomic_add(out, b, 3, vt * s[2] / wp.float64(4.0))
    w = vt / wp.float64(20.0)
    m = wp.outer(a, a) + wp.outer(bb, bb) + wp.outer(c, c) + wp.outer(s, s)
    wp.atomic_add(out, b, 4, w * m[0, 0])
    wp.atomic_add(out, b, 5, w * m[0, 1])
    wp.atomic_add(out, b, 6, w * m[0, 2])
    wp.atomic_add(out, b, 7, w * m[1, 1])
    wp.atomic_add(out, b, 8, w * m[1, 2])
    wp.atomic_add(out, b, 9, w * m[2, 2])


def _host_array(positions: np.ndarray) -> wp.array:
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"positions must have shape (B, N, 3), got shape {x.shape}")
    return wp.array(x, dtype=wp.vec3d, device="cpu")


def vertex_sums(positions: np.ndarray) -> np.ndarray:
    """``(B, 3)`` float64: each member's sum of its vertex positions (``positions`` (B, N, 3))."""
    x = _host_array(positions)
    out = wp.zeros((x.shape[0], 3), dtype=wp.float64, device="cpu")
    if x.shape[0] and x.shape[1]:
        wp.launch(_vertex_sum_kernel, dim=x.shape, inputs=[x], outputs=[out], device="cpu")
    return out.numpy()


def moments_about(positions: np.ndarray, points: np.ndarray, triangles: np.ndarray | None) -> np.ndarray:
    """``(B, 13)`` float64 (:data:`MOMENT_COLUMNS`): about ``points`` (B, 3), the volume moments
    m0, m1, m2 of the closed outward ``triangles`` (F, 3) (zeros when None, a ring) and the vertex
    second moments (xx, xy, yy) of ``positions`` (B, N, 3). Units: length^3, length^4, length^5,
    length^2."""
    x = _host_array(positions)
    p = wp.array(np.ascontiguousarray(points, dtype=np.float64), dtype=wp.vec3d, device="cpu")
    out = wp.zeros((x.shape[0], MOMENT_COLUMNS), dtype=wp.float64, device="cpu")
    if x.shape[0] == 0:
        return out.numpy()
    wp.launch(_vertex_moment_kernel, dim=x.shape, inputs=[x, p], outputs=[out], device="cpu")
    if triangles is not None and len(triangles):
        tris = wp.array(np.ascontiguousarray(triangles, dtype=np.int32), dtype=wp.vec3i, device="cpu")
        wp.launch(_volume_moment_kernel, dim=(x.shape[0], tris.shape[0]), inputs=[x, tris, p], outputs=[out], device="cpu")
    return out.numpy()
