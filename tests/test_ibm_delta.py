"""Discrete delta kernels: moment conditions, support, continuity, Warp vs numpy twin."""
import numpy as np
import pytest
import warp as wp

from lbib.ibm.delta import (axis_stencil, axis_stencil_numpy, delta_phi, kernel_id, kernel_width,
                            phi_numpy)

NAMES = ["trilinear", "roma", "peskin"]
SHIFTS = np.linspace(0.0, 1.0, 37)


@pytest.mark.parametrize("name", NAMES)
def test_zeroth_and_first_moments(name):
    # sum_j phi(s - j) = 1 (force conservation) and sum_j (s - j) phi(s - j) = 0 (linear fields
    # interpolated exactly) for every shift s
    j = np.arange(-4, 5)
    for s in SHIFTS:
        w = phi_numpy(name, s - j)
        assert abs(w.sum() - 1.0) < 1e-14
        assert abs(((s - j) * w).sum()) < 1e-14


def test_peskin_even_odd_and_square_sums():
    j = np.arange(-4, 5)
    for s in SHIFTS:
        w = phi_numpy("peskin", s - j)
        assert abs(w[j % 2 == 0].sum() - 0.5) < 1e-14
        assert abs(w[j % 2 == 1].sum() - 0.5) < 1e-14
        assert abs((w ** 2).sum() - 3.0 / 8.0) < 1e-14
        wr = phi_numpy("roma", s - j)
        assert abs((wr ** 2).sum() - 0.5) < 1e-14


@pytest.mark.parametrize("name,half", [("trilinear", 1.0), ("roma", 1.5), ("peskin", 2.0)])
def test_support_continuity_and_positivity(name, half):
    r = np.linspace(-3, 3, 6001)
    w = phi_numpy(name, r)
    assert np.all(w[np.abs(r) >= half] == 0.0)
    assert np.all(w[np.abs(r) < half - 1e-9] > 0.0)
    assert np.max(np.abs(np.diff(w))) < 2e-3  # continuous (step 1e-3, slope <= 1)
    assert np.allclose(w, w[::-1])  # even
    assert kernel_width(name) == int(round(2 * half))


def test_kernel_names_and_bad_input():
    assert kernel_id("2-point") == kernel_id("trilinear") == kernel_id(2) == 0
    assert kernel_id("Roma") == kernel_id(3) == 1
    assert kernel_id("4-point") == 2
    for bad in ("cosine", 5, None, True):
        with pytest.raises(ValueError, match="delta kernel"):
            kernel_id(bad)


@wp.kernel(enable_backward=False)
def _phi_eval(kind: int, r: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = delta_phi(kind, r[i])


@wp.kernel(enable_backward=False)
def _stencil_eval(kind: int, s: wp.array(dtype=wp.float64), n: int, bounded: int,
                  base: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.vec4d)):
    i = wp.tid()
    b, ww = axis_stencil(kind, s[i], n, bounded)
    base[i] = b
    w[i] = ww


@pytest.mark.parametrize("name", NAMES)
def test_warp_matches_numpy(device, name):
    kid = kernel_id(name)
    r = np.linspace(-2.5, 2.5, 1001)
    ra = wp.array(r, dtype=wp.float64, device=device)
    out = wp.zeros(r.size, dtype=wp.float64, device=device)
    wp.launch(_phi_eval, dim=r.size, inputs=[kid, ra, out], device=device)
    np.testing.assert_allclose(out.numpy(), phi_numpy(name, r), atol=1e-15)

    # stencils on a bounded axis of 8 nodes: walls at s = -0.5 and 7.5, points beyond are clamped
    s = np.linspace(-1.0, 8.0, 181)
    sa = wp.array(s, dtype=wp.float64, device=device)
    base = wp.zeros(s.size, dtype=wp.int32, device=device)
    w = wp.zeros(s.size, dtype=wp.vec4d, device=device)
    for bounded in (0, 1):
        wp.launch(_stencil_eval, dim=s.size, inputs=[kid, sa, 8, bounded, base, w], device=device)
        bw, ww = base.numpy(), w.numpy()
        width = kernel_width(name)
        for q in range(s.size):
            idx, wt = axis_stencil_numpy(name, s[q], 8, bool(bounded))
            np.testing.assert_allclose(ww[q, :width], wt, atol=1e-15)
            assert np.all(ww[q, width:] == 0.0)
            assert abs(ww[q].sum() - 1.0) < 1e-14
            nodes = bw[q] + np.arange(4)
            if bounded:
                # no weight on nodes beyond the walls
                assert np.all(ww[q][(nodes < 0) | (nodes >= 8)] == 0.0)
            else:
                np.testing.assert_array_equal(np.mod(nodes[:width], 8), idx)


def test_wall_stencil_properties():
    # inside the fluid away from the wall the stencil is the plain kernel (first moment zero);
    # next to the wall the support is truncated and renormalised (constants still exact)
    for name in NAMES:
        idx, wt = axis_stencil_numpy(name, 3.3, 8, True)
        assert abs(np.dot(idx - 3.3, wt)) < 1e-14
        idx, wt = axis_stencil_numpy(name, -0.2, 8, True)
        assert np.all(idx >= 0) and abs(wt.sum() - 1) < 1e-15 and wt[idx == 0].sum() > 0.4
        # a point beyond the wall is treated as lying on the wall plane
        i1, w1 = axis_stencil_numpy(name, -3.0, 8, True)
        i2, w2 = axis_stencil_numpy(name, -0.5, 8, True)
        np.testing.assert_allclose(w1, w2)
