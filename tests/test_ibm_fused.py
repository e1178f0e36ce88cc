"""The fused coupled step (lbib.ibm.fused: four launches, the force field only in a box around the
particle) against the reference formulation (``LaunchConfig(fused=False)``: every term, the spreading,
the interior and counter forces and the interpolation as separate launches, the whole force field
zeroed and u written everywhere each step).

Both must give the same state to round-off after many steps: populations, the dense force field
of the last step (what the writers read), vertex positions, velocities and forces, the enclosed
nodes. On the CPU the launches run serially in the same order per accumulator, so the two agree
bit for bit; on a GPU float atomics sum in no fixed order (tolerances below).
"""
import numpy as np
import pytest
import warp as wp

from bead_model.particles.model import ParticleModel, build_capsule, build_membrane, build_ring
from lbib.bench_cases import rbc_reference
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver
from lbib.launch import LaunchConfig


def _scene(device, case):
    rng = np.random.default_rng(7)
    if case == "walls_surface":
        model = FluidModel(24, 20, 18, 0.9, collision="bgk", walls="two", body_force=(0.0, 2e-6, 0.0),
                           force_field=True, dtype=wp.float32, device=device)
        cap = build_capsule(162, 1.0, shear_modulus=0.01, bending=0.01, volume_modulus=0.1, area_modulus=0.05,
                            external_force=(0.0, -1e-3, 2e-4), device=device)
        kw = dict(delta="peskin")
        centre = np.array([-6.3, 9.7, 17.2])  # near the lower wall, across the z seam
        steps = 30
    elif case == "periodic_interior_ab2":
        model = FluidModel(16, 16, 16, 0.8, walls="none", force_field=True, dtype=wp.float32, device=device, collision="trt")
        cap = build_capsule(162, 1.0, shear_modulus=0.02, bending=0.005, volume_modulus=0.2, dtype=wp.float32,
                            device=device)
        kw = dict(delta="roma", interior_force=(1e-4, -2e-4, 0.0), advection="ab2")
        centre = np.array([7.6, 0.4, 8.1])  # across the y seam; box covers the whole lattice
        steps = 31
    elif case == "onewall_interior_f64":
        model = FluidModel(20, 36, 34, 1.0, walls="one", wall_velocity=(0.01, 0.0), force_field=True,
                           dtype=wp.float64, device=device, collision="trt")
        cap = build_capsule(162, 1.0, shear_modulus=0.02, volume_modulus=0.3, device=device)
        kw = dict(delta="trilinear", interior_force=(0.0, 3e-4, -1e-4), counter_force=True, max_extent=13.0)
        centre = np.array([2.4, 20.1, 11.3])
        steps = 24
    elif case == "skalak_surface":  # K1 with the Skalak law, the force on the vertices (K2)
        model = FluidModel(18, 18, 16, 0.9, walls="two", force_field=True, dtype=wp.float32, device=device, collision="trt")
        cap = build_capsule(162, 1.0, shear_modulus=0.01, membrane_law="skalak", skalak_C=5.0, bending=0.01,
                            volume_modulus=0.1, area_modulus=0.05, external_force=(2e-4, -1e-3, 0.0), device=device)
        kw = dict(delta="peskin")
        centre = np.array([0.4, 9.2, 8.3])
        steps = 20
    elif case == "rbc_interior":  # the Evans-Fung cell (Skalak, float32 terms), the force on the enclosed nodes
        model = FluidModel(18, 22, 20, 1.0, walls="two", force_field=True, dtype=wp.float64, device=device,
                           collision="trt")
        x, tri, _ = rbc_reference(162)  # R = 2.82: disc diameter 7.9 along y and z, thickness 2.6 along x
        cap = build_membrane(x, tri, shear_modulus=0.01, bending=0.004, volume_modulus=0.2, area_modulus=0.05,
                             membrane_law="skalak", skalak_C=10.0, dtype=wp.float32, device=device)
        kw = dict(delta="roma", interior_force=(1e-4, -3e-4, 2e-4), advection="ab2")
        centre = np.array([-1.3, 10.6, 18.1])  # across the z seam
        steps = 20
    elif case == "ring_fallback":
        model = FluidModel(12, 14, 10, 0.7, walls="two", force_field=True, dtype=wp.float64, device=device, collision="trt")
        cap = build_ring(16, 1.0, spring_k=0.05, bending=0.5, external_force=(0.0, 1e-3, 0.0), device=device)
        kw = dict(delta="peskin", advection="ab2")
        centre = np.array([0.3, 6.9, 5.2])
        steps = 21
    else:
        raise ValueError(case)
    x0 = cap.reference_positions * np.array([1.06, 0.97, 0.98]) + centre
    x0 = x0 + 0.02 * rng.standard_normal(x0.shape)
    u0 = np.zeros((model.nx, 3))
    u0[:, 1] = 0.01 * np.cos(np.linspace(0.0, 2.0, model.nx))
    return model, cap, kw, x0, u0, steps


