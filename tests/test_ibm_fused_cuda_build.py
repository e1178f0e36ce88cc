"""The CUDA-only forms of the fused IBM kernels build for sm_90 (H100/H200), also without a GPU.

K1, K2, K4 and the start-of-step bounding box of :mod:`lbib.ibm.fused` reduce over thread blocks
on CUDA (block tiles of :data:`lbib.ibm.fused.BLOCK` threads), and K2 (``coop``: one block per node
column, a block scan) and K4 (``split``: one thread per x plane of a vertex's stencil) have forms
that only run there. CI has no GPU, so without this file a mistake in those forms would first show
on a GPU.
Warp compiles CUDA through NVRTC without a driver: every such kernel is built here for sm_90 with
the argument types the CPU launches of tests/test_ibm_fused.py use, with 32 threads per block
(tile shapes are fixed at compile time). That they compute the same as the reference is checked on
the GPU by tests/test_ibm_fused.py (cuda:0 cases, ``pytest -m gpu``).

The kernels of one particle are built with box 0 built in (the factories' static ``multi``): their
generated CUDA source names the arguments ``vmember`` and ``boxes`` in the parameter list only (no
member lookup, no loop over boxes).
"""
import glob
import os

import pytest
import warp as wp

from lbib.coupled import IBMSolver
from lbib.fluid import IBM_PARTS, FluidSolver
from lbib.fluid.kernels import stream_collide_kernel
from lbib.ibm import fused
from lbib.launch import BBOX_REDUCES, LaunchConfig

from test_ibm_boxes import _solver as _boxes_solver
from test_ibm_fused import _scene


def _nvrtc_archs():
    wp.init()
    rt = wp._src.context.runtime
    return set(getattr(rt, "nvrtc_supported_archs", None) or ())


def _overload_like(src, dst):
    """Concrete overloads of ``dst`` with the argument types of each overload of ``src``."""
    for ov in src.overloads.values():
        wp.overload(dst, {a.label: a.type for a in ov.adj.args})


def _build_sm90(kernel, block_dim: int, tmp_path) -> str:
    """Build ``kernel``'s module for sm_90 with ``block_dim`` threads per block (tile shapes are
    fixed at build time) and assert that the binaries were written; the module's options are restored.
    Returns the module's generated CUDA source."""
    opts = kernel.module.options
    had, old = "block_dim" in opts, opts.get("block_dim")
    opts["block_dim"] = block_dim
    try:
        paths = wp.compile_aot_module(kernel.module, arch=90, module_dir=str(tmp_path / kernel.key))
    finally:
        if had:
            opts["block_dim"] = old
        else:
            del opts["block_dim"]
    assert paths and all(p.exists() and p.stat().st_size > 0 for p in paths), kernel.key
    (source,) = glob.glob(os.path.join(str(tmp_path / kernel.key), "*.cu"))
    with open(source) as fh:
        return fh.read()


def _one_particle_form(source: str) -> bool:
    """Whether a fused kernel's generated source (one entry point per overload) has the one-particle
    form: its arguments ``vmember`` (each vertex's particle) and ``boxes`` appear in parameter lists
    and nowhere else."""
    uses = [source.count(name) - source.count(decl + " " + name)
            for decl, name in (("wp::array_t<wp::int32>", "var_vmember"), ("wp::int32", "var_boxes"))]
    assert source.count("var_vmember") > 0
    return uses == [0, 0]


def _stepped_solver(case, overlap=False):
    """The IBMSolver of one scene of tests/test_ibm_fused.py after two CPU steps (which create the
    CPU forms' concrete overloads and record the launches; an overlapped step with the bulk
    launch in its CUDA form, without the CPU's early exit)."""
    model, cap, kw, x0, u0, _ = _scene("cpu", case)
    fs = FluidSolver(model)
    s = IBMSolver(fs, cap, launch=LaunchConfig(fused=True, overlap=overlap, bulk_early_exit=False), **kw)
    a, b = s.state_pair(x0)
    fs.init_equilibrium(a.fluid, u=u0)
    s.run(a, b, 2)
    return s


