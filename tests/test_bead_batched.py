"""The batched bead model: each member of a batch is its single run (bitwise on the CPU, to
round-off on CUDA), members with different parameters, flows and time steps do not interact, and a
stopped member stays where it was while the others run on."""
import numpy as np
import pytest
import warp as wp

from bead_model.batched import BatchedBeadSolver, check_same_particle
from bead_model.flows import PoiseuilleFlow, ShearFlow
from bead_model.mobility import RPY, Blake, Oseen, RPYWall, channel_walls
from bead_model.particles import build_capsule, build_ring
from bead_model.solver import BeadSolver



D = 60.0
CAPSULES = [  # (G, kappa, k_v, k_a, F_g, u0, dt, x_c)
    (0.1, 0.1, 3.0, 1.0, -0.01, 0.05, 0.2, 30.0),
    (0.03, 0.05, 1.0, 0.5, +0.02, -0.2, 0.1, -12.0),
    (0.2, 0.1, 3.0, 2.0, -0.003, 0.5, 0.15, 45.0),
]


def _capsule(G, kappa, kv, ka, fg, device, n=42):
    return build_capsule(n_vertices=n, shear_modulus=G, bending=kappa, volume_modulus=kv, area_modulus=ka,
                         external_force=(0.0, fg, 0.0), dtype=wp.float64, device=device)


def _single(particle, mobility, flow, dt, x_c, steps, integrator, device, every=0):
    s = BeadSolver(particle, mobility, flow, integrator, device=device)
    a, b = s.new_state(offset=(x_c, 0.0, 0.0)), s.new_state(offset=(x_c, 0.0, 0.0))
    done = 0
    while done < steps:  # in chunks of ``every``, as a recorded single run advances
        n = min(every or steps, steps - done)
        res = s.advance(a, b, n, dt)
        a, b = (res, b) if res is a else (res, a)
        done += n
    return a.positions_numpy(), a.time


def _batched(particles, mobility, flows, dts, xcs, steps, integrator, device, chunks=(None,)):
    b = BatchedBeadSolver(particles, mobility, flows, integrator, dts, device=device)
    ref = particles[0].reference_positions
    x0 = np.stack([ref + np.array([x, 0.0, 0.0]) for x in xcs])
    a, c = b.new_state(x0), b.new_state(x0)
    done = 0
    for n in chunks:
        n = steps - done if n is None else n
        res = b.advance(a, c, n)
        a, c = (res, c) if res is a else (res, a)
        done += n
    return b, a


@pytest.mark.parametrize("mob", [Blake(0.2, 1.0, channel_walls(D)), RPYWall(0.4, 1.0, channel_walls(D)), Oseen(0.2)],
                         ids=lambda m: m.name)
@pytest.mark.parametrize("integrator", ["heun", "euler"])
def test_capsule_members_equal_single_runs(mob, integrator):
    """Three capsules with different moduli, forces, flows, time steps and positions: each member's
    positions after 24 steps are bitwise its single run's on the CPU (and its time)."""
    dev, steps = "cpu", 24
    parts = [_capsule(*c[:5], dev) for c in CAPSULES]
    flows = [PoiseuilleFlow(c[5], D) for c in CAPSULES]
    dts, xcs = [c[6] for c in CAPSULES], [c[7] for c in CAPSULES]
    b, st = _batched(parts, mob, flows, dts, xcs, steps, integrator, dev, chunks=(5, 5, 5, 5, None))
    got = st.member_positions()
    for k, c in enumerate(CAPSULES):
        ref, t = _single(_capsule(*c[:5], dev), mob, PoiseuilleFlow(c[5], D), c[6], c[7], steps, integrator, dev, 5)
        assert np.array_equal(got[k], ref), f"member {k} differs from its single run by {np.max(np.abs(got[k] - ref))}"
        assert st.time[k] == t
    # the members did move differently (the test is not comparing copies)
    assert np.max(np.abs(got[0] - got[1] - (xcs[0] - xcs[1]) * np.array([1, 0, 0]))) > 1e-3