def _programmatic_edges(s) -> list[bool]:
    """Per programmatic edge of ``s``'s captured graphs (CUDA): does it end at a kernel node built with
    the grid-dependency wait (:meth:`IBMSolver._pdl_functions`)?"""
    from lbib import graph_priority as gp

    if not s.device.is_cuda:
        return []
    pdl, out = s._pdl_functions(), []
    with s.device.context_guard:
        for entry in s._graphs.values():
            for graph in entry[:2]:
                if graph is None:
                    continue
                funcs = {node: func for node, func, _ in gp.kernel_nodes(graph)}
                out += [funcs.get(v) in pdl for u, v, kind in gp.graph_edges(graph)
                        if kind == gp._DEPENDENCY_TYPE_PROGRAMMATIC]
    return out


def _run(device, case, fused, mode, sweep="alternate", overlap=False, region_block=None, region_max_blocks=None,
         pdl=False, chain_pdl=False):
    """``case`` advanced by the coupled step; ``pdl``: programmatic edges into the fluid launch
    (``coupled_pdl``, with the fluid's own ``pdl``); ``region_block`` None: LaunchConfig's default."""
    model, cap, kw, x0, u0, steps = _scene(device, case)
    launch = LaunchConfig(sweep=sweep, pdl=pdl, fused=fused, overlap=overlap, coupled_pdl=pdl, chain_pdl=chain_pdl,
                          region_max_blocks=region_max_blocks,
                          **({} if region_block is None else {"region_block": region_block}))
    fs = FluidSolver(model, launch=launch)
    s = IBMSolver(fs, cap, **kw)
    a, b = s.state_pair(x0)
    fs.init_equilibrium(a.fluid, u=u0)
    if mode == "run":
        out = s.run(a, b, steps)
    else:
        for _ in range(steps):
            s.step(a, b)
            a, b = b, a
        out = a
    s.check(out)
    snap = s.snapshot(out)
    snap["kernels"] = [launch.kernel.key for entry in s._plans.values() for launch in entry[0]
                       if hasattr(launch, "kernel")]
    snap["region_blocks"] = sorted({launch.block_dim for entry in s._plans.values() for launch in entry[0]
                                    if getattr(getattr(launch, "kernel", None), "key", "").endswith("_region")})
    snap["pdl_kernels"] = sorted({c.kernel.key for c in s._recorded_launches() if c.kernel.key.endswith("_pdl")})
    snap["pdl_functions"] = len(s._pdl_functions())
    snap["programmatic"] = _programmatic_edges(s) if pdl or chain_pdl else []
    snap["f"] = out.fluid.f.numpy().astype(np.float64)
    snap["field"] = out.fluid.force.numpy().astype(np.float64)
    if s.marker is not None:
        snap["n_inside"] = s.marker.n_inside()
    return snap


F32_TERMS = ("walls_surface", "periodic_interior_ab2", "skalak_surface", "rbc_interior")
"""Cases whose fluid or particle terms are float32 (a GPU's atomics round to 2e-5)."""


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2", "onewall_interior_f64", "ring_fallback",
                                  "skalak_surface", "rbc_interior"])
