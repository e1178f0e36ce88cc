"""Linear stability of the bead dynamics, from matrix-free products only (no dense 3N x 3N matrix):

- :func:`smallest_mobility_eigenvalue`: the smallest eigenvalue of the mobility matrix M at a shape
  (Lanczos). Overdamped bead dynamics dissipates energy, dE/dt = -F.M.F <= 0, only when M is
  positive definite; a negative value proves it indefinite (beads too large for their spacing).
- :func:`explicit_step_limit`: the time-step limit 2 / lambda_max(M K) of forward Euler and Heun
  for the dynamics dx/dt = M F(x) linearised about a shape, K = -dF/dx the particle's stiffness
  (power iteration).

Both run on a Warp device (default the CPU; a particle's own device for ``explicit_step_limit``'s
forces) with the Warp mobility product of :mod:`bead_model.mobility` and a particle's
``compute_forces`` (:mod:`bead_model.particles`); positions are ``(N, 3)`` float64 in the
bead-model's length unit. On a GPU the O(N^2) products take a fraction of a millisecond instead of
tens of milliseconds, which is what a campaign's preflight of many distinct scenes costs.
"""
from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["explicit_step_limit", "smallest_eigenvalues", "smallest_mobility_eigenvalue", "step_limits"]


def explicit_step_limit(mobility, particle, positions: np.ndarray, iterations: int = 100,
                        tol: float = 1e-5, device=None) -> float:
    """The explicit time-step limit 2 / lambda_max of the linearised bead dynamics
    dx/dt = M F(x) about ``positions`` ((N, 3) float64): lambda_max is the largest eigenvalue of
    M K, K = -dF/dx the stiffness of the particle's terms, by power iteration on matrix-free
    products (K v by central differences of the forces, M by the Warp mobility), stopped when the
    estimate changes by less than ``tol`` (relative) or after ``iterations`` products. The estimate
    of lambda_max converges from below, so the limit from above: stop early and it is optimistic.
    Forward Euler and Heun (RK2) are both stable on the negative real axis for dt lambda <= 2.
    ``device``: where the products run (default the particle's device; the particle must be there). [time]"""
    x0 = np.asarray(positions, dtype=np.float64)
    n = len(x0)
    dev = wp.get_device(device if device is not None else getattr(particle, "device", "cpu"))
    xw = wp.array(x0, dtype=wp.vec3d, device=dev)
    fw = wp.zeros(n, dtype=wp.vec3d, device=dev)
    uw = wp.zeros(n, dtype=wp.vec3d, device=dev)

    def forces(x):
        xw.assign(x[0])
        particle.compute_forces(xw, fw)
        return fw.numpy().copy()[None]

    def mobility_product(x, f):
        xw.assign(x[0])
        fw.assign(f[0])
        mobility.velocities(xw, fw, uw)
        return uw.numpy().copy()[None]

    return float(step_limits(forces, mobility_product, x0[None], iterations, tol)[0])


def step_limits(forces, mobility_product, positions: np.ndarray, iterations: int = 100,
                tol: float = 1e-5) -> np.ndarray:
    """:func:`explicit_step_limit` of B shapes at once, from batched host callables:
    ``forces(X) -> F`` and ``mobility_product(X, F) -> U``, each ``(B, N, 3)`` float64 (member b's
    F or U from its own X and F only; one set of launches for all, e.g. a batch's terms and its
    mobility's member-major product). ``positions`` ``(B, N, 3)``. Each member iterates as the
    single function does (its own start vector, Rayleigh quotient and stopping test; a member that
    has stopped keeps its estimate while the others go on), so a product that is bitwise each
    member's single one gives bitwise the single limits. Returns ``(B,)`` float64 [time]."""
    x0 = np.asarray(positions, dtype=np.float64)
    b, n = x0.shape[0], x0.shape[1]
    # M K is similar to the symmetric M^1/2 K M^1/2 (M symmetric positive definite, K a Hessian):
    # its eigenvalues are real, and the Rayleigh quotient in the K inner product,
    # (K v).(M K v) / (v.K v), is accurate to the square of the eigenvector's error (the plain
    # quotient v.(M K v) / v.v is not a Rayleigh quotient of M K, and stopped 2 % short)
    v0 = np.random.default_rng(12345).standard_normal((n, 3))
    v = [v0.copy() for _ in range(b)]
    lam = np.zeros(b)
    done = np.zeros(b, dtype=bool)
    for _ in range(iterations):
        eps = [1e-6 / np.sqrt(np.mean(vk * vk)) for vk in v]
        up = forces(np.stack([x0[k] + eps[k] * v[k] for k in range(b)]))
        down = forces(np.stack([x0[k] - eps[k] * v[k] for k in range(b)]))
        kv = [-(up[k] - down[k]) / (2.0 * eps[k]) for k in range(b)]
        w = mobility_product(x0, np.stack(kv))
        for k in np.flatnonzero(~done):
            vkv = float(np.sum(v[k] * kv[k]))
            new = float(np.sum(kv[k] * w[k]) / vkv) if vkv > 0 else float(np.sum(w[k] * v[k]) / np.sum(v[k] * v[k]))
            v[k] = w[k] / np.linalg.norm(w[k])
            if abs(new - lam[k]) <= tol * abs(new):
                done[k] = True
            lam[k] = new
        if done.all():
            break
    return np.array([2.0 / x if x > 0 else float("inf") for x in lam])


