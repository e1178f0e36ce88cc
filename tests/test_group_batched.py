"""A particle group of copies of one particle (bead_model.batched.group.build_group) evaluates its
members' own terms through the batched terms, one launch per term for all members: its forces are
bitwise the member-by-member group's on the CPU (to 1e-12 on CUDA), its energy the same, and a group
of mixed members (sizes, kinds) or of float32 members keeps the member-by-member path."""
import numpy as np
import pytest
import warp as wp

from bead_model.batched.group import BatchedMemberTerms, batchable_reason, build_group
from bead_model.particles import build_capsule, build_membrane, build_ring, evans_fung_reference
from bead_model.particles.group import ParticleGroup
from bead_model.particles.mesh_file import place_mesh
from bead_model.particles.repulsion import MembraneRepulsion

wp.config.quiet = True

CAPSULES = [  # (G, kappa, k_v, F_g): each member its own moduli and external force
    (0.1, 0.1, 3.0, (0.0, -0.01, 0.0)),
    (0.03, 0.05, 1.0, (0.02, 0.0, 0.01)),
    (0.2, 0.02, 0.5, (0.0, 0.003, -0.02)),
]
CENTERS = [[0.0, 0.0, 0.0], [12.0, 0.0, 0.0], [0.0, 12.0, 1.0]]


def _capsules(device="cpu", n=162, dtype=wp.float64):
    return [build_capsule(n, 1.0, shear_modulus=g, bending=k, volume_modulus=kv, external_force=fg, dtype=dtype,
                          device=device) for g, k, kv, fg in CAPSULES]


def _cells(device="cpu"):
    """Three RBC-like Skalak membranes (Evans-Fung shape, 162 vertices) with their own G_s, C,
    bending, volume and area moduli and external forces."""
    x0, tri = evans_fung_reference(162)
    x = place_mesh(x0, tri, equivalent_radius=4.0)
    params = [(0.01, 10.0, 0.02, 0.3, 0.1, (0.0, 0.01, 0.0)), (0.02, 1.0, 0.05, 1.0, 0.4, (0.01, 0.0, 0.0)),
              (0.005, 30.0, 0.01, 0.1, 0.05, (0.0, 0.0, -0.02))]
    return [build_membrane(x, tri, shear_modulus=g, membrane_law="skalak", skalak_C=c, bending=k, volume_modulus=kv,
                           area_modulus=ka, external_force=fg, device=device) for g, c, k, kv, ka, fg in params]


def _deformed(group, seed=2):
    """The members at CENTERS, each vertex displaced by 0.05 (normal), so every term acts."""
    rng = np.random.default_rng(seed)
    x = group.placed(CENTERS[:len(group.members)])
    return x + 0.05 * rng.standard_normal(x.shape)


def _forces(group, x, device="cpu"):
    xw = wp.array(x, dtype=group.vec_type, device=device)
    f = group.zeros_forces()
    group.compute_forces(xw, f)
    return f.numpy().copy()


class _LaunchCount:
    """Counts kernel launches, plain (wp.launch) and replayed recorded ones (wp.Launch.launch)."""

    def __init__(self, monkeypatch):
        self.n = 0
        launch, replay = wp.launch, wp.Launch.launch

        def counted_launch(*a, **k):
            self.n += 0 if k.get("record_cmd") else 1
            return launch(*a, **k)

        def counted_replay(cmd, *a, **k):
            self.n += 1
            return replay(cmd, *a, **k)

        monkeypatch.setattr(wp, "launch", counted_launch)
        monkeypatch.setattr(wp.Launch, "launch", counted_replay)


@pytest.mark.parametrize("members", [_capsules, _cells], ids=["capsules", "skalak_cells"])
def test_batched_forces_equal_the_member_by_member_group_bitwise(members):
    """Three members with different moduli and external forces, deformed: the batched group's forces
    are bit for bit the member-by-member group's, and every member's own; the energies agree."""
    parts = members()
    batched, loop = build_group(parts), ParticleGroup(parts)
    assert isinstance(batched.member_terms, BatchedMemberTerms) and loop.member_terms is None
    x = _deformed(loop)
    f = _forces(batched, x)
    assert np.array_equal(f, _forces(loop, x))
    for m, s in zip(parts, loop.slices()):
        own = wp.zeros(m.n_vertices, dtype=wp.vec3d)
        m.compute_forces(wp.array(x[s], dtype=wp.vec3d), own)
        assert np.array_equal(f[s], own.numpy())
    assert batched.energy(x) == loop.energy(x) == sum(m.energy(x[s]) for m, s in zip(parts, loop.slices()))
    # again on the same arrays: the constraint sums start from zero each call
    assert np.array_equal(_forces(batched, x), f)