@pytest.mark.parametrize("mode", ["run", "step"])
def test_fused_equals_reference(device, case, mode):
    ref = _run(device, case, False, mode)
    new = _run(device, case, True, mode)
    f32 = new["f"].dtype == np.float32 or case in F32_TERMS
    exact = device == "cpu"
    for key in ("positions", "velocities", "forces", "f", "field", "rho", "u"):
        a, b = new[key], ref[key]
        assert a.shape == b.shape, key
        assert np.all(np.isfinite(a)), key
        scale = max(np.abs(b).max(), 1e-300)
        err = np.abs(a - b).max() / scale
        if exact and key not in ("rho", "u"):
            assert err == 0.0, (key, err)
        else:
            # rho, u: the reference keeps the step's u, the fused step re-evaluates it from the
            # stored populations and the field (a different formula, same value)
            assert err < (2e-5 if f32 else 1e-11), (key, err)
    if "inside" in ref:
        np.testing.assert_array_equal(new["inside"], ref["inside"])
        assert new["n_inside"] == ref["n_inside"] == int(new["inside"].sum()) > 0
    # the total force on the fluid equals the sum of the vertex forces (+ interior, - counter)
    assert np.abs(new["field"].sum(axis=0) - ref["field"].sum(axis=0)).max() < 1e-6


@pytest.mark.parametrize("case", ["skalak_surface", "rbc_interior"])
def test_skalak_particles_run_natively_in_the_fused_step(device, case, monkeypatch):
    """A Skalak particle (with bending, volume, area and a surface or interior force) is one the fused
    step carries itself: K1 is the Skalak form, and the particle's own ``compute_forces`` (the path of
    a term K1 does not know) is never called, while the reference step does call it."""
    model, cap, kw, x0, _, _ = _scene(device, case)
    assert cap.term_names[0] == "skalak" and {"dihedral_bending", "volume", "area"} <= set(cap.term_names)
    calls = []
    real = type(cap).compute_forces

    def counted(self, *args, **kwargs):
        calls.append(self)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(type(cap), "compute_forces", counted)
    for fused in (True, False):
        calls.clear()
        s = IBMSolver(FluidSolver(model, launch=LaunchConfig(fused=fused)), cap, **kw)
        a, b = s.state_pair(x0)
        out = s.run(a, b, 2)
        s.step(out, b if out is a else a)
        if fused:
            assert s._fused.native and s._fused.law == "skalak"
            k1 = {c.kernel.key for entry in s._plans.values() for c in entry[0] if c.kernel.key.startswith("ibm_prep")}
            assert k1 == {"ibm_prep_skalak_dihedral_volume_area" + ("_interior_mark" if s.marker else "")}, k1
            assert not calls
        else:
            assert calls  # per step (on CUDA at least once, while a graph is captured)


def test_a_particle_of_two_membrane_laws_falls_back_to_its_own_kernels(device):
    """K1 carries one in-plane law: a particle with both a neo-Hookean and a Skalak term takes the
    particle's ``compute_forces`` before K1, and its step equals the reference step (bit for bit on
    the CPU)."""
    cap = build_capsule(42, 1.0, shear_modulus=0.01, bending=0.01, volume_modulus=0.1, device=device)
    sk = build_capsule(42, 1.0, shear_modulus=0.02, membrane_law="skalak", skalak_C=2.0, device=device)
    two = ParticleModel("capsule", cap.reference_positions, cap.radius, [cap.terms[0], sk.terms[0], *cap.terms[1:]],
                        cap.dtype, device, triangles=cap.triangles_np)
    model = FluidModel(14, 14, 14, 0.9, walls="two", force_field=True, dtype=wp.float64, device=device,
                       collision="trt")
    x0 = two.reference_positions * np.array([1.05, 0.97, 1.0]) + np.array([0.3, 7.2, 6.9])
    got = {}
    for fused in (True, False):
        s = IBMSolver(FluidSolver(model, launch=LaunchConfig(fused=fused)), two, delta="peskin")
        a, b = s.state_pair(x0)
        got[fused] = s.snapshot(s.run(a, b, 4))
        if fused:
            assert not s._fused.native and s._fused.law is None
    for key in ("positions", "velocities", "forces"):
        err = np.abs(got[True][key] - got[False][key]).max() / np.abs(got[False][key]).max()
        assert err <= (0.0 if device == "cpu" else 1e-11), (key, err)


