"""The particles' regions (lbib.fluid.IBM_PARTS) computed in numpy, shared by
tests/test_ibm_overlap.py, tests/test_ibm_boxes.py and tests/test_fluid_region_union.py (importable as
``region_fixtures``: pytest puts tests/ on sys.path)."""
import numpy as np

from lbib.box import BBOX_SIZE, MARGIN


def region_mask(n, box, bounded_x: bool, bbox, m: int = 0) -> np.ndarray:
    """Boolean ``n`` = (nx, ny, nz) mask of the region of particle ``m`` whose integer bounding box is
    ``bbox[6 m : 6 m + 6]``, in boxes of ``box`` nodes per axis; the x axis walled (``bounded_x``)
    or periodic, y and z periodic."""
    axes = []
    for a in range(3):
        bounded = a == 0 and bounded_x
        lo_b, hi_b = int(bbox[BBOX_SIZE * m + a]), int(bbox[BBOX_SIZE * m + a + 3])
        r = min(max(hi_b - lo_b + 1 + 2 * MARGIN + 2, 0), box[a] + 2) if box[a] + 2 < n[a] else n[a]
        on = np.zeros(n[a], dtype=bool)
        if r >= n[a]:
            on[:] = True
        else:
            lo = lo_b - MARGIN if box[a] < n[a] else (0 if bounded else lo_b)
            idx = np.arange(lo - 1, lo - 1 + r)
            idx = idx[(idx >= 0) & (idx < n[a])] if bounded else idx % n[a]
            on[idx] = True
        axes.append(on)
    return axes[0][:, None, None] & axes[1][None, :, None] & axes[2][None, None, :]


def solver_region_mask(s, bbox, m: int = 0) -> np.ndarray:
    """:func:`region_mask` of an :class:`lbib.coupled.IBMSolver` ``s`` (its lattice and boxes)."""
    g = s.geometry
    return region_mask((g.nx, g.ny, g.nz), s._fused.box, g.x_bounded, bbox, m)
