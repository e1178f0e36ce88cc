"""VTK XML writers that ParaView opens: ``.vti`` lattice fields, ``.vtp`` membranes and rings,
``.pvd`` time-series collections. Every file is written atomically (:mod:`validation.running.io.atomic`).

All geometry is in the paper frame (x wall-normal, y flow, z neutral), in the solver's length unit
(lattice units for the LBM). pyvista (and through it VTK) is imported lazily, on first write.

A particle in a periodic box is written at the periodic image whose centroid lies in the box
(:func:`wrap_into_box`, applied by the run loop's writers), so that it shows inside the ``.vti``
fluid; the HDF5 trajectory keeps the unwrapped positions.
"""
from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import atomic_path, write_text_atomic


def _pv():
    import pyvista  # heavy (VTK): imported on first use only

    return pyvista


def write_vti(path: str | Path, fields: dict[str, np.ndarray], origin, spacing=1.0) -> Path:
    """Write lattice fields as VTK ImageData (``.vti``).

    Parameters
    ----------
    path : output file name, ending in ``.vti``.
    fields : name -> array of shape ``(nx, ny, nz)`` (scalar) or ``(nx, ny, nz, 3)`` (vector, paper
        frame components), indexed by node ``(i, j, k)``; any float dtype (written as given).
    origin : position of node (0, 0, 0), 3 floats [length].
    spacing : node spacing, a float or 3 floats [length] (1 in lattice units).
    """
    if not fields:
        raise ValueError("write_vti: fields is empty")
    shapes = {name: np.shape(a)[:3] for name, a in fields.items()}
    shape = next(iter(shapes.values()))
    for name, s in shapes.items():
        if s != shape:
            raise ValueError(f"write_vti: field {name!r} has node shape {s}, expected {shape}")
    pv = _pv()
    grid = pv.ImageData(dimensions=shape, origin=tuple(map(float, origin)),
                        spacing=tuple(np.broadcast_to(np.asarray(spacing, float), 3)))
    n = int(np.prod(shape))
    for name, a in fields.items():
        a = np.asarray(a)
        # VTK orders points with x fastest: Fortran order of the (i, j, k) index
        if a.ndim == 3:
            grid.point_data[name] = a.reshape(n, order="F")
        elif a.ndim == 4 and a.shape[3] == 3:
            grid.point_data[name] = a.reshape(n, 3, order="F")
        else:
            raise ValueError(f"write_vti: field {name!r} has shape {a.shape}; expected (nx,ny,nz) or (nx,ny,nz,3)")
    with atomic_path(path) as tmp:
        # LZ4, not VTK's default zlib: a 120 x 100 x 100 lattice's rho, u and force are written 4 to
        # 10 x faster (0.19 s against 0.86 s for noisy fields), for files up to 30 % larger; ParaView
        # reads both
        grid.save(str(tmp), binary=True, compression="lz4")
    return Path(path)


def wrap_into_box(positions, lower, edges, periodic) -> np.ndarray:
    """The periodic image of a whole particle whose centroid lies in the box: every vertex shifted
    by the same multiple of the box length along each periodic axis, so that the mesh stays
    connected (a particle straddling a face keeps its vertices beyond it).

    positions : (N, 3) [length]; lower : (3,) lower corner of the box; edges : (3,) box lengths;
    periodic : 3 bools (or "periodic"/"none" strings). Non-periodic axes are left unchanged; a copy
    is returned (the input is not modified).
    """
    pts = np.array(positions, dtype=np.float64, copy=True)
    if pts.size == 0:
        return pts
    per = np.array([p == "periodic" if isinstance(p, str) else bool(p) for p in periodic])
    lo = np.asarray(lower, dtype=np.float64)
    L = np.asarray(edges, dtype=np.float64)
    per &= np.isfinite(L) & (L > 0)
    c = pts.mean(axis=0)
    shift = np.where(per, np.floor((c - lo) / np.where(per, L, 1.0)) * L, 0.0)
    return pts - shift


def _polydata(positions, point_data):
    pv = _pv()
    pts = np.ascontiguousarray(np.asarray(positions, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pts.shape}")
    return pv, pts


def _attach(poly, point_data, n):
    for name, a in (point_data or {}).items():
        a = np.asarray(a)
        if a.shape[0] != n:
            raise ValueError(f"point data {name!r} has {a.shape[0]} rows for {n} points")
        poly.point_data[name] = a


def write_membrane_vtp(path: str | Path, positions, triangles, point_data=None) -> Path:
    """Write a triangulated membrane as VTK PolyData (``.vtp``).

    positions : (N, 3) float vertex positions [length]; triangles : (F, 3) int vertex indices;
    point_data : name -> (N,) or (N, 3) per-vertex arrays (e.g. force, velocity).
    """
    pv, pts = _polydata(positions, point_data)
    tri = np.asarray(triangles, dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.min(initial=0) < 0 or tri.max(initial=-1) >= len(pts):
        raise ValueError(f"triangles must be (F, 3) indices into {len(pts)} vertices")
    faces = np.hstack([np.full((len(tri), 1), 3, np.int64), tri]).ravel()
    poly = pv.PolyData(pts, faces=faces)
    _attach(poly, point_data, len(pts))
    with atomic_path(path) as tmp:
        poly.save(str(tmp), binary=True)
    return Path(path)


def write_ring_vtp(path: str | Path, positions, point_data=None) -> Path:
    """Write a ring polymer as one closed polyline (``.vtp``): bead i joined to i+1 mod N.

    positions : (N, 3) float bead positions [length]; point_data : per-bead arrays.
    """
    pv, pts = _polydata(positions, point_data)
    n = len(pts)
    lines = np.concatenate([[n + 1], np.arange(n), [0]]).astype(np.int64)
    poly = pv.PolyData(pts, lines=lines)
    _attach(poly, point_data, n)
    with atomic_path(path) as tmp:
        poly.save(str(tmp), binary=True)
    return Path(path)


class PVDCollection:
    """A ParaView ``.pvd`` collection of time steps, rewritten atomically after every added frame,
    so that it always lists exactly the frames whose files are complete.

    Several series (e.g. ``fluid`` and ``membrane``) can share one collection through ``part``
    numbers; ParaView then shows them together on one time axis.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.entries: list[tuple[float, int, str]] = []

    def add(self, time: float, file: str | Path, part: int = 0) -> None:
        """Register ``file`` (written before this call) at ``time``; rewrites the ``.pvd``."""
        rel = Path(file).resolve().relative_to(self.path.parent.resolve())
        self.entries.append((float(time), int(part), rel.as_posix()))
        self.write()

    def write(self) -> Path:
        rows = "\n".join(
            f'    <DataSet timestep="{t!r}" group="" part="{p}" file={quoteattr(f)}/>'
            for t, p, f in self.entries)
        text = ('<?xml version="1.0"?>\n'
                '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")
        return write_text_atomic(self.path, text)