def _assert_same_step(device, case, new, ser):
    """``new`` (a variant of the fused step) against the serial fused step ``ser``: positions,
    velocities, vertex forces, populations and force field finite and bit for bit equal on the CPU;
    on a GPU within the float32 (2e-5) or float64 (1e-11) atomics' round-off, relative to the largest."""
    f32 = ser["f"].dtype == np.float32 or case in F32_TERMS
    limit = 0.0 if device == "cpu" else (2e-5 if f32 else 1e-11)
    errs = {}
    for key in ("positions", "velocities", "forces", "f", "field"):
        a, b = new[key], ser[key]
        assert np.all(np.isfinite(a)), key
        errs[key] = np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
    assert max(errs.values()) <= limit, errs


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2", "onewall_interior_f64", "ring_fallback",
                                  "rbc_interior"])
@pytest.mark.parametrize("mode", ["run", "step"])
def test_overlapped_equals_serial_fused_step(device, case, mode):
    """The overlapped fused step (bulk and region launches, the particle kernels on a side stream of
    high priority, prioritised graph nodes with ``run`` on CUDA) against the serial fused step: bit
    for bit on the CPU; to the atomics' round-off on a GPU (tests/test_ibm_overlap.py has the
    launches' partition of the lattice and the motion check)."""
    ser = _run(device, case, True, mode)
    ovl = _run(device, case, True, mode, overlap=True)
    _assert_same_step(device, case, ovl, ser)
    if "inside" in ser:
        np.testing.assert_array_equal(ovl["inside"], ser["inside"])


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2", "onewall_interior_f64"])
@pytest.mark.parametrize("block", [32, 64])
def test_region_block_does_not_change_the_overlapped_step(device, case, block):
    """The overlapped step with small blocks for its region launch (:attr:`LaunchConfig.region_block`)
    against the serial fused step: each node's update is the same arithmetic whatever the block, so
    bit for bit on the CPU and to the atomics' round-off on a GPU; the region launch ran with them."""
    ser = _run(device, case, True, "run")
    new = _run(device, case, True, "run", overlap=True, region_block=block)
    assert new["region_blocks"] == [block if device != "cpu" else 1]  # a CPU block is one thread
    _assert_same_step(device, case, new, ser)


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2"])
@pytest.mark.parametrize("blocks", [1, 3])
def test_region_grid_stride_form_does_not_change_the_overlapped_step(device, case, blocks):
    """The region launch in Warp's grid-stride form on a capped grid (:attr:`LaunchConfig.region_max_blocks`;
    1 and 3 blocks: every thread loops over several region nodes, the early return of a thread
    beyond the region becomes the loop's continue) against the serial fused step."""
    ser = _run(device, case, True, "run")
    new = _run(device, case, True, "run", overlap=True, region_max_blocks=blocks)
    _assert_same_step(device, case, new, ser)


@pytest.mark.parametrize("key, bad", [("region_block", 0), ("region_block", 48), ("region_block", 2048),
                                      ("region_block", True), ("region_block", 64.0),
                                      ("region_max_blocks", 0), ("region_max_blocks", 2.0),
                                      ("region_max_blocks", False)])
def test_region_launch_knobs_reject_a_bad_value(key, bad):
    with pytest.raises(ValueError, match=key + "=" + repr(bad).replace(".", r"\.")):
        LaunchConfig(fused=True, overlap=True, **{key: bad})


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2"])
def test_sweep_order_does_not_change_the_coupled_step(device, case):
    """The fused coupled step with the fluid's alternating node order (every other stream-collide
    launch runs from the last node down) against the forward order: on the CPU the same state bit
    for bit (each node's update reads only the input populations); on a GPU to the atomics'
    round-off, as fused against reference."""
    alt = _run(device, case, True, "run", sweep="alternate")
    fwd = _run(device, case, True, "run", sweep="forward")
    _assert_same_step(device, case, alt, fwd)  # both cases are float32 fluids: 2e-5 on a GPU


def test_fused_force_box_overflow(device):
    model = FluidModel(40, 40, 40, 1.0, walls="two", force_field=True, device=device, collision="trt", dtype=wp.float64)
    cap = build_capsule(162, 1.0, shear_modulus=0.02, device=device)
    s = IBMSolver(FluidSolver(model), cap, max_extent=2.0)  # the capsule spans ~6.6 nodes
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, 20.0, 20.0]))
    out = s.run(a, b, 2)
    with pytest.raises(RuntimeError, match="max_extent"):
        s.check(out)
    s2 = IBMSolver(FluidSolver(model), cap)
    c, d = s2.state_pair(cap.reference_positions + np.array([0.0, 20.0, 20.0]))
    s2.check(s2.run(c, d, 2))


