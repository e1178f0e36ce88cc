"""The union pre-test of the fluid's bulk launch (lbib.fluid.region.union_test): on synthetic
bounding boxes with a known answer, the union test holds every node of every particle's region
(so that the bulk, which tests the regions only where the union holds the node, never leaves a
region's node to itself), and it is the union box of the regions' node ranges, no more: the
nodes of ``[min_m cmin_a - MARGIN - 1, max_m fmax_a + MARGIN + 1]`` per axis, wrapped on the
periodic axes, the whole axis where that is the axis or more or where the boxes cover it."""
import numpy as np
import pytest
import warp as wp

from lbib.box import BBOX_SIZE, MARGIN, bbox_slots
from lbib.fluid.indexing import division_factor
from lbib.fluid.region import union_test
from region_fixtures import region_mask

N = (14, 17, 19)


@pytest.mark.parametrize("x_periodic", [False, True])
def test_the_union_test_holds_every_region_and_nothing_beyond_its_box(x_periodic):
    kernel = _kernel(x_periodic)
    rng = np.random.default_rng(7 if x_periodic else 3)
    cases = 0
    for trial in range(40):
        p = int(rng.integers(2, 5))
        box = tuple(int(v) for v in rng.integers(6, 13, size=3))
        if trial % 10 == 9:
            box = (box[0], N[1] - 1, box[2])  # the regions cover y (box + 2 >= n)
        # a cluster (unwrapped: across the seams, beyond the lattice), a few far apart
        spread = 12 if trial % 4 == 3 else 3
        lo = rng.integers(-6, 20, size=3) + rng.integers(0, spread, size=(p, 3))
        if not x_periodic:
            lo[:, 0] = rng.integers(MARGIN, N[0] - 6, size=p)
        ext = rng.integers(0, np.array(box) - 2 * MARGIN + 1, size=(p, 3))
        bb = np.concatenate([lo, lo + ext], axis=1).ravel()
        union = np.concatenate([lo.min(axis=0), (lo + ext).max(axis=0)])
        bbox = np.concatenate([bb, union]).astype(np.int32)
        assert bbox.size == BBOX_SIZE * bbox_slots(p)
        got = _union_mask(kernel, bbox, p, box)
        regions = np.zeros(N, dtype=bool)
        for m in range(p):
            regions |= region_mask(N, box, not x_periodic, bbox, m)
        assert not (regions & ~got).any(), f"trial {trial}: a region node outside the union"
        assert np.array_equal(got, _union_box(union, box, x_periodic)), f"trial {trial}"
        cases += int(0 < got.sum() < got.size)
    assert cases >= 20  # most trials leave part of the lattice outside the union


def _union_box(union, box, x_periodic) -> np.ndarray:
    axes = []
    for a in range(3):
        on = np.zeros(N[a], dtype=bool)
        size = union[a + 3] - union[a] + 1 + 2 * MARGIN + 2
        if box[a] + 2 >= N[a] or size >= N[a]:
            on[:] = True
        else:
            idx = np.arange(union[a] - MARGIN - 1, union[a] - MARGIN - 1 + size)
            if a == 0 and not x_periodic:
                idx = idx[(idx >= 0) & (idx < N[a])]
            on[idx % N[a]] = True
        axes.append(on)
    return axes[0][:, None, None] & axes[1][None, :, None] & axes[2][None, None, :]


def _union_mask(kernel, bbox, p, box) -> np.ndarray:
    out = wp.zeros(int(np.prod(N)), dtype=wp.int32, device="cpu")
    wp.launch(kernel, dim=out.shape[0], inputs=[wp.array(bbox, dtype=wp.int32, device="cpu"), p,
              wp.vec3i(*N), wp.vec3d(*(division_factor(n) for n in N)), wp.vec3i(*box), out], device="cpu")
    return out.numpy().reshape(N).astype(bool)


_KERNELS = {}


def _kernel(x_periodic):
    if x_periodic not in _KERNELS:
        in_union = union_test(x_periodic)

        def mark(bbox: wp.array(dtype=wp.int32), u: int, n: wp.vec3i, inv: wp.vec3d, box: wp.vec3i,
                 out: wp.array(dtype=wp.int32)):
            c = wp.tid()
            k = c % n[2]
            j = (c // n[2]) % n[1]
            i = c // (n[1] * n[2])
            out[c] = in_union(bbox, u, i, j, k, n[0], n[1], n[2], inv[2], inv[1], inv[0], box)

        _KERNELS[x_periodic] = wp.kernel(mark, enable_backward=False, module="unique",
                                         name=f"union_mark_{int(x_periodic)}")
    return _KERNELS[x_periodic]
