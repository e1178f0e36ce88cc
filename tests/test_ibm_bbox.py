"""The integer bounding boxes of the fused coupled step (lbib.ibm.fused): what the start of a step
(:meth:`FusedStep.reduce_bbox`) and K4 (the next step's box) write is, per particle, exactly
``ceil(min_v X_v,a - o_a)`` and ``floor(max_v X_v,a - o_a)`` of that particle's vertices (node-index
units, ``o`` the lattice origin), computed here in numpy from the positions the step wrote.

Both add the bounds as :attr:`lbib.launch.LaunchConfig.bbox_reduce` says: "atomic", six atomics
per vertex; "block", the bounds reduced over a thread block first, then one atomic min / max per
block, axis and particle present in the block. On the CPU a block is one thread unless Warp's
cooperative CPU blocks are on (``warp.config.enable_cpu_blocks``): the block tests turn them on, so
that the reduction, the loop over the particles of a block and the idle lanes (past the last vertex;
in K4's split form the non-leading threads of a vertex and the lanes past the block's whole vertices)
run on the CPU as on CUDA, in blocks of :data:`lbib.ibm.fused.BLOCK` threads. The groups' members
are smaller than a block: blocks holding several members, members straddling blocks.
"""
import numpy as np
import pytest
import warp as wp

from bead_model.batched.group import build_group
from bead_model.particles.model import build_capsule, build_membrane
from lbib.box import BBOX_SIZE, bbox_slots
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver
from lbib.ibm import fused
from lbib.ibm.delta import KERNEL_WIDTHS
from lbib.launch import BBOX_REDUCES, LaunchConfig, bbox_reduce_for

RESET = 1 << 30
"""|bound| of the reset before a reduction (beyond any lattice): min from +RESET, max from -RESET."""


def _octahedron(r: float):
    """A 6-vertex closed membrane mesh (the smallest member here): vertices +-r e_a, outward triangles."""
    x = np.concatenate([r * np.eye(3), -r * np.eye(3)])
    tri = []
    for sx in (0, 3):
        for sy in (1, 4):
            for sz in (2, 5):
                t = [sx, sy, sz]
                n = np.cross(x[t[1]] - x[t[0]], x[t[2]] - x[t[0]])
                tri.append(t if n @ x[t].sum(axis=0) > 0 else [t[0], t[2], t[1]])
    return x, np.array(tri)


# name: (member sizes (0: the octahedron), delta kernel, walls, centres in the paper frame)
CASES = {
    "one_capsule": ([162], "peskin", "two", [(-7.1, 13.4, 0.3)]),  # near the lower wall, across the z seam
    "three_42_apart": ([42, 42, 42], "roma", "two", [(-6.6, 7.3, 9.8), (0.4, 20.2, 4.1), (5.8, 31.6, 14.7)]),
    # across the y seam (unwrapped y < 0.5: negative node indices), two close together
    "three_42_seam": ([42, 42, 42], "peskin", "none", [(1.2, 0.1, 8.6), (-2.9, 35.7, 9.4), (2.7, 37.3, 8.1)]),
    # several members within one block (5 in vertices 32..63; 3 in 48..63 of the split form), members across blocks
    "mixed_small": ([42, 0, 0, 0, 0, 42], "trilinear", "two",
                    [(-5.0, 6.2, 8.8), (-1.3, 12.7, 4.2), (2.4, 17.1, 12.6), (5.1, 22.3, 6.9), (-4.4, 27.8, 13.3),
                     (3.3, 33.5, 7.7)]),
}


def _solver(device, case, bbox_reduce):
    """The case's float64 lattice (18 x 40 x 18, a y velocity varying along x and z so that the
    particles move and deform) and an IBMSolver over its particle or group (fused step, the bounding
    boxes reduced as ``bbox_reduce`` says)."""
    sizes, delta, walls, centres = CASES[case]
    model = FluidModel(18, 40, 18, 0.9, collision="bgk", walls=walls, force_field=True, dtype=wp.float64,
                       device=device)
    fluid = FluidSolver(model)
    members = [build_capsule(n, 1.0, shear_modulus=0.02, device=device) if n else
               build_membrane(*_octahedron(1.4), shear_modulus=0.02, device=device) for n in sizes]
    particle = members[0] if len(members) == 1 else build_group(members)
    launch = LaunchConfig(fused=True, use_graph=False, bbox_reduce=bbox_reduce)
    ibm = IBMSolver(fluid, particle, delta=delta, launch=launch)
    x0 = particle.reference_positions + np.array(centres[0]) if len(members) == 1 else particle.placed(centres)
    a, b = ibm.state_pair(x0)
    u = np.zeros((model.nx, model.ny, model.nz, 3))
    u[..., 1] = 0.02 * np.cos(np.linspace(0.0, 2.0, model.nx))[:, None, None] * \
        np.cos(np.linspace(0.0, 3.0, model.nz))[None, None, :]
    fluid.init_equilibrium(a.fluid, u=u)
    return ibm, a, b


def _sizes(ibm) -> list:
    return [m.n_vertices for m in ibm.members]


def _exact(ibm, positions: np.ndarray) -> np.ndarray:
    """Per particle ``(ceil min, ceil min, ceil min, floor max, floor max, floor max)`` of the node-index
    positions, flattened as the ``bbox`` buffer holds them; with several particles, the same of all
    their vertices last (the union's slot)."""
    rel = positions - np.array(ibm.geometry.origin)
    out = []
    parts = np.split(rel, np.cumsum(_sizes(ibm))[:-1])
    for part in parts + ([rel] if len(parts) > 1 else []):
        out += list(np.ceil(part.min(axis=0))) + list(np.floor(part.max(axis=0)))
    return np.array(out, dtype=np.int64)