def test_the_interactions_follow_the_batched_terms():
    """Two capsules pressed together with the membrane repulsion: the batched group's forces (own
    terms, then the repulsion) are bitwise the member-by-member group's."""
    parts = _capsules()[:2]
    off = [0, 162, 324]
    batched = build_group(parts, [MembraneRepulsion(off, 1.0, 1.0, wp.float64, "cpu")])
    loop = ParticleGroup(parts, [MembraneRepulsion(off, 1.0, 1.0, wp.float64, "cpu")])
    x = batched.placed([[0.0, 0.0, 0.0], [2.0 * parts[0].radius + 0.5, 0.0, 0.0]])
    assert len(batched.interactions[0].pairs(x)[0]) > 0
    assert np.array_equal(_forces(batched, x), _forces(loop, x))


def test_one_launch_per_term_for_all_members(monkeypatch):
    """The homogeneous group launches each term once for the three members (a constraint twice: its
    sum, its force), the member-by-member group three times as often: 5 against 15 launches for
    neo-Hookean, bending, volume and the external force."""
    parts = _capsules()
    batched, loop = build_group(parts), ParticleGroup(parts)
    x = _deformed(loop)
    _forces(batched, x)
    _forces(loop, x)  # the first call records the member-by-member launches
    per_term = {"neo_hookean": 1, "dihedral_bending": 1, "volume": 2, "external_force": 1}
    assert parts[0].term_names == list(per_term)
    count = _LaunchCount(monkeypatch)
    _forces(batched, x)
    assert count.n == sum(per_term.values()) == 5
    count.n = 0
    _forces(loop, x)
    assert count.n == len(parts) * 5


def test_mixed_groups_keep_the_member_by_member_path():
    """162 + 642 capsules, a capsule and a ring, float32 copies: no batched terms (the reason named),
    and the group's forces are each member's own, bitwise."""
    mixed = [
        (_capsules()[0], build_capsule(642, 1.0, shear_modulus=0.05, bending=0.02, volume_modulus=1.0)),
        (_capsules()[1], build_ring(16, 2.5, spring_k=0.175, bending=6.0, external_force=(0.0, -0.1, 0.0))),
    ]
    for parts in mixed:
        assert "member 1 is a" in batchable_reason(list(parts))
        group = build_group(list(parts))
        assert group.member_terms is None
        x = _deformed(group)
        f = _forces(group, x)
        for m, s in zip(parts, group.slices()):
            own = wp.zeros(m.n_vertices, dtype=wp.vec3d)
            m.compute_forces(wp.array(x[s], dtype=wp.vec3d), own)
            assert np.array_equal(f[s], own.numpy())
    singles = _capsules(dtype=wp.float32)
    assert "float64" in batchable_reason(singles)
    group = build_group(singles)
    assert group.member_terms is None and group.dtype == wp.float32
    x = _deformed(group)
    assert np.array_equal(_forces(group, x), _forces(ParticleGroup(singles), x))


def test_member_terms_of_another_size_are_refused():
    parts = _capsules()
    with pytest.raises(ValueError, match="member_terms are built for 324 vertices"):
        ParticleGroup(parts, member_terms=BatchedMemberTerms(parts[:2]))
    with pytest.raises(ValueError, match="member 1 is a capsule of 642 vertices"):
        BatchedMemberTerms([parts[0], build_capsule(642, 1.0, shear_modulus=0.1)])


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("members", [_capsules, _cells], ids=["capsules", "skalak_cells"])
def test_cuda_batched_forces_equal_the_member_by_member_group(members):
    """On CUDA (atomic sums in any order) the two paths agree to 1e-12 of the largest force."""
    parts = members("cuda:0")
    batched, loop = build_group(parts), ParticleGroup(parts)
    assert isinstance(batched.member_terms, BatchedMemberTerms)
    x = _deformed(loop)
    fb, fl = _forces(batched, x, "cuda:0"), _forces(loop, x, "cuda:0")
    np.testing.assert_allclose(fb, fl, rtol=0, atol=1e-12 * np.abs(fl).max())
