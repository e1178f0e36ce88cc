"""lbib.launch.LaunchConfig: the one set of launch knobs of the fluid and the coupled step. Its
per-device defaults come from LaunchConfig.for_device, the solvers keep the resolved configuration,
the coupled step's stream-collide launches derive theirs from it, and a coupled solver refuses a
configuration whose stream-collide knobs differ from its fluid solver's. The stream-collide kernel's
arguments come from one list builder for the plain and the immersed-boundary launch."""
import dataclasses
import importlib.util
import inspect
import os
import re

import numpy as np
import pytest
import warp as wp

from bead_model.particles.model import build_capsule
from lbib.coupled import IBMSolver
from lbib.fluid import FluidModel, FluidSolver, division_factor, stream_collide_inputs
from lbib.fluid.kernels import stream_collide_kernel
from lbib.launch import BBOX_REDUCES, STREAM_COLLIDE_KNOBS, LaunchConfig, bbox_reduce_for, default_pdl

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_for_device_decides_every_open_knob_and_keeps_the_given_ones(device):
    """The five device-dependent knobs (None by default) get their values from for_device: pdl and
    chain_pdl on CUDA sm_90+, overlap for the fused step, bulk_early_exit and static_shape on the CPU;
    given values stay;
    resolving twice changes nothing; the other defaults are the documented ones."""
    dev = wp.get_device(device)
    cfg = LaunchConfig.for_device(device)
    assert (cfg.pdl, cfg.chain_pdl, cfg.overlap, cfg.bulk_early_exit, cfg.static_shape) == \
        (default_pdl(dev), default_pdl(dev), True, not dev.is_cuda, not dev.is_cuda)
    assert (cfg.block_dim, cfg.min_blocks, cfg.lean, cfg.max_blocks, cfg.sweep, cfg.graph_pairs) == \
        (256, None, True, None, "alternate", 8)
    assert (cfg.use_graph, cfg.fused, cfg.coupled_pdl, cfg.region_block, cfg.region_max_blocks, cfg.bbox_reduce) == \
        (True, True, False, 64, None, "auto")
    assert cfg.resolved(device) == cfg and LaunchConfig().resolved(device) == cfg
    ref = LaunchConfig.for_device(device, fused=False)
    assert ref.overlap is False and ref.chain_pdl is False
    given = LaunchConfig.for_device(device, pdl=True, overlap=False, chain_pdl=True, sweep="forward",
                                    bulk_early_exit=dev.is_cuda)
    assert (given.pdl, given.overlap, given.chain_pdl, given.sweep, given.bulk_early_exit) == \
        (True, False, True, "forward", dev.is_cuda)


@pytest.mark.parametrize("bad", ["tile", "Block", "", None, 1, True])
def test_a_bad_bbox_reduce_is_refused_naming_the_knob_and_the_value(bad):
    """bbox_reduce is one of BBOX_REDUCES ("atomic", "block", "auto"); anything else is refused on
    construction (also through for_device), the message naming the knob, the value and the choices."""
    for make in (lambda: LaunchConfig(bbox_reduce=bad), lambda: LaunchConfig.for_device("cpu", bbox_reduce=bad)):
        with pytest.raises(ValueError, match=rf"bbox_reduce must be one of \('atomic', 'block', 'auto'\), "
                                             rf"got bbox_reduce={re.escape(repr(bad))}$"):
            make()
    assert BBOX_REDUCES == ("atomic", "block", "auto")
    assert [LaunchConfig.for_device("cpu", bbox_reduce=m).bbox_reduce for m in BBOX_REDUCES] == list(BBOX_REDUCES)


@pytest.mark.parametrize("knob", ["bulk_early_exit", "static_shape"])
@pytest.mark.parametrize("bad", ["yes", 1, 0.0])
def test_a_bad_cpu_form_flag_is_refused_naming_the_knob_and_the_value(knob, bad):
    with pytest.raises(ValueError, match=rf"{knob} must be None, True or False, got {knob}={re.escape(repr(bad))}$"):
        LaunchConfig(**{knob: bad})
    assert type(getattr(LaunchConfig(**{knob: np.bool_(True)}), knob)) is bool


