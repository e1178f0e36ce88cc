"""Interior marking by ray parity and the interior external force.

Checks: the enclosed nodes of a deformed (sheared ellipsoidal) capsule are exactly those with
winding number 1 (independent solid-angle reference), also across periodic seams and for
vertices/edges lying exactly on a node column; their number matches the mesh volume within a
surface-sized tolerance; the interior force totals F_g exactly, equal to the surface variant's
total momentum input.
"""
import numpy as np
import pytest
import trimesh
import warp as wp

from lbib.ibm import InteriorMarker, LatticeGeometry, spread_forces


def _mesh(subdiv=2, radius=4.0):
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _deform(v):
    # ellipsoid stretched along x, compressed along z, then sheared in the x-y plane and bent
    w = v * np.array([1.3, 1.0, 0.8])
    w[:, 1] += 0.4 * w[:, 0]
    w[:, 0] += 0.03 * w[:, 1] ** 2
    return w


def _winding(points, verts, faces):
    # generalised winding number (van Oosterom-Strackee solid angles) / 4 pi
    a = verts[faces[:, 0]][None] - points[:, None]
    b = verts[faces[:, 1]][None] - points[:, None]
    c = verts[faces[:, 2]][None] - points[:, None]
    la, lb, lc = (np.linalg.norm(q, axis=-1) for q in (a, b, c))
    num = np.einsum("pti,pti->pt", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc + np.einsum("pti,pti->pt", b, c) * la \
        + np.einsum("pti,pti->pt", c, a) * lb
    return np.abs(2 * np.arctan2(num, den).sum(axis=1) / (4 * np.pi))


def _volume(verts, faces):
    return abs(np.einsum("ti,ti->t", verts[faces[:, 0]],
                         np.cross(verts[faces[:, 1]], verts[faces[:, 2]])).sum() / 6.0)


def _area(verts, faces):
    e1 = verts[faces[:, 1]] - verts[faces[:, 0]]
    e2 = verts[faces[:, 2]] - verts[faces[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum()


def _node_positions(geom):
    org = np.array(geom.origin)
    g = np.stack(np.meshgrid(*[org[a] + np.arange(n) for a, n in
                               enumerate((geom.nx, geom.ny, geom.nz))], indexing="ij"), -1)
    return g.reshape(-1, 3)


@pytest.mark.parametrize("walls,centre", [("two", (0.37, 5.21, 3.93)),
                                          ("none", (-8.6, 15.3, -1.2)),   # across x, y, z seams
                                          ("two", (0.5, 6.5, 6.5)),      # centre on a node column
                                          ("two", (-7.2, 5.2, 3.9))])    # crossing the wall x = -9
def test_inside_matches_winding_number(device, walls, centre):
    v, f = _mesh()
    v = _deform(v) + np.array(centre)
    geom = LatticeGeometry(18, 16, 14, walls)
    mk = InteriorMarker(geom, f, max_extent=14.0, device=device)
    mk.mark(wp.array(v, dtype=wp.vec3d, device=device))
    mk.check()
    mask = mk.inside_mask()
    # reference on the periodic images nearest to the capsule
    nodes = _node_positions(geom)
    L = np.array([geom.nx if walls == "none" else 0.0, geom.ny, geom.nz], dtype=float)
    c = np.array(centre)
    rel = nodes - c
    for a in range(3):
        if L[a] > 0:
            rel[:, a] -= L[a] * np.round(rel[:, a] / L[a])
    near = np.all(np.abs(rel) < 9.0, axis=1)
    wn = np.zeros(len(nodes))
    wn[near] = _winding(rel[near] + c, v, f)
    ref = wn > 0.5
    assert mask.sum() == mk.n_inside() > 0
    np.testing.assert_array_equal(mask, ref)
    if walls == "none" or np.all(np.abs(v[:, 0]) < geom.nx / 2):
        V, A = _volume(v, f), _area(v, f)
        # lattice count vs volume: mislabelled volume lives in a shell of half a spacing around
        # the surface -> |n - V| <~ A/2 (measured: a few per cent of that)
        assert abs(mk.n_inside() - V) < 0.5 * A


def test_column_through_vertices_counted_once(device):
    # an octahedron-like mesh whose vertices and edges lie exactly on node columns: the parity must
    # still be right (each ray crossing counted exactly once)
    v, f = _mesh(subdiv=1, radius=3.0)
    v = np.round(v * 2) / 2 + np.array([0.0, 4.5, 4.5])  # many vertices on half-integer y, z
    geom = LatticeGeometry(12, 10, 10, "two")
    mk = InteriorMarker(geom, f, max_extent=8.0, device=device)
    mk.mark(wp.array(v, dtype=wp.vec3d, device=device))
    nodes = _node_positions(geom)
    wn = _winding(nodes, v, f)
    ok = np.abs(wn - np.round(wn)) < 1e-6  # nodes not on the surface itself
    np.testing.assert_array_equal(mk.inside_mask()[ok], (wn > 0.5)[ok])


def test_interior_and_surface_force_give_same_momentum(device):
    v, f = _mesh()
    v = _deform(v) + np.array([0.2, 7.7, 6.1])
    geom = LatticeGeometry(16, 16, 14, "two")
    Fg = np.array([0.0, -1e-3, 0.0])
    P = wp.array(v, dtype=wp.vec3d, device=device)
    for fdt, tol in ((wp.vec3d, 1e-15), (wp.vec3f, 1e-9)):
        mk = InteriorMarker(geom, f, max_extent=14.0, device=device)
        mk.mark(P)
        interior = wp.zeros(geom.ncell, dtype=fdt, device=device)
        mk.add_interior_force(Fg, interior)
        surface = wp.zeros(geom.ncell, dtype=fdt, device=device)
        spread_forces(geom, "peskin", P, wp.array(np.tile(Fg / len(v), (len(v), 1)), dtype=fdt,
                                                  device=device), surface)
        fi = interior.numpy().astype(np.float64)
        np.testing.assert_allclose(fi.sum(axis=0), Fg, atol=tol)
        np.testing.assert_allclose(surface.numpy().astype(np.float64).sum(axis=0), Fg, atol=tol)
        # the interior force sits on the enclosed nodes only, uniformly
        m = mk.inside_mask()
        np.testing.assert_allclose(fi[m], np.tile(Fg / m.sum(), (m.sum(), 1)), rtol=1e-6)
        assert np.all(fi[~m] == 0.0)


def test_marking_follows_capsule_and_overflow(device):
    v, f = _mesh(radius=3.0)
    geom = LatticeGeometry(16, 16, 16, "none")
    mk = InteriorMarker(geom, f, max_extent=8.0, device=device)
    P = wp.array(v, dtype=wp.vec3d, device=device)
    mk.mark(P)
    n0, m0 = mk.n_inside(), mk.inside_mask().reshape(16, 16, 16)
    # a translation by whole spacings moves the mask rigidly (periodic wrap included)
    mk.mark(wp.array(v + np.array([3.0, 9.0, -5.0]), dtype=wp.vec3d, device=device))
    m1 = mk.inside_mask().reshape(16, 16, 16)
    assert mk.n_inside() == n0
    np.testing.assert_array_equal(np.roll(m0, (3, 9, -5), axis=(0, 1, 2)), m1)
    mk.check()
    mk.mark(wp.array(v * 2.0, dtype=wp.vec3d, device=device))
    with pytest.raises(RuntimeError, match="max_extent"):
        mk.check()
    with pytest.raises(ValueError, match="max_extent"):
        InteriorMarker(geom, f, max_extent=-1.0, device=device)
