"""Mobility tests: Stokes drag, Oseen pair values, Blake no-slip, reciprocity, self-mobility
limits, far-field limit, two-wall mirror symmetry, and kernel vs dense reference on every device."""
import math

import numpy as np
import pytest
import warp as wp

from mobility_fixtures import kernel_velocities

from bead_model.mobility import Blake, Oseen, Wall, channel_walls, lower_wall, upper_wall

A = 0.5
ETA = 1.3  # not 1, so that a missing eta would show


def test_stokes_drag_one_bead(device):
    """A single bead in unbounded fluid moves with F / (6 pi eta a)."""
    F = np.array([[0.3, -1.0, 2.0]])
    u = kernel_velocities(Oseen(A, ETA), np.array([[1.0, 2.0, 3.0]]), F, device)
    np.testing.assert_allclose(u, F / (6 * math.pi * ETA * A), rtol=1e-14)


@pytest.mark.parametrize("r", [2.0, 5.0, 17.0])
def test_oseen_pair_sedimentation(device, r):
    """Two equal beads under the same force: one above the other (separation parallel to F) move
    with F (1/(6 pi eta a) + 1/(4 pi eta r)); side by side (perpendicular) with
    F (1/(6 pi eta a) + 1/(8 pi eta r)); in both cases along F only."""
    mob = Oseen(A, ETA)
    F = np.array([[0.0, -0.7, 0.0], [0.0, -0.7, 0.0]])
    above = np.array([[1.0, 0.0, 0.0], [1.0, r, 0.0]])
    side = np.array([[1.0, 0.0, 0.0], [1.0 + r, 0.0, 0.0]])
    u_par = kernel_velocities(mob, above, F, device)
    u_perp = kernel_velocities(mob, side, F, device)
    mu0 = 1 / (6 * math.pi * ETA * A)
    np.testing.assert_allclose(u_par, F * (mu0 + 1 / (4 * math.pi * ETA * r)), rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(u_perp, F * (mu0 + 1 / (8 * math.pi * ETA * r)), rtol=1e-13, atol=1e-16)


def _random_beads(rng, n, d):
    """n beads inside |x| < d - 1, at least 1 apart (so nothing is singular)."""
    pts = []
    while len(pts) < n:
        q = rng.uniform([-d + 1.0, -6.0, -6.0], [d - 1.0, 6.0, 6.0])
        if all(np.linalg.norm(q - p) > 1.0 for p in pts):
            pts.append(q)
    return np.array(pts)


MOBILITIES = {
    "oseen": lambda: Oseen(A, ETA),
    "lower": lambda: Blake(A, ETA, lower_wall(5.0)),
    "upper": lambda: Blake(A, ETA, upper_wall(5.0)),
    "channel": lambda: Blake(A, ETA, channel_walls(5.0)),
}


@pytest.mark.parametrize("name", sorted(MOBILITIES))
def test_kernel_matches_dense(device, name):
    """The matrix-free Warp kernel gives M F with M the independent numpy dense matrix
    (float64 to round-off; float32 to single precision)."""
    rng = np.random.default_rng(7)
    mob = MOBILITIES[name]()
    p = _random_beads(rng, 23, 5.0)
    F = rng.normal(size=p.shape)
    ref = (mob.dense(p) @ F.ravel()).reshape(-1, 3)
    u = kernel_velocities(mob, p, F, device)
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    u32 = kernel_velocities(mob, p, F, device, vec=wp.vec3f)
    np.testing.assert_allclose(u32, ref, rtol=0, atol=2e-5 * np.abs(ref).max())
    # the source sum shared by 5 threads per target (atomic adds; the GPU default path)
    mob.split = 5
    u_split = kernel_velocities(mob, p, F, device)
    np.testing.assert_allclose(u_split, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


CAPSULE_MOBILITIES = {
    "oseen": lambda: Oseen(0.3, ETA),
    "lower": lambda: Blake(0.3, ETA, lower_wall(40.0)),
    "channel": lambda: Blake(0.3, ETA, channel_walls(40.0)),
}


@pytest.mark.gpu
@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("name", sorted(CAPSULE_MOBILITIES))
def test_cuda_kernel_matches_cpu_on_the_capsule_mesh(name, gpu_device="cuda:0"):
    """On the N = 642 capsule mesh (many thread blocks; the GPU's default path splits each source
    sum over threads) the cuda:0 kernel gives the CPU kernel's velocities (the CPU kernel is checked
    against the dense matrix above): float64 to round-off, float32 to single precision."""
    from bead_model.particles import build_capsule

    rng = np.random.default_rng(11)
    mob = CAPSULE_MOBILITIES[name]()
    p = build_capsule(642, 1.0).reference_positions + np.array([20.0, 0.0, 0.0])
    F = rng.normal(size=p.shape)
    ref = kernel_velocities(mob, p, F, "cpu")
    scale = np.abs(ref).max()
    u64 = kernel_velocities(mob, p, F, gpu_device)
    np.testing.assert_allclose(u64, ref, rtol=0, atol=1e-12 * scale)
    u32 = kernel_velocities(mob, p, F, gpu_device, vec=wp.vec3f)
    np.testing.assert_allclose(u32, ref, rtol=0, atol=1e-4 * scale)


@pytest.mark.parametrize("name", sorted(MOBILITIES))
def test_reciprocity(name):
    """Lorentz reciprocity: M_ij = M_ji^T, i.e. the (3N x 3N) matrix is symmetric, for random
    configurations with no, one (either side) and two walls."""
    rng = np.random.default_rng(11)
    mob = MOBILITIES[name]()
    for _ in range(3):
        M = mob.dense(_random_beads(rng, 9, 5.0))
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())


@pytest.mark.parametrize("wall", [Wall(-4.0, 1), Wall(3.0, -1), Wall(0.0, 1)])
def test_blake_no_slip_on_wall(wall):
    """The flow of a point force (any direction) near a wall vanishes at every point of the wall
    plane, while the unbounded Oseen flow does not."""
    rng = np.random.default_rng(3)
    mob = Blake(A, ETA, wall)
    sig = wall.fluid_side
    src = np.column_stack([wall.position + sig * rng.uniform(0.5, 4.0, 5), rng.normal(size=(5, 2))])
    tgt = np.column_stack([np.full(40, wall.position), rng.uniform(-6, 6, (40, 2))])
    K = mob.field(tgt, src)
    K0 = Oseen(A, ETA).field(tgt, src)
    assert np.abs(K0).max() > 1e-3
    assert np.abs(K).max() < 1e-14 * np.abs(K0).max()


def _printed_paper_blake(t, s, h):
    """The paper's printed single-wall tensor (wall below, fluid at x > x_wall), with the flow
    index y where the wall-normal index belongs (docs/conventions.md §2.1). Used only to show that the
    no-slip test catches that error."""
    R = t - (s - np.array([2 * h, 0, 0]))
    Rm = np.linalg.norm(R)
    d = np.eye(3)
    y = 1
    M = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            G = (d[a, b] + R[a] * R[b] / Rm**2) / (8 * math.pi * Rm)
            D = h**2 * (1 - 2 * d[b, y]) / (4 * math.pi * Rm**3) * (d[a, b] - 3 * R[a] * R[b] / Rm**2)
            SD = h * (1 - 2 * d[b, y]) / (4 * math.pi * Rm**3) * (
                d[a, b] * R[y] - d[a, y] * R[b] + d[b, y] * R[a] - 3 * R[a] * R[b] * R[y] / Rm**2
            )
            M[a, b] = -G + D - SD
    r = t - s
    rm = np.linalg.norm(r)
    return M + (d + np.outer(r, r) / rm**2) / (8 * math.pi * rm)


def test_printed_blake_index_error_is_caught():
    """With y (flow index) in place of x (wall-normal) the point-force flow does not vanish on the
    wall, whereas the derived tensor does: the no-slip test discriminates the two."""
    s = np.array([-3.0, 0.4, -0.2])  # 2 above the wall at x = -5
    t = np.array([-5.0, 1.5, 0.7])
    printed = _printed_paper_blake(t, s, 2.0)
    ours = Blake(A, 1.0, lower_wall(5.0)).field(t[None], s[None])[0, :, 0, :]
    assert np.abs(ours).max() < 1e-15
    assert np.abs(printed).max() > 1e-3


@pytest.mark.parametrize("wall", [lower_wall(40.0), upper_wall(40.0)])
def test_blake_self_mobility_leading_order(wall):
    """Self-mobility near one wall: (1 - 9/16 a/h) parallel, (1 - 9/8 a/h) normal, times
    1/(6 pi eta a), to leading order in a/h: (1 - mu/mu0) h/a -> 9/16 and 9/8."""
    mob = Blake(A, ETA, wall)
    mu0 = 1 / (6 * math.pi * ETA * A)
    for h in [5.0, 20.0, 35.0]:
        x = wall.position + wall.fluid_side * h
        M = mob.dense(np.array([[x, 1.0, -2.0]]))
        np.testing.assert_allclose((1 - M[1, 1] / mu0) * h / A, 9 / 16, rtol=1e-12)
        np.testing.assert_allclose((1 - M[2, 2] / mu0) * h / A, 9 / 16, rtol=1e-12)
        np.testing.assert_allclose((1 - M[0, 0] / mu0) * h / A, 9 / 8, rtol=1e-12)
        off = M - np.diag(np.diag(M))
        assert np.abs(off).max() < 1e-15 * mu0  # a wall does not couple x to y, z for one bead


def test_blake_tends_to_oseen_far_from_wall():
    """A pair of beads far from the wall: the wall correction decays ~ 1/h relative to Oseen."""
    p = np.array([[0.0, 0.0, 0.0], [1.5, 2.0, -1.0]])
    M0 = Oseen(A, ETA).dense(p)
    errs = []
    for L in [1e2, 1e3, 1e4]:
        M = Blake(A, ETA, Wall(-L, 1)).dense(p)
        errs.append(np.abs(M - M0).max() / np.abs(M0).max())
    assert errs[0] < 0.05 and errs[2] < 1e-3
    np.testing.assert_allclose(errs[0] / errs[1], 10.0, rtol=0.1)
    np.testing.assert_allclose(errs[1] / errs[2], 10.0, rtol=0.02)


def test_two_wall_mirror_symmetry():
    """Channel mobility is symmetric under the mirror x -> -x: with P = diag(-1, 1, 1) per bead,
    M(P r) = P M(r) P. A single wall is not (its mirror image is the other wall)."""
    rng = np.random.default_rng(5)
    p = _random_beads(rng, 8, 5.0)
    q = p * np.array([-1.0, 1.0, 1.0])
    P = np.kron(np.eye(len(p)), np.diag([-1.0, 1.0, 1.0]))
    mob = Blake(A, ETA, channel_walls(5.0))
    np.testing.assert_allclose(mob.dense(q), P @ mob.dense(p) @ P, rtol=0, atol=1e-15)
    lower, upper = Blake(A, ETA, lower_wall(5.0)), Blake(A, ETA, upper_wall(5.0))
    np.testing.assert_allclose(upper.dense(q), P @ lower.dense(p) @ P, rtol=0, atol=1e-15)
    assert np.abs(lower.dense(q) - P @ lower.dense(p) @ P).max() > 1e-4


def test_two_walls_are_superposition():
    """Channel = Oseen + (lower - Oseen) + (upper - Oseen), and at the centre both walls slow a
    bead equally: the parallel self-mobility is below the one-wall value."""
    rng = np.random.default_rng(9)
    p = _random_beads(rng, 6, 5.0)
    o, lo, up, ch = (Oseen(A, ETA).dense(p), Blake(A, ETA, lower_wall(5.0)).dense(p),
                     Blake(A, ETA, upper_wall(5.0)).dense(p), Blake(A, ETA, channel_walls(5.0)).dense(p))
    np.testing.assert_allclose(ch, lo + up - o, rtol=0, atol=1e-15)
    c = np.zeros((1, 3))
    assert Blake(A, ETA, channel_walls(5.0)).dense(c)[1, 1] < Blake(A, ETA, lower_wall(5.0)).dense(c)[1, 1]


def test_unbounded_touches_no_wall_code(monkeypatch):
    """An Oseen mobility never launches the wall kernel nor builds wall arrays."""
    import bead_model.mobility as mm

    def boom(*a, **k):
        raise AssertionError("wall code used by an unbounded mobility")

    monkeypatch.setattr(mm, "eval_blake_velocities", boom)
    monkeypatch.setattr(mm.Blake, "wall_arrays", boom)
    p = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    u = kernel_velocities(Oseen(A, ETA), p, np.ones((2, 3)), "cpu")
    assert np.all(np.isfinite(u))


def test_bad_input_raises():
    with pytest.raises(ValueError, match="a must be"):
        Oseen(-1.0)
    with pytest.raises(ValueError, match="eta"):
        Oseen(0.5, eta=0.0)
    with pytest.raises(ValueError, match="walls"):
        Blake(0.5, 1.0, [])
    with pytest.raises(ValueError, match="split"):
        Oseen(0.5, split=0)
    with pytest.raises(ValueError, match="fluid_side"):
        Wall(1.0, 0)
    with pytest.raises(ValueError, match="side"):
        Blake.one_wall(0.5, 1.0, 10.0, side="left")
    with pytest.raises(ValueError, match="not in the fluid"):
        Blake(0.5, 1.0, lower_wall(5.0)).dense(np.array([[-6.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="overlaps"):
        Blake(0.5, 1.0, upper_wall(5.0)).dense(np.array([[4.7, 0.0, 0.0]]))
    x = wp.zeros(3, dtype=wp.vec3d, device="cpu")
    with pytest.raises(ValueError, match="same shape"):
        Oseen(0.5).velocities(x, wp.zeros(2, dtype=wp.vec3d, device="cpu"), x)
    with pytest.raises(ValueError, match="dtype"):
        Oseen(0.5).velocities(x, wp.zeros(3, dtype=wp.vec3f, device="cpu"), x)


# --------------------------------------------------------------------------------------------
# A spherical shell of Oseen beads behaves as a rigid sphere of the shell's radius
# --------------------------------------------------------------------------------------------
def _shell_velocity(mob, x, total_force, device="cpu"):
    """Mean bead velocity of the shell x (N, 3) under a total force split equally over the beads."""
    n = len(x)
    xw = wp.array(x, dtype=wp.vec3d, device=device)
    fw = wp.array(np.tile(np.asarray(total_force, dtype=np.float64) / n, (n, 1)), dtype=wp.vec3d, device=device)
    u = wp.empty_like(xw)
    mob.velocities(xw, fw, u)
    return u.numpy().mean(axis=0)


def _shell(n, edge):
    from bead_model.particles import build_capsule

    x = build_capsule(n, edge).reference_positions
    R = np.linalg.norm(x, axis=1).mean()
    cell = math.sqrt(4.0 * R**2 / n)  # radius of a disc of the mean cell area
    return x, R, 0.5 * cell


def test_bead_shell_sediments_at_stokes_speed(device):
    """A uniform force density on a sphere drives it at F/(6 pi eta R) (Stokes): the bead shell
    (icosphere meshes N = 162, 642, R = 6.64) does so within 1 %, the error shrinking with N."""
    errs = []
    for n, edge in [(162, 2.0), (642, 1.0)]:
        x, R, a = _shell(n, edge)
        U = _shell_velocity(Oseen(a, ETA), x, [0.0, -1.0, 0.0], device)
        errs.append(abs(-U[1] * 6 * math.pi * ETA * R - 1.0))
        assert abs(U[0]) + abs(U[2]) < 1e-12 * abs(U[1])
    assert errs[1] < errs[0] < 0.01


def test_bead_shell_near_wall_follows_faxen():
    """The same shell near one wall (Blake): its mobility relative to the bulk follows the
    rigid-sphere wall corrections, parallel 1 - 9/16 l + 1/8 l^3 - 45/256 l^4 - 1/16 l^5 (Faxen)
    and normal 1 - 9/8 l + 1/2 l^3 (Lorentz/Brenner), l = R/h, within 0.3 % for h >= 3R, for a wall on
    either side. The l^3 terms (0.5 % and 1.9 % at h = 3R) probe the image flow across the whole
    sphere, beyond the point-particle limit of the self-mobility test."""
    x, R, a = _shell(642, 1.0)
    u_bulk = _shell_velocity(Oseen(a), x, [0.0, 1.0, 0.0])[1]
    for wall, sign in [(Wall(0.0, 1), 1.0), (Wall(0.0, -1), -1.0)]:
        mob = Blake(a, 1.0, wall)
        for hr in [3.0, 5.0, 10.0]:
            xs = x + np.array([sign * hr * R, 0.0, 0.0])
            lam = 1.0 / hr
            par = _shell_velocity(mob, xs, [0.0, 1.0, 0.0])[1] / u_bulk
            nor = _shell_velocity(mob, xs, [1.0, 0.0, 0.0])[0] / u_bulk
            faxen = 1 - 9 / 16 * lam + 1 / 8 * lam**3 - 45 / 256 * lam**4 - 1 / 16 * lam**5
            normal = 1 - 9 / 8 * lam + 1 / 2 * lam**3
            np.testing.assert_allclose(par, faxen, rtol=3e-3)
            np.testing.assert_allclose(nor, normal, rtol=3e-3)
