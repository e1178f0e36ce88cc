"""Reference capsule geometry: a trimesh icosphere scaled so that its triangles have mean edge ~ b.

Also the mesh connectivity the terms need (edge hinges for the dihedral bending).
"""
from __future__ import annotations

import math

import numpy as np
import trimesh

from ._common import positive

#: vertex counts of the icospheres that may be built, by number of subdivisions (10 * 4^s + 2)
ICOSPHERE_VERTICES = {s: 10 * 4**s + 2 for s in range(1, 6)}


def capsule_radius(n_vertices: int, edge_length: float) -> float:
    """Sphere radius for a capsule of N vertices and edge length b.

    A closed triangulation of N vertices has F = 2 (N - 2) faces; if they were equilateral with edge b,
    ``F (sqrt(3)/4) b^2 = 4 pi R^2`` gives ``R = b sqrt((N - 2) sqrt(3) / (8 pi))``: 6.641 for
    N = 642, b = 1 (the paper's "R = 6.6"). On the scaled icosphere the mean edge is then b within 1 % (0.1 % for N = 642).
    """
    n = int(n_vertices)
    if n < 4:
        raise ValueError(f"n_vertices must be >= 4, got n_vertices={n_vertices!r}")
    b = positive("edge_length", edge_length)
    return b * math.sqrt((n - 2) * math.sqrt(3.0) / (8.0 * math.pi))


def icosphere_reference(n_vertices: int, edge_length: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Reference (stress-free) capsule: trimesh's icosphere with ``n_vertices`` vertices, radius R.

    Args:
        n_vertices: one of 42, 162, 642, 2562, 10242 (subdivisions 1..5 of the icosahedron).
        edge_length: b, fixing R = :func:`capsule_radius` (n_vertices, b).

    Returns:
        vertices: numpy (N, 3) float64 on the sphere of radius R, centred at the origin.
        triangles: numpy (F, 3) int32, F = 2 (N - 2), outward oriented (counter-clockwise seen from
            outside; the signed volume is positive).
        radius: R.
    """
    subs = {v: s for s, v in ICOSPHERE_VERTICES.items()}
    if isinstance(n_vertices, bool) or n_vertices not in subs:
        raise ValueError(
            f"n_vertices must be one of {sorted(subs)} (icosphere subdivisions), got n_vertices={n_vertices!r}")
    radius = capsule_radius(n_vertices, edge_length)
    mesh = trimesh.creation.icosphere(subdivisions=subs[n_vertices], radius=radius)
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    vertices -= vertices.mean(axis=0)
    triangles = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    return vertices, triangles, radius


def edge_hinges(triangles: np.ndarray, allow_boundary: bool = False) -> np.ndarray:
    """The hinges (pairs of triangles sharing an edge) of a consistently wound mesh.

    Returns numpy (E, 4) int32 rows ``(i, j, k, l)``: the shared edge runs from i to j in triangle
    (i, j, k) and from j to i in triangle (j, i, l); k and l are the opposite vertices.
    Raises ValueError if a directed edge occurs twice (inconsistent winding) or, unless
    ``allow_boundary`` (open patches), if an edge belongs to one triangle only.
    """
    t = np.asarray(triangles, dtype=np.int64)
    # directed edges (a->b) with their opposite vertex
    a = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    b = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    c = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    n = int(t.max()) + 1
    key = a * n + b
    if len(np.unique(key)) != len(key):
        raise ValueError("triangles: a directed edge occurs twice (inconsistent winding or non-manifold)")
    lookup = dict(zip(key.tolist(), c.tolist()))
    hinges = []
    n_boundary = 0
    for i, j, k in zip(a.tolist(), b.tolist(), c.tolist()):
        l_ = lookup.get(j * n + i)
        if l_ is None:
            n_boundary += 1
        elif i < j:
            hinges.append((i, j, k, l_))
    if n_boundary and not allow_boundary:
        raise ValueError(f"triangles: {n_boundary} edges belong to one triangle only (mesh not closed)")
    return np.asarray(hinges, dtype=np.int32).reshape(-1, 4)
