"""The fused Warp stream-collide kernel against a brute-force numpy reference, one step on random
populations in small non-cubic 3D boxes: checks the index arithmetic (periodic wraps, bounce-back,
moving walls, specular wall), both collision operators and Guo forcing node by node.

The reference is written independently of the kernel: np.roll streaming on unshifted populations,
then explicit wall fixes, then BGK or TRT (even/odd split of f, f^eq and the Guo source).
"""
import numpy as np
import pytest
import warp as wp

from lbib.fluid import FluidModel, FluidSolver
from lbib.lattice import C, MIRROR_X_NP, OPP_NP, W, equilibrium_np


def reference_step(model: FluidModel, f_post: np.ndarray, field: np.ndarray | None):
    """One step on unshifted post-collision populations f_post (19, nx, ny, nz), float64.
    Returns (new post-collision populations, rho, u)."""
    c = C.astype(np.float64)
    walls = model.walls
    uw_lo, uw_hi = model.wall_velocity
    pre = np.empty_like(f_post)
    for q in range(19):
        pre[q] = np.roll(f_post[q], shift=tuple(C[q]), axis=(0, 1, 2))  # f_q(x) <- f*_q(x - c_q)
        if walls != "none" and C[q, 0] == 1:
            pre[q, 0] = f_post[OPP_NP[q], 0] + 6.0 * W[q] * C[q, 1] * uw_lo
        if walls == "two" and C[q, 0] == -1:
            pre[q, -1] = f_post[OPP_NP[q], -1] + 6.0 * W[q] * C[q, 1] * uw_hi
        if walls == "one" and C[q, 0] == -1:
            pre[q, -1] = np.roll(f_post[MIRROR_X_NP[q], -1], shift=(C[q, 1], C[q, 2]), axis=(0, 1))
    rho = pre.sum(axis=0)
    F = np.broadcast_to(np.asarray(model.body_force), rho.shape + (3,)).copy()
    if field is not None:
        F += field
    u = (np.einsum("qa,qijk->ijka", c, pre) + 0.5 * F) / rho[..., None]
    feq = equilibrium_np(rho, u)
    cu = np.einsum("qa,ijka->qijk", c, u)
    cF = np.einsum("qa,ijka->qijk", c, F)
    uF = np.einsum("ijka,ijka->ijk", u, F)
    w = W[:, None, None, None]
    S = w * (3.0 * (cF - uF) + 9.0 * cu * cF)
    if model.collision == "bgk":
        om = model.omega_plus
        post = pre - om * (pre - feq) + (1.0 - 0.5 * om) * S
    else:
        op, om = model.omega_plus, model.omega_minus

        def even(a):
            return 0.5 * (a + a[OPP_NP])

        def odd(a):
            return 0.5 * (a - a[OPP_NP])

        post = (
            pre
            - op * (even(pre) - even(feq))
            - om * (odd(pre) - odd(feq))
            + (1.0 - 0.5 * op) * even(S)
            + (1.0 - 0.5 * om) * odd(S)
        )
    return post, rho, u


CASES = [
    # collision, walls, wall_velocity, body_force, force field
    ("trt", "two", (0.03, -0.05), (1e-4, 2e-4, -3e-4), True),
    ("bgk", "two", (0.04, 0.02), (0.0, 0.0, 0.0), False),
    ("trt", "one", (0.02, 0.0), (0.0, 3e-4, 1e-4), False),
    ("bgk", "one", (0.0, 0.0), (2e-4, 0.0, 0.0), True),
    ("trt", "none", (0.0, 0.0), (0.0, 0.0, 0.0), True),
    ("bgk", "none", (0.0, 0.0), (1e-4, -2e-4, 3e-4), False),
]


@pytest.mark.parametrize("collision,walls,uw,g,has_field", CASES)
def test_kernel_matches_reference_step(device, collision, walls, uw, g, has_field):
    """Every population of every node after three fused steps equals the reference (float64, to
    1e-15 absolute; populations are O(0.1)); rho and u written by the step and by macroscopic()
    equal the reference moments. Box 4 x 3 x 5 so that x, y and z offsets cannot be swapped."""
    nx, ny, nz = 4, 3, 5
    model = FluidModel(nx, ny, nz, 0.7, collision=collision, magic=0.11, walls=walls, wall_velocity=uw,
                       body_force=g, force_field=has_field, dtype=wp.float64, device=device)
    solver = FluidSolver(model)
    a, b = solver.state_pair()
    rng = np.random.default_rng(abs(hash((collision, walls))) % 2**32)
    f0 = W[:, None, None, None] * (1.0 + 0.2 * rng.uniform(-1, 1, (19, nx, ny, nz)))
    field = None
    if has_field:
        field = 1e-3 * rng.standard_normal((nx, ny, nz, 3))
        a.force.assign(field.reshape(-1, 3))
    a.f.assign((f0 - W[:, None, None, None]).reshape(19, -1))
    ref = f0
    for _ in range(3):
        ref, rho_ref, u_ref = reference_step(model, ref, field)
        solver.step(a, b, macroscopic=True)
        a, b = b, a
    got = solver.populations(a)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.rho.numpy().reshape(nx, ny, nz), rho_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a.u.numpy().reshape(nx, ny, nz, 3), u_ref, rtol=0, atol=1e-14)
    fields = solver.fields(a)  # recomputed from the stored post-collision populations
    np.testing.assert_allclose(fields["rho"], rho_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fields["u"], u_ref, rtol=0, atol=1e-14)
    assert ("force" in fields) == has_field
    np.testing.assert_allclose(fields["origin"], model.origin)


def test_kernel_matches_reference_float32(device):
    """The float32 kernel follows the float64 reference to float32 accuracy (shifted storage:
    the absolute error stays ~1e-8 on populations of O(0.05))."""
    nx, ny, nz = 4, 2, 3
    model = FluidModel(nx, ny, nz, 0.9, collision="trt", walls="two", wall_velocity=(0.02, -0.01),
                       body_force=(0.0, 1e-4, 0.0), dtype=wp.float32, device=device)
    solver = FluidSolver(model)
    a, b = solver.state_pair()
    rng = np.random.default_rng(5)
    f0 = W[:, None, None, None] * (1.0 + 0.1 * rng.uniform(-1, 1, (19, nx, ny, nz)))
    a.f.assign((f0 - W[:, None, None, None]).reshape(19, -1).astype(np.float32))
    f0 = solver.populations(a)  # the reference starts from the rounded values
    ref = f0
    for _ in range(3):
        ref, _, _ = reference_step(model, ref, None)
        solver.step(a, b)
        a, b = b, a
    err = np.abs(solver.populations(a) - ref).max()
    assert err < 5e-8, err
    assert err > 0.0  # it really ran in float32
