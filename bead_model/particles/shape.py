"""Shape measures of a closed membrane from its ENCLOSED VOLUME (not from the vertex cloud).

Why: :func:`bead_model.particles.geometry.vertex_taylor_deformation` uses the gyration tensor of the
vertices. That is exact for an affine image of a sphere, but a tank-treading membrane also slides
its vertices tangentially, which changes the vertex cloud without changing the shape. For a sphere
of radius R displaced by ``u = eps R (B Y n + A R grad_s Y)`` with ``Y = x y / R^2`` (a degree-2
harmonic; n the outward normal) the shape is, to O(eps), the ellipsoid of semi-axes
``R (1 +- eps B / 2)`` along ``(e_x +- e_y)/sqrt(2)`` and R along z, so its Taylor deformation is
``D = eps B / 2``; the vertex gyration tensor instead gives ``D_vertex = eps (B + 3 A) / 5``
(derivation in ``tests/test_particles_shape.py``). Only an affine displacement has ``A = B / 2``,
where both agree; a membrane whose vertices tank-tread is read too low or too high by the vertices.

Here the shape is described by the second moments of the enclosed volume,
``J = int_V (x - c)(x - c)^T dV`` (c the volume centroid), computed exactly for the polyhedron by
the divergence theorem: the polyhedron is the signed union of the tetrahedra (p, a, b, c) from a
reference point p to each outward-oriented triangle (a, b, c). For one tetrahedron with vertices
p, a, b, c and ``a' = a - p`` etc. (signed volume ``V_t = a' . (b' x c') / 6``)

    int x' dV      = V_t (a' + b' + c') / 4
    int x' x'^T dV = V_t / 20 (a'a'^T + b'b'^T + c'c'^T + s s^T),   s = a' + b' + c'

(the vertex p contributes zero). p is first the vertex mean, then the volume centroid (a second
pass), so every coordinate entering the sums is O(R) even far from the origin and nothing cancels.
A solid ellipsoid of semi-axes a_i has ``J = (V / 5) diag(a_i^2)`` in its axes; the equivalent
(Legendre) ellipsoid is the one of the same volume V (uniform density, same mass) and the same J:
``a_i = sqrt(5 lambda_i / V)`` with lambda_i the eigenvalues of J.

All functions take positions (N, 3) (numpy or anything with ``.numpy()``, e.g. a Warp vec3 array;
converted to float64) and triangles (F, 3) integer indices of a closed, outward-oriented
(counter-clockwise seen from outside) triangle mesh, in the paper frame (x wall-normal, y flow,
z neutral), and return float64 values in the units of the positions.
"""
from __future__ import annotations

import numpy as np

from .moments import moments_about, vertex_sums

__all__ = [
    "batch_volume_moments",
    "batch_flow_plane_axes",
    "volume_inertia_tensor",
    "equivalent_ellipsoid",
    "shape_flow_plane_axes",
    "shape_taylor_deformation",
    "shape_inclination_angle",
]


def _as_positions(positions) -> np.ndarray:
    if hasattr(positions, "numpy"):
        positions = positions.numpy()
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions must be finite (found NaN or inf)")
    return x


def _as_triangles(triangles, n_vertices: int) -> np.ndarray:
    if hasattr(triangles, "numpy"):
        triangles = triangles.numpy()
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] < 4:
        raise ValueError(f"triangles must have shape (F, 3) with F >= 4, got shape {t.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles must hold integer vertex indices, got dtype {t.dtype}")
    t = t.astype(np.int64)
    if t.min() < 0 or t.max() >= n_vertices:
        raise ValueError(
            f"triangles index vertices 0..{n_vertices - 1}, got indices in [{t.min()}, {t.max()}]")
    return t


def _symmetric(m: np.ndarray) -> np.ndarray:
    """(B, 6) upper triangles (xx, xy, xz, yy, yz, zz) -> (B, 3, 3) symmetric matrices."""
    i = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])
    return m[:, i]


def batch_volume_moments(positions, triangles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`volume_inertia_tensor` of B meshes of one connectivity at once: positions (B, N, 3)
    float64, triangles (F, 3) -> V (B,), centroids (B, 3), J (B, 3, 3). The sums are the kernels of
    :mod:`.moments` (float64, in a fixed order on the host): member b's values are bitwise the
    single call's on ``positions[b]``."""
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"positions must have shape (B, N, 3), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions must be finite (found NaN or inf)")
    t = _as_triangles(triangles, x.shape[1])
    p = vertex_sums(x) / x.shape[1]
    first = moments_about(x, p, t)
    m0 = first[:, 0]
    if not np.all(m0 > 0.0):
        k = int(np.argmin(m0))
        raise ValueError(
            f"triangles must be a closed, outward-oriented mesh: its signed volume is {m0[k]!r} (<= 0)")
    c = p + first[:, 1:4] / m0[:, None]
    second = moments_about(x, c, t)
    m0, d = second[:, 0], second[:, 1:4] / second[:, 0:1]  # d ~ round-off: exact parallel-axis correction
    J = _symmetric(second[:, 4:10]) - m0[:, None, None] * (d[:, :, None] * d[:, None, :])
    J = 0.5 * (J + np.swapaxes(J, 1, 2))
    return m0, c + d, J