def smallest_mobility_eigenvalue(mobility, positions: np.ndarray, iterations: int = 80, device="cpu") -> float:
    """Smallest eigenvalue of the 3N x 3N mobility matrix at ``positions`` (N, 3) float64
    [1/(viscosity length)], by Lanczos iteration (full re-orthogonalisation) on the matrix-free
    Warp product ``mobility.velocities``: ``iterations`` products of O(N^2), no dense matrix.

    The extreme Ritz value converges from above, so a negative result proves the matrix indefinite.
    Overdamped bead dynamics is dissipative, dE/dt = -F.M.F <= 0, only when it is positive.
    ``device``: where the products run (Warp device or its name, default the CPU).
    """
    x = np.asarray(positions, dtype=np.float64)
    dev = wp.get_device(device)
    xw = wp.array(x, dtype=wp.vec3d, device=dev)
    fw = wp.zeros(len(x), dtype=wp.vec3d, device=dev)
    vw = wp.zeros(len(x), dtype=wp.vec3d, device=dev)

    def matvec(v):
        fw.assign(v.reshape(-1, 3))
        mobility.velocities(xw, fw, vw)
        return vw.numpy().reshape(1, -1)

    return float(smallest_eigenvalues(matvec, 1, 3 * len(x), iterations)[0])


def smallest_eigenvalues(matvec, members: int, n: int, iterations: int = 80) -> np.ndarray:
    """:func:`smallest_mobility_eigenvalue` of ``members`` symmetric n x n matrices at once, from a
    batched host product ``matvec(V) -> W`` (``(members, n)`` float64 each; member b's W from its
    own V only, e.g. a batch's member-major mobility product). Each member runs the single Lanczos
    (its own start vector, basis, Ritz value and stopping test; a member that has stopped keeps its
    value while the others go on), so bitwise products give bitwise the single values. Returns
    ``(members,)`` float64."""
    b, k = int(members), min(int(iterations), int(n))
    basis = np.zeros((b, k, n))
    alpha, beta = np.zeros((b, k)), np.zeros((b, k))
    q0 = np.random.default_rng(12345).standard_normal(n)
    q0 = q0 / np.linalg.norm(q0)
    q = [q0.copy() for _ in range(b)]
    lam_old, lam = np.full(b, np.inf), np.zeros(b)
    done = np.zeros(b, dtype=bool)
    for j in range(k):
        for m in np.flatnonzero(~done):
            basis[m, j] = q[m]
        w_all = matvec(np.stack(q))
        for m in np.flatnonzero(~done):
            w = w_all[m]
            alpha[m, j] = q[m] @ w
            for _ in range(2):  # full re-orthogonalisation, twice ("twice is enough")
                w = w - basis[m, : j + 1].T @ (basis[m, : j + 1] @ w)
            beta[m, j] = np.linalg.norm(w)
            t = np.diag(alpha[m, : j + 1]) + np.diag(beta[m, :j], 1) + np.diag(beta[m, :j], -1)
            lam[m] = float(np.linalg.eigvalsh(t)[0])
            # converged Ritz value, or an invariant subspace: stop before round-off pollutes the basis
            if abs(lam[m] - lam_old[m]) <= 1e-10 * abs(alpha[m, 0]) or beta[m, j] <= 1e-10 * abs(alpha[m, 0]):
                done[m] = True
                continue
            lam_old[m] = lam[m]
            q[m] = w / beta[m, j]
        if done.all():
            break
    return lam