def test_skalak_members_equal_single_runs():
    """Skalak capsules with different G_s and C: each member is bitwise its single run on the CPU."""
    dev, steps, mob = "cpu", 12, Oseen(0.2)
    params = [(0.1, 1.0, 0.01), (0.05, 20.0, -0.02)]

    def make(g, c, fg):
        return build_capsule(n_vertices=42, shear_modulus=g, membrane_law="skalak", skalak_C=c, bending=0.05,
                             volume_modulus=1.0, external_force=(0.0, fg, 0.0), device=dev)

    flows = [ShearFlow(0.02), ShearFlow(-0.01)]
    b, st = _batched([make(*p) for p in params], mob, flows, [0.1, 0.1], [0.0, 3.0], steps, "euler", dev)
    got = st.member_positions()
    for k, p in enumerate(params):
        ref, _ = _single(make(*p), mob, flows[k], 0.1, [0.0, 3.0][k], steps, "euler", dev)
        assert np.array_equal(got[k], ref)
    assert np.max(np.abs(got[0] - got[1] + np.array([3.0, 0.0, 0.0]))) > 1e-4


def test_ring_members_equal_single_runs_in_shear():
    """Rings with different spring constants, bending, forces and shear rates (RPY, unbounded)."""
    dev, steps = "cpu", 30
    specs = [(0.175, 6.0, -0.01, 0.01), (0.5, 2.0, 0.03, -0.02)]
    mk = lambda k, kap, fg: build_ring(n_beads=16, bond_length=2.5, spring_k=k, bending=kap,  # noqa: E731
                                       external_force=(0.0, fg, 0.0), dtype=wp.float64, device=dev)
    parts = [mk(*s[:3]) for s in specs]
    flows = [ShearFlow(s[3]) for s in specs]
    _, st = _batched(parts, RPY(0.5), flows, 0.1, [0.0, 5.0], steps, "heun", dev)
    got = st.member_positions()
    for k, s in enumerate(specs):
        ref, _ = _single(mk(*s[:3]), RPY(0.5), ShearFlow(s[3]), 0.1, [0.0, 5.0][k], steps, "heun", dev)
        assert np.array_equal(got[k], ref)


def test_stopped_member_stays_and_others_run_on():
    """Deactivating member 1 freezes its positions exactly; members 0 and 2 equal their single runs."""
    dev, mob = "cpu", Blake(0.2, 1.0, channel_walls(D))
    parts = [_capsule(*c[:5], dev) for c in CAPSULES]
    flows = [PoiseuilleFlow(c[5], D) for c in CAPSULES]
    b = BatchedBeadSolver(parts, mob, flows, "heun", [c[6] for c in CAPSULES], device=dev)
    ref = parts[0].reference_positions
    x0 = np.stack([ref + np.array([c[7], 0.0, 0.0]) for c in CAPSULES])
    a, c2 = b.new_state(x0), b.new_state(x0)
    a = b.advance(a, c2, 6)
    other = c2 if a is not c2 else b.new_state(x0)
    frozen = a.member_positions()[1].copy()
    b.deactivate([1])
    a2 = b.advance(a, other, 10)
    got = a2.member_positions()
    assert np.array_equal(got[1], frozen)
    for k in (0, 2):
        c = CAPSULES[k]
        single, _ = _single(_capsule(*c[:5], dev), mob, PoiseuilleFlow(c[5], D), c[6], c[7], 16, "heun", dev)
        assert np.array_equal(got[k], single)


def test_members_must_share_the_mesh():
    dev = "cpu"
    with pytest.raises(ValueError, match="member 1 is a capsule of 162 vertices"):
        check_same_particle([_capsule(0.1, 0.1, 3, 1, -0.01, dev), _capsule(0.1, 0.1, 3, 1, -0.01, dev, n=162)])
    with pytest.raises(ValueError, match="has terms"):
        p2 = build_capsule(n_vertices=42, shear_modulus=0.1, dtype=wp.float64, device=dev)
        check_same_particle([_capsule(0.1, 0.1, 3, 1, -0.01, dev), p2])
    with pytest.raises(ValueError, match="flows must be of one kind"):
        BatchedBeadSolver([_capsule(0.1, 0.1, 3, 1, -0.01, dev)] * 2, Oseen(0.2),
                          [PoiseuilleFlow(0.1, D), ShearFlow(0.1)], "heun", 0.1, device=dev)