def test_a_configuration_is_frozen_and_normalised():
    cfg = LaunchConfig(lean=np.bool_(False), max_blocks=np.int64(4), graph_pairs=np.int64(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.block_dim = 128
    assert type(cfg.lean) is bool and type(cfg.max_blocks) is int and type(cfg.graph_pairs) is int
    assert dataclasses.replace(cfg, block_dim=128).block_dim == 128 and cfg.block_dim == 256


def test_the_coupled_steps_fluid_launches_derive_from_the_configuration():
    """"all"/"bulk": the fluid knobs with the kernel form of coupled_pdl; "region": region_block
    (own launch bounds) or the fluid's block and bounds, the grid-stride form on region_max_blocks,
    the kernel form of chain_pdl."""
    cfg = LaunchConfig.for_device("cpu", block_dim=128, min_blocks=4, coupled_pdl=True, chain_pdl=False,
                                  sweep="forward")
    for part in ("all", "bulk"):
        k3 = cfg.coupled_fluid_launch(part)
        assert k3 == dataclasses.replace(cfg, pdl=True)
    region = cfg.coupled_fluid_launch("region")
    assert (region.block_dim, region.min_blocks, region.lean, region.max_blocks, region.pdl) == (64, None, True, None,
                                                                                                 False)
    own = dataclasses.replace(cfg, region_block=None, region_max_blocks=3, chain_pdl=True).coupled_fluid_launch("region")
    assert (own.block_dim, own.min_blocks, own.lean, own.max_blocks, own.pdl) == (128, 4, False, 3, True)


def _capsule_scene(launch=None):
    model = FluidModel(12, 12, 10, 0.9, collision="bgk", force_field=True, dtype=wp.float32, device="cpu")
    fs = FluidSolver(model, launch=launch)
    cap = build_capsule(42, 1.0, shear_modulus=0.01, volume_modulus=0.1, external_force=(0.0, -1e-3, 0.0),
                        device="cpu")
    return fs, cap


def test_the_solvers_keep_the_resolved_configuration_and_share_it():
    """FluidSolver resolves its configuration for its device; IBMSolver without one takes the fluid
    solver's, with one keeps its coupled knobs, and refuses one whose stream-collide knob differs
    (naming the knob and both values) or that is no LaunchConfig."""
    fs, cap = _capsule_scene(LaunchConfig(sweep="forward", block_dim=128))
    assert fs.launch == LaunchConfig.for_device("cpu", sweep="forward", block_dim=128)
    assert IBMSolver(fs, cap).launch is fs.launch
    own = IBMSolver(fs, cap, launch=dataclasses.replace(fs.launch, fused=False, overlap=False, use_graph=False)).launch
    assert own.fused is False and own.use_graph is False
    assert all(getattr(own, k) == getattr(fs.launch, k) for k in STREAM_COLLIDE_KNOBS)
    with pytest.raises(ValueError, match=r"launch\.block_dim=256 differs from the fluid solver's launch\.block_dim=128"):
        IBMSolver(fs, cap, launch=LaunchConfig(sweep="forward"))
    with pytest.raises(ValueError, match="launch must be a lbib.launch.LaunchConfig"):
        IBMSolver(fs, cap, launch={"fused": False})


def test_the_reference_step_with_coupled_pdl_needs_the_fluids_pdl():
    with pytest.raises(ValueError, match="coupled_pdl=True with fused=False needs pdl=True"):
        LaunchConfig.for_device("cpu", fused=False, coupled_pdl=True)  # pdl None -> False on the CPU
    assert LaunchConfig.for_device("cpu", fused=False, coupled_pdl=True, pdl=True).coupled_pdl is True


def test_one_argument_list_for_the_plain_and_the_box_launch():
    """stream_collide_inputs gives the kernel's 25 arguments in its order: the model part (sizes,
    division factors, rates, g, wall momenta) is the same for the plain and the immersed-boundary
    launch, the box arrays and values are the ones given, placeholders elsewhere."""
    fs, _ = _capsule_scene()
    m = fs.model
    a, b = fs.state_pair()
    plain = stream_collide_inputs(m, a, b, 1, force=a.force)
    box_force = wp.zeros(27, dtype=wp.vec3f, device="cpu")
    boxinfo = wp.zeros(3, dtype=wp.vec4i, device="cpu")
    ibm = stream_collide_inputs(m, a, b, 0, force=a.force, u_out=box_force, box_force=box_force, boxinfo=boxinfo,
                                box=(3, 3, 3), interior=(0.0, 1e-4, 0.0), counter=(0.0, -1e-6, 0.0))
    kernel = stream_collide_kernel(m.collision, m.walls, m.forcing, m.force_field, False, access=m.access)
    assert len(plain) == len(ibm) == len(inspect.signature(kernel.func).parameters) == 25
    assert plain[0] is a.f and plain[1] is b.f and plain[2] is a.force and ibm[16] is box_force and ibm[19] is boxinfo
    assert [str(v) for v in plain[5:16]] == [str(v) for v in ibm[5:16]]
    assert plain[8].value == division_factor(10) and plain[11].value == np.float32(m.omega_plus)
    assert (plain[5], plain[6], plain[7], plain[23], ibm[23]) == (12, 12, 10, 1, 0)
    assert tuple(ibm[20]) == (3, 3, 3) and tuple(ibm[21]) == (0.0, 1e-4, 0.0) and tuple(plain[20]) == (0, 0, 0)
    assert plain[16].shape == (0,) and plain[3].shape == (0,) and ibm[3].shape == (0,)


def test_the_speed_check_script_runs_on_the_cpu(tmp_path):
    """benchmarks/launch_config_check.py (the GPU speed check) times every case on the CPU: five rows,
    each median within its repeats' range, and the default configuration it ran with."""
    spec = importlib.util.spec_from_file_location("launch_config_check",
                                                  os.path.join(ROOT, "benchmarks", "launch_config_check.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "check.md"
    assert mod.main(["--device", "cpu", "--repeats", "2", "--steps", "2", "--out", str(out)]) == 0
    text = out.read_text()
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| fluid") or line.startswith("| coupled")]
    assert len(rows) == 5
    for row in rows:
        med, lo, hi = (float(v) for v in row[4:7])
        assert 0 < lo <= med <= hi and int(row[2]) == 2 and int(row[3]) == 2
    assert f"Launch configuration (coupled): {mod.describe(LaunchConfig.for_device('cpu'))}" in text


def test_auto_bbox_reduce_is_block_for_several_particles_on_cuda_only():
    """"auto" takes the per-block reduction where it was measured faster (several particles on
    CUDA) and the per-vertex atomics elsewhere; explicit forms are kept; others are refused by name."""
    assert bbox_reduce_for("auto", True, True) == "block"
    assert bbox_reduce_for("auto", False, True) == "atomic"
    assert bbox_reduce_for("auto", True, False) == "atomic"
    assert bbox_reduce_for("block", False, False) == "block" and bbox_reduce_for("atomic", True, True) == "atomic"
    with pytest.raises(ValueError, match="bbox_reduce"):
        bbox_reduce_for("tiles", True, True)
