"""Verification helpers for force terms: run a term on numpy input, finite differences, rigid motions.

These are used by the test-suite and are handy for checking any new term against its energy.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ._common import NP_TYPES, VEC_TYPES


def forces_numpy(term_or_model, positions) -> np.ndarray:
    """Forces of a term (or of a whole ParticleModel) at numpy ``positions`` (N, 3), as (N, 3) float64.

    The positions are converted to the term's dtype and copied to its device; the kernels run there.
    """
    x = np.asarray(positions, dtype=np.float64)
    vt = VEC_TYPES[term_or_model.dtype]
    xa = wp.array(x.astype(NP_TYPES[term_or_model.dtype]), dtype=vt, device=term_or_model.device)
    fa = wp.zeros(len(x), dtype=vt, device=term_or_model.device)
    if hasattr(term_or_model, "compute_forces"):
        term_or_model.compute_forces(xa, fa)
    else:
        term_or_model.eval_forces(xa, fa)
    return fa.numpy().astype(np.float64)


def directional_derivative_fd(energy, positions, direction, h: float) -> float:
    """Central finite difference ``(E(x + h v) - E(x - h v)) / (2 h)`` of ``energy`` along ``v``.

    Equals ``-F . v`` up to O(h^2) when F = -grad E. ``positions`` and ``direction`` are (N, 3).
    """
    x = np.asarray(positions, dtype=np.float64)
    v = np.asarray(direction, dtype=np.float64)
    return (energy(x + h * v) - energy(x - h * v)) / (2.0 * h)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation matrix (3, 3) float64 (QR of a Gaussian matrix, det = +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def net_force_and_torque(positions, forces) -> tuple[np.ndarray, np.ndarray]:
    """``(sum_i F_i, sum_i (x_i - x_c) x F_i)`` as two (3,) float64 arrays."""
    x = np.asarray(positions, dtype=np.float64)
    f = np.asarray(forces, dtype=np.float64)
    return f.sum(axis=0), np.cross(x - x.mean(axis=0), f).sum(axis=0)


def gradient_check(term, positions, rng: np.random.Generator, steps=(4e-2, 2e-2, 1e-2), n_directions: int = 4):
    """Compare a term's kernel force with central differences of its host energy.

    For ``n_directions`` random unit directions v (unit Frobenius norm over all N x 3 entries),
    the error ``|FD_h(E; v) + F . v| / |F|`` is computed for each step h, where |F| is the Frobenius
    norm of the force. Returns a (len(steps),) float64 array: the worst error over the directions
    for each h. For F = -grad E the error falls as h^2 (ratio 4 per halving of h).
    """
    x = np.asarray(positions, dtype=np.float64)
    f = forces_numpy(term, x)
    scale = np.linalg.norm(f)
    if scale == 0.0:
        raise ValueError("gradient_check: the force vanishes at these positions; deform them first")
    errs = np.zeros(len(steps))
    for _ in range(n_directions):
        v = rng.standard_normal(x.shape)
        v /= np.linalg.norm(v)
        exact = -np.sum(f * v)
        for k, h in enumerate(steps):
            fd = directional_derivative_fd(term.energy, x, v, h)
            errs[k] = max(errs[k], abs(fd - exact) / scale)
    return errs