def _reset(ibm, bbox: wp.array) -> None:
    bbox.assign(np.tile(np.array([RESET] * 3 + [-RESET] * 3, dtype=np.int32), bbox_slots(len(ibm.members))))


@pytest.mark.parametrize("bbox_reduce", BBOX_REDUCES)
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_step_writes_each_particles_exact_bounding_box(device, case, bbox_reduce):
    """Four steps, the boxes reduced per vertex or per block: the input state's boxes of every step's
    start and the boxes K4 writes for the next step equal the exact per-particle bounds of the
    positions; the particles moved, and no box is that of another particle (the members' boxes
    differ)."""
    ibm, a, b = _solver(device, case, bbox_reduce)
    several = len(ibm.members) > 1
    assert ibm._fused.bbox_reduce == bbox_reduce_for(bbox_reduce, several, wp.get_device(device).is_cuda)
    assert ibm._fused.multi == several
    x0 = a.positions.numpy().copy()
    for _ in range(4):
        ibm.step(a, b)
        np.testing.assert_array_equal(a.bbox.numpy(), _exact(ibm, a.positions.numpy()))
        np.testing.assert_array_equal(b.bbox.numpy(), _exact(ibm, b.positions.numpy()))
        a, b = b, a
    ibm.check(a)
    assert np.abs(a.positions.numpy() - x0).max() > 0.01
    boxes = a.bbox.numpy().reshape(-1, BBOX_SIZE)[:len(ibm.members)]
    assert len({tuple(bb) for bb in boxes}) == len(boxes)


def _blocks(sizes: list, per_block: int) -> list:
    """The members present in each block of ``per_block`` consecutive vertices."""
    member = np.repeat(np.arange(len(sizes)), sizes)
    return [set(member[i:i + per_block].tolist()) for i in range(0, len(member), per_block)]


@pytest.mark.parametrize("form", ["refresh", "k4", "k4_split"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_block_reductions_give_the_exact_bounding_box(device, case, form, monkeypatch):
    """After a step, the state's boxes reset and reduced again in blocks of BLOCK threads (on the
    CPU with cooperative CPU blocks): by the start-of-step kernel from the positions, or by K4 in its
    one-thread-per-vertex form or its split form (width threads per vertex) from the new positions it
    writes: the exact per-particle bounds. The last block has idle lanes; the groups' blocks hold
    several members and their members straddle blocks (asserted), so a member's box is the min / max
    over blocks of partial reductions (``bbox_reduce="block"``: the kernels' block forms, asserted)."""
    ibm, a, b = _solver(device, case, "block")
    ibm.step(a, b)
    st = ibm._fused
    per_block = fused.BLOCK // KERNEL_WIDTHS[ibm.kernel] if form == "k4_split" else fused.BLOCK
    blocks = _blocks(_sizes(ibm), per_block)
    assert sum(_sizes(ibm)) % per_block != 0  # the last block has idle lanes
    if len(ibm.members) > 1:
        assert max(len(m) for m in blocks) >= (3 if case == "mixed_small" else 2)
        assert any(sum(m in blk for blk in blocks) >= 2 for m in range(len(ibm.members)))
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # no effect on CUDA
    x1 = b.positions.numpy().copy()
    _reset(ibm, b.bbox)
    if form == "refresh":
        assert fused.bbox_kernel(st.multi, "block").key == "ibm_bbox_block"
        st.reduce_bbox(b.positions, b.bbox)
    else:
        k4 = st.move_launch(a, b, first=True, split=form == "k4_split")
        assert k4.kernel.key == "ibm_interp_advect" + ("_split" if form == "k4_split" else "") + "_block_bbox"
        k4.launch()
    x2 = b.positions.numpy()
    np.testing.assert_array_equal(b.bbox.numpy(), _exact(ibm, x2))
    # K4 again wrote the step's positions (to round-off in the split form's order of the planes)
    np.testing.assert_allclose(x2, x1, rtol=0, atol=1e-12)
    if form != "k4_split" and not wp.get_device(device).is_cuda:
        np.testing.assert_array_equal(x2, x1)


@pytest.mark.parametrize("case", ["one_capsule", "mixed_small"])
def test_the_bbox_reduction_does_not_change_the_step(device, case):
    """Three steps with the boxes reduced per block and per vertex from the same state: the same
    boxes, and the same positions and populations (bit for bit on the CPU, where the threads run in
    order; to the round-off of the spreading's float atomics on a GPU)."""
    runs = {}
    for mode in ("atomic", "block"):
        ibm, a, b = _solver(device, case, mode)
        out = ibm.run(a, b, 3)
        runs[mode] = (out.bbox.numpy(), out.positions.numpy(), out.fluid.f.numpy())
    (box_a, x_a, f_a), (box_b, x_b, f_b) = runs["atomic"], runs["block"]
    np.testing.assert_array_equal(box_a, box_b)
    if wp.get_device(device).is_cuda:
        np.testing.assert_allclose(x_a, x_b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(f_a, f_b, rtol=0, atol=1e-12)
    else:
        np.testing.assert_array_equal(x_a, x_b)
        np.testing.assert_array_equal(f_a, f_b)
