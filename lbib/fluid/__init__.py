"""D3Q19 lattice Boltzmann fluid: model, state and a fused pull stream-collide solver in Warp.

Lattice units throughout (dx = dt = 1, c_s^2 = 1/3, nu = (tau - 1/2)/3, reference density rho0,
default 1). The package holds one idea per module:

- :mod:`lbib.fluid.model`: :class:`FluidModel` (static, validated, immutable), :class:`FluidState`
  (the populations, the force field, rho/u on demand), :func:`kinematic_viscosity`, the precision
  labels; the geometry and storage conventions in its docstring;
- :mod:`lbib.fluid.kernels`: the stream-collide kernel, composed from one operator per concern
  (node, box force, pull with walls, collision, bulk/region split, outputs), and the macroscopic and
  initialisation kernels;
- :mod:`lbib.fluid.indexing` and :mod:`lbib.fluid.region`: the exact index arithmetic and the
  particle's region that the kernel's immersed-boundary launches update;
- :mod:`lbib.fluid.launchers`: the kernels' launchers, the stream-collide argument list built once;
- :mod:`lbib.fluid.solver`: :class:`FluidSolver` (stepping, CUDA graphs, initialisation, output).

The launch and scheduling knobs are one :class:`lbib.launch.LaunchConfig`.
"""
from ..launch import MAX_BLOCKS_LIMIT, SWEEPS, LaunchConfig, check_block_dim, check_max_blocks, check_sweep, default_pdl
from .indexing import division_factor, exact_quotient, floor_mod
from .launchers import (eval_init_equilibrium, eval_macroscopic, eval_stream_collide, record_ibm_stream_collide,
                        stream_collide_inputs, sweep_reverse)
from .model import (DEFAULT_PRECISION, MAX_LATTICE_SPEED, PRECISIONS, WALLS, FluidModel, FluidState, kinematic_viscosity, max_nodes,
                    precision_options)
from .region import IBM_BOX, IBM_BOX_INTERIOR, IBM_NONE, IBM_PARTS, ibm_region_lo, ibm_region_size
from .solver import FluidSolver

__all__ = [
    "FluidModel", "FluidState", "FluidSolver", "LaunchConfig", "MAX_LATTICE_SPEED", "WALLS", "PRECISIONS", "DEFAULT_PRECISION",
    "precision_options", "kinematic_viscosity", "max_nodes", "SWEEPS", "MAX_BLOCKS_LIMIT", "default_pdl", "check_block_dim",
    "check_max_blocks", "check_sweep", "sweep_reverse", "stream_collide_inputs", "eval_stream_collide",
    "record_ibm_stream_collide", "eval_macroscopic", "eval_init_equilibrium", "IBM_NONE", "IBM_BOX",
    "IBM_BOX_INTERIOR", "IBM_PARTS", "ibm_region_lo", "ibm_region_size", "division_factor", "floor_mod",
    "exact_quotient",
]