def _cpu_and_cuda_forms(case):
    """(CPU form, CUDA form) of K1, K2, K4 of one scene of tests/test_ibm_fused.py (one particle:
    the factories' one-particle forms, ``multi`` False, and the default per-vertex bounding box)."""
    s = _stepped_solver(case)
    st = s._fused
    assert not st.multi and st.bbox_reduce == "atomic"
    law, dih, vol, area = st.flags_terms
    interior = s.marker is not None
    k1 = fused.prep_kernel(law, dih, vol, area, interior, s.kernel, False, False)
    return [(k1, k1),
            (fused.finish_kernel(s.kernel, vol, area, st.has_ext, interior, False, False, False, False),
             fused.finish_kernel(s.kernel, vol, area, st.has_ext, interior, True, False, False, False)),
            (fused.move_kernel(s.kernel, False, False, False, "atomic"),
             fused.move_kernel(s.kernel, True, False, False, "atomic"))]


@pytest.mark.skipif(90 not in _nvrtc_archs(), reason="this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2", "onewall_interior_f64", "skalak_surface",
                                  "rbc_interior"])
def test_cuda_forms_of_the_fused_kernels_build(case, tmp_path):
    """K1 (neo-Hookean or, in the Skalak cases, the Skalak law), K2 and K4 in their CUDA forms, and
    K4 in its one-thread-per-vertex form, each in its one-particle form."""
    forms = _cpu_and_cuda_forms(case)
    law = {"skalak_surface": "skalak", "rbc_interior": "skalak"}.get(case, "neo_hookean")
    assert forms[0][0].key.startswith("ibm_prep_" + law), forms[0][0].key
    for cpu_form, cuda_form in forms:
        if cuda_form is not cpu_form:
            _overload_like(cpu_form, cuda_form)
        assert cuda_form.overloads, cuda_form.key
        assert _one_particle_form(_build_sm90(cuda_form, fused.BLOCK, tmp_path)), cuda_form.key
    k4 = forms[2][0]
    assert k4.key == "ibm_interp_advect" and k4.overloads
    assert _one_particle_form(_build_sm90(k4, fused.BLOCK, tmp_path))


@pytest.mark.skipif(90 not in _nvrtc_archs(), reason="this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2"])
def test_cuda_forms_of_the_overlapped_step_build(case, tmp_path):
    """The overlapped step's kernels (K2 with its motion check in the CUDA form, the fluid kernel's
    bulk and region launches) build for sm_90."""
    s = _stepped_solver(case, overlap=True)
    st = s._fused
    _, dih, vol, area = st.flags_terms
    interior = s.marker is not None
    cpu_k2 = fused.finish_kernel(s.kernel, vol, area, st.has_ext, interior, False, True)
    cuda_k2 = fused.finish_kernel(s.kernel, vol, area, st.has_ext, interior, True, True)
    _overload_like(cpu_k2, cuda_k2)
    plan = next(iter(s._plans.values()))[0]
    fluid_kernels = [plan[2].kernel, plan[-1].kernel]
    assert [k.key.rsplit("_", 1)[-1] for k in fluid_kernels] == ["region", "bulk"]
    assert set(IBM_PARTS) >= {"region", "bulk"} and stream_collide_kernel.cache_info().currsize > 0
    for kernel in [cuda_k2] + fluid_kernels:
        assert kernel.overloads or not kernel.is_generic, kernel.key  # the launches hold concrete overloads
        _build_sm90(kernel, fused.BLOCK if kernel is cuda_k2 else s.launch.block_dim, tmp_path)