def test_fused_step_touches_only_the_box(device):
    """After a run the dense force field is non-zero only inside the particle's box (the fused step
    never clears the whole field) and holds the step's total force (the vertex forces' sum)."""
    model = FluidModel(48, 40, 40, 1.0, walls="two", body_force=(0.0, 1e-6, 0.0), force_field=True,
                       dtype=wp.float32, device=device, collision="trt")
    cap = build_capsule(162, 1.0, shear_modulus=0.02, volume_modulus=0.1, external_force=(0.0, -1e-3, 0.0),
                        device=device)
    s = IBMSolver(FluidSolver(model), cap)
    a, b = s.state_pair(cap.reference_positions + np.array([0.0, 20.0, 20.0]))
    out = s.run(a, b, 4)
    field = out.fluid.force.numpy().reshape(48, 40, 40, 3)
    nz = np.argwhere(np.abs(field).sum(axis=-1) > 0)
    bx, by, bz = s._fused.box
    assert (nz.max(axis=0) - nz.min(axis=0) < np.array([bx, by, bz])).all()
    assert s._fused.nbox < model.ncell / 4
    np.testing.assert_allclose(field.reshape(-1, 3).sum(axis=0), [0.0, -1e-3, 0.0], atol=1e-9)


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2"])
@pytest.mark.parametrize("overlap", [False, True])
def test_chain_pdl_does_not_change_the_coupled_step(device, case, overlap):
    """``LaunchConfig(chain_pdl=True)``: the particle's kernels K1, K2, K4 and, overlapped, the region
    launch are the forms with the grid-dependency wait, never the lattice-wide fluid launch; in
    :meth:`IBMSolver.run`'s graphs on CUDA some edges are programmatic and every one of them ends at
    such a kernel; the step is the plain one (bit for bit on the CPU, the atomics' round-off on a
    GPU); the reference step refuses it."""
    ref = _run(device, case, True, "run", overlap=overlap)
    new = _run(device, case, True, "run", overlap=overlap, chain_pdl=True)
    _assert_same_step(device, case, new, ref)
    assert not ref["pdl_kernels"]
    kinds = {"ibm_prep": 1, "ibm_finish": 1, "ibm_interp_advect": 1, "stream_collide_ibm_box_region": int(overlap)}
    for prefix, count in kinds.items():
        assert sum(k.startswith(prefix) for k in new["pdl_kernels"]) == count, (prefix, new["pdl_kernels"])
    assert not any(k.startswith("stream_collide") and "_region" not in k for k in new["pdl_kernels"])
    if device != "cpu":
        assert new["programmatic"] and all(new["programmatic"]), new["programmatic"]
    with pytest.raises(ValueError, match="chain_pdl=True needs the fused step"):
        LaunchConfig(fused=False, chain_pdl=True)


@pytest.mark.parametrize("case", ["walls_surface", "periodic_interior_ab2"])
@pytest.mark.parametrize("fused, overlap", [(True, False), (True, True), (False, False)])
def test_pdl_does_not_change_the_coupled_step(device, case, fused, overlap):
    """``LaunchConfig(coupled_pdl=True, pdl=True)``: its lattice-wide fluid launch (fused "all" or
    "bulk", or the reference step's) is the form with the grid-dependency wait, never the region
    launch; in :meth:`IBMSolver.run`'s graphs on CUDA the edges into it are programmatic, and only
    those; the step is the plain one (bit for bit on the CPU, the atomics' round-off on a GPU)."""
    ref = _run(device, case, fused, "run", overlap=overlap)
    new = _run(device, case, fused, "run", overlap=overlap, pdl=True)
    _assert_same_step(device, case, new, ref)
    assert not ref["pdl_kernels"] and new["pdl_kernels"]
    assert ref["pdl_functions"] == 0 and new["pdl_functions"] >= 1
    assert all("stream_collide" in k and "_region" not in k for k in new["pdl_kernels"]), new["pdl_kernels"]
    if device != "cpu":
        assert new["programmatic"] and all(new["programmatic"]), new["programmatic"]
