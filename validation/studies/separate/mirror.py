"""The mirror y -> -y the designer's run sharing rests on: a particle whose reference mesh maps onto
itself under it (:func:`mirror_symmetric`) has v_x(u0, F_g) = v_x(-u0, -F_g) between Blake walls in
a Poiseuille flow along y, so the runs of one sign of F_g serve the other."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def mirror_symmetric(vertices: np.ndarray, triangles: np.ndarray, rtol: float = 1e-9) -> bool:
    """True when the mirror y -> -y maps the mesh onto itself: every mirrored vertex lands on a
    vertex (within ``rtol`` times the mesh's reach from its vertex mean), one to one, and the
    mirrored triangles are the triangles (as vertex sets).

    Args:
        vertices: (N, 3) float vertex positions [L].
        triangles: (F, 3) int vertex indices.
        rtol: tolerance relative to the largest vertex distance from the vertex mean.
    """
    x = np.asarray(vertices, dtype=np.float64)
    x = x - x.mean(axis=0)
    reach = float(np.max(np.linalg.norm(x, axis=1)))
    dist, image = cKDTree(x).query(x * np.array([1.0, -1.0, 1.0]))
    if float(np.max(dist)) > rtol * reach or len(np.unique(image)) != len(x):
        return False
    tri = np.sort(np.asarray(triangles, dtype=np.int64), axis=1)
    mirrored = np.sort(image[tri], axis=1)
    as_set = {tuple(r) for r in tri.tolist()}
    return all(tuple(r) in as_set for r in mirrored.tolist())