@pytest.mark.skipif(90 not in _nvrtc_archs(), reason="this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
@pytest.mark.parametrize("overlap", [False, True])
def test_cuda_forms_of_the_per_particle_boxes_build(overlap, tmp_path):
    """Two capsules with a box each (tests/test_ibm_boxes.py, interior force between walls): K1, K2
    in its CUDA form (the column scan over both boxes' columns; with ``overlap`` each box's motion
    check), K4 in both forms and the fluid kernel of two boxes (the serial launch, or the bulk and
    region launches) build for sm_90; the particle kernels in their several-particle form."""
    s, a, b = _boxes_solver("close_walls_interior_seam", overlap=overlap, bulk_early_exit=False)  # CUDA's bulk
    s.run(a, b, 2)
    assert s._fused.boxes == 2 and s._fused.multi and s.marker is not None
    law, dih, vol, area = s._fused.flags_terms  # the members' terms, K1/K2's own (copies of one capsule)
    assert s._fused.native and law == "neo_hookean"
    k1 = fused.prep_kernel(law, dih, vol, area, True, s.kernel, False, True)
    k2 = (fused.finish_kernel(s.kernel, vol, area, False, True, False, overlap, False, True),
          fused.finish_kernel(s.kernel, vol, area, False, True, True, overlap, False, True))
    k4 = (fused.move_kernel(s.kernel, False, False, True), fused.move_kernel(s.kernel, True, False, True))
    for cpu_form, cuda_form in (k2, k4):
        _overload_like(cpu_form, cuda_form)
    plan = next(iter(s._plans.values()))[0]
    fluid_kernels = [c.kernel for c in plan if c.kernel.key.startswith("stream_collide")]
    want = ["stream_collide_ibm_box_region_2boxes", "stream_collide_ibm_box_bulk_2boxes"] if overlap else \
        ["stream_collide_ibm_box_2boxes"]
    assert [k.key for k in fluid_kernels] == want
    for kernel in [k1, k2[1], k4[0], k4[1]]:
        assert kernel.overloads, kernel.key
        assert not _one_particle_form(_build_sm90(kernel, fused.BLOCK, tmp_path)), kernel.key
    for kernel in fluid_kernels:
        assert kernel.overloads or not kernel.is_generic, kernel.key
        _build_sm90(kernel, s.launch.block_dim, tmp_path)


@pytest.mark.skipif(90 not in _nvrtc_archs(), reason="this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
@pytest.mark.parametrize("multi", [False, True])
def test_the_bounding_box_reductions_build_in_both_modes(multi, tmp_path):
    """K4 in both forms and the start-of-step bounding-box kernel with each ``bbox_reduce``, for one
    capsule and for two (tests/test_ibm_boxes.py), build for sm_90: per vertex (atomics) and per
    block (a tile reduction per particle present in the block); the one-particle kernels in their
    one-particle form, the several-particle ones reading ``vmember``."""
    if multi:
        s, a, b = _boxes_solver("close_walls_interior_seam", overlap=False)
        s.run(a, b, 2)
    else:
        s = _stepped_solver("walls_surface")
    assert s._fused.multi == multi and s._fused.bbox_reduce == "atomic"
    stepped = fused.move_kernel(s.kernel, False, False, multi, "atomic")  # the CPU form the steps ran
    assert stepped.overloads
    keys = set()
    for mode in BBOX_REDUCES:
        kernels = [fused.bbox_kernel(multi, mode)]
        for split in (False, True):
            k4 = fused.move_kernel(s.kernel, split, False, multi, mode)
            if k4 is not stepped:
                _overload_like(stepped, k4)
            kernels.append(k4)
        for kernel in kernels:
            keys.add(kernel.key)
            assert _one_particle_form(_build_sm90(kernel, fused.BLOCK, tmp_path)) == (not multi), kernel.key
    assert keys == {"ibm_bbox", "ibm_bbox_block", "ibm_interp_advect", "ibm_interp_advect_split",
                    "ibm_interp_advect_block_bbox", "ibm_interp_advect_split_block_bbox"}


@pytest.mark.skipif(90 not in _nvrtc_archs(), reason="this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
@pytest.mark.parametrize("case", ["far_periodic_surface", "close_walls_interior_seam"])
def test_cuda_forms_of_the_native_group_terms_build(case, tmp_path):
    """Two copies of one capsule whose terms K1/K2 evaluate (tests/test_ibm_boxes.py, the second
    with other moduli, the Skalak law and an area constraint): K1 (each member's volume and area
    sums reduced per member present in a block) and K2 in its CUDA form (each vertex's member's
    sums and moduli) build for sm_90 in their several-particle form."""
    s, a, b = _boxes_solver(case, varied=True)
    s.run(a, b, 2)
    st = s._fused
    assert st.native and st.multi and st.flags_terms == ("skalak", True, True, True)
    interior = s.marker is not None
    k1 = fused.prep_kernel("skalak", True, True, True, interior, s.kernel, False, True)
    assert k1.key == "ibm_prep_skalak_dihedral_volume_area" + ("_interior_mark" if interior else "")
    cpu_k2 = fused.finish_kernel(s.kernel, True, True, st.has_ext, interior, False, False, False, True)
    cuda_k2 = fused.finish_kernel(s.kernel, True, True, st.has_ext, interior, True, False, False, True)
    _overload_like(cpu_k2, cuda_k2)
    for kernel in (k1, cuda_k2):
        assert kernel.overloads, kernel.key
        assert not _one_particle_form(_build_sm90(kernel, fused.BLOCK, tmp_path)), kernel.key