@pytest.mark.gpu
def test_cuda_members_equal_single_runs_to_roundoff():
    """On cuda:0 the batch agrees with each single run to round-off (atomic sums in another order)."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    dev, mob, steps = "cuda:0", Blake(0.2, 1.0, channel_walls(D)), 40
    parts = [_capsule(*c[:5], dev, n=162) for c in CAPSULES]
    flows = [PoiseuilleFlow(c[5], D) for c in CAPSULES]
    _, st = _batched(parts, mob, flows, [c[6] for c in CAPSULES], [c[7] for c in CAPSULES], steps, "heun", dev)
    got = st.member_positions()
    for k, c in enumerate(CAPSULES):
        ref, _ = _single(_capsule(*c[:5], dev, n=162), mob, PoiseuilleFlow(c[5], D), c[6], c[7], steps, "heun", dev)
        moved = np.max(np.abs(ref - (parts[0].reference_positions + [c[7], 0, 0])))
        assert np.max(np.abs(got[k] - ref)) <= 1e-9 * max(1.0, moved) + 1e-12


def test_batched_watch_equals_each_members_own_watch():
    """One watch launch over B members gives, per member, the bits of that member's own launch
    (same threads, same order of additions), and a NaN in one member is counted in its rows only."""
    from bead_model.particles.watchdog import PARTICLE_COLUMNS, ParticleWatchModel, eval_particle_watch
    from validation.running.sims.watchdog import WatchBuffer

    p = _capsule(0.1, 0.1, 3.0, 1.0, -0.01, "cpu")
    model = ParticleWatchModel(p)
    rng = np.random.default_rng(3)
    ref = p.reference_positions
    xs = [ref * s + rng.normal(0.0, 0.05, ref.shape) + [x, 0.0, 0.0] for s, x in ((1.0, 30.0), (1.3, -10.0), (0.8, 5.0))]
    xs[2][7] = np.nan
    batch = WatchBuffer("cpu", [("particle", PARTICLE_COLUMNS)], members=3)
    eval_particle_watch(model, wp.array(np.concatenate(xs), dtype=wp.vec3d), batch.values, 0, members=3)
    together = batch.read_members()
    for x, got in zip(xs, together):
        own = WatchBuffer("cpu", [("particle", PARTICLE_COLUMNS)])
        eval_particle_watch(model, wp.array(x, dtype=wp.vec3d), own.values, 0)
        np.testing.assert_equal(got, own.read())  # NaN == NaN here: the member with the NaN
    assert [w["particle"]["nonfinite_vertices"] for w in together] == [0.0, 0.0, 1.0]
    # the volume column is the enclosed volume: scaled by s^3 (the jitter aside)
    assert together[1]["particle"]["volume"] / together[0]["particle"]["volume"] == pytest.approx(1.3 ** 3, rel=0.05)
    with pytest.raises(ValueError, match="members"):
        eval_particle_watch(model, wp.array(np.concatenate(xs[:2]), dtype=wp.vec3d), batch.values, 0, members=3)


def test_the_batch_benchmark_steps_with_the_integrator_and_pair_precision_asked_for():
    """bench_batch's --integrator and --pair-precision reach the batched solver: the Euler, float32-pair
    batch is that solver, and one of its steps moves each member as the float64 Heun batch's first
    stage does to float32 round-off (an Euler step is Heun's predictor)."""
    from bead_model.bench_batch import _batch
    se, ae, be = _batch(42, 2, "cpu", "euler", "float32")
    sh, ah, bh = _batch(42, 2, "cpu")
    assert (se.integrator, se.mobility.pair_precision) == ("euler", "float32")
    assert (sh.integrator, sh.mobility.pair_precision) == ("heun", "float64")
    x0 = ae.member_positions()
    se.step(ae, be)
    sh.velocity(ah.positions, sh._k1)  # the predictor's velocities at x0
    pred = x0 + 0.1 * sh._k1.numpy().reshape(x0.shape)  # dt = 0.1, the benchmark's
    got = be.member_positions()
    assert np.abs(got - x0).max() > 1e-6
    np.testing.assert_allclose(got, pred, rtol=0, atol=1e-5 * np.abs(pred - x0).max())


def test_kernel_profile_refuses_the_cpu():
    """The per-kernel profile reads CUDA activity timers: on the CPU it names the device and stops."""
    from bead_model.bench_batch import kernel_profile
    with pytest.raises(ValueError, match="device='cpu'"):
        kernel_profile("cpu", 42, 2)


@pytest.mark.gpu
def test_kernel_profile_accounts_for_the_step():
    """The kernels' GPU time per step fits inside the step launched kernel by kernel, the mobility
    product is among them (two per Heun step), and the graph replay is no slower than launches."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    from bead_model.bench_batch import kernel_profile
    prof = kernel_profile("cuda:0", 162, 4, steps=6)
    names = [r["name"] for r in prof["kernels"]]
    assert any("velocit" in n or "mobil" in n or "blake" in n.lower() for n in names), names
    assert 0.0 < prof["kernel_ms"] <= prof["launches_ms"] * 1.05
    assert prof["graph_ms"] <= prof["launches_ms"] * 1.1