def volume_inertia_tensor(positions, triangles) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, volume centroid and second moments of the region enclosed by a closed triangle mesh.

    Exact for the polyhedron (divergence theorem over the tetrahedra from a reference point to each
    triangle; see the module docstring), float64, in two passes: moments about the vertex mean give
    the centroid, moments about the centroid give J with no large cancelling terms, so the result is
    translation invariant to round-off even at offsets >> the particle size.

    Args:
        positions: (N, 3) vertex positions (numpy or ``.numpy()``-able; converted to float64).
        triangles: (F, 3) integer vertex indices, closed and outward oriented.

    Returns:
        V: enclosed volume (> 0), float, units length^3.
        centroid: (3,) float64, the volume centroid ``c = int_V x dV / V`` (not the vertex mean).
        J: (3, 3) float64 symmetric, ``J = int_V (x - c)(x - c)^T dV``, units length^5 (the inertia
            tensor of unit density is ``tr(J) 1 - J``).

    Raises:
        ValueError: bad shapes/indices, non-finite positions, or a non-positive enclosed volume
            (inward winding or an open/degenerate mesh).
    """
    x = _as_positions(positions)
    V, c, J = batch_volume_moments(x[None], triangles)
    return float(V[0]), c[0], J[0]


def equivalent_ellipsoid(positions, triangles) -> tuple[np.ndarray, np.ndarray]:
    """The solid ellipsoid with the same volume V and the same volume second moments J (Legendre's).

    A uniform ellipsoid of semi-axes a_i has ``J = (V / 5) diag(a_i^2)`` in its principal frame, so
    ``a_i = sqrt(5 lambda_i / V)`` with lambda_i the eigenvalues of J from
    :func:`volume_inertia_tensor`. Exact (to round-off) for a mesh that is an affine image of a
    mesh with isotropic J (e.g. a stretched icosphere: its icosahedral symmetry makes J isotropic),
    up to the overall discretisation factor that J/V of the inscribed polyhedron has (O(h^2)).

    Returns:
        semi_axes: (3,) float64 in descending order, units of the positions.
        axes: (3, 3) float64, column k is the unit principal axis of ``semi_axes[k]`` (right-handed).
    """
    V, _, J = volume_inertia_tensor(positions, triangles)
    w, v = np.linalg.eigh(J)
    order = np.argsort(w)[::-1]
    w, v = w[order], v[:, order]
    if np.linalg.det(v) < 0:
        v[:, 2] = -v[:, 2]
    return np.sqrt(np.clip(5.0 * w / V, 0.0, None)), v


def batch_flow_plane_axes(V: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Semi-axes and inclination in the flow (x-y) plane of B shapes from their volumes V (B,) and
    second moments J (B, 3, 3) (:func:`batch_volume_moments`): L, B, theta, each (B,) float64, as
    :func:`shape_flow_plane_axes` defines them."""
    w, v = np.linalg.eigh(J[:, :2, :2])
    L = np.sqrt(np.maximum(5.0 * w[:, 1] / V, 0.0))
    B = np.sqrt(np.maximum(5.0 * w[:, 0] / V, 0.0))
    major = v[:, :, 1]
    flip = (major[:, 1] < 0) | ((major[:, 1] == 0) & (major[:, 0] < 0))
    major = np.where(flip[:, None], -major, major)
    return L, B, np.arctan2(major[:, 0], major[:, 1])


def shape_flow_plane_axes(positions, triangles) -> tuple[float, float, float]:
    """Semi-axes and inclination of the shape in the flow (x-y) plane, from the x-y block of J.

    The 2x2 block ``J_xy`` holds the second moments of the volume projected onto the x-y plane; for
    an ellipsoid with z as a principal axis (the symmetric flows here) its eigenvalues are
    ``(V / 5) L^2`` and ``(V / 5) B^2`` with L >= B the semi-axes of the central x-y section. For a
    tilted ellipsoid they are those of its projected outline (shadow), the analogue of what the
    vertex measure projects.

    Returns:
        L, B: float, ``sqrt(5 mu / V)`` for the eigenvalues mu_1 >= mu_2 of ``J_xy`` (length units).
        theta: float in (-pi/2, pi/2], the angle of the major axis v from +y towards +x,
            ``atan2(v_x, v_y)`` with ``v_y >= 0`` (convention of
            :func:`bead_model.particles.geometry.inclination_angle`). Arbitrary when L == B.
    """
    x = _as_positions(positions)
    V, _, J = batch_volume_moments(x[None], triangles)
    L, B, theta = batch_flow_plane_axes(V, J)
    return float(L[0]), float(B[0]), float(theta[0])


def shape_taylor_deformation(positions, triangles) -> float:
    """Taylor deformation of the SHAPE in the flow (x-y) plane, ``D = (L - B) / (L + B)``.

    L >= B from :func:`shape_flow_plane_axes` (the x-y block of the enclosed volume's second
    moments), so D depends only on the enclosed region, not on where the vertices sit on its
    surface: a tangential (tank-treading) motion of the vertices leaves it unchanged. Exact for an
    affinely deformed icosphere with z a principal axis: ``D = (a - b) / (a + b)``. Dimensionless,
    in [0, 1), 0 for a sphere up to round-off.
    """
    L, B, _ = shape_flow_plane_axes(positions, triangles)
    return (L - B) / (L + B)


def shape_inclination_angle(positions, triangles) -> float:
    """Inclination of the shape's major axis in the flow plane to +y, radians in (-pi/2, pi/2].

    Same convention as :func:`bead_model.particles.geometry.inclination_angle`: theta > 0 when the
    major axis is turned from +y towards +x (theta -> +pi/4 in the shear ``u = gammadot x e_y``,
    gammadot > 0, as Ca -> 0). Taken from the x-y block of the volume second moments J; undefined
    (the angle of an arbitrary axis) when D = 0.
    """
    return shape_flow_plane_axes(positions, triangles)[2]
