"""Immersed boundary coupling of membrane vertices to the lattice Boltzmann fluid.

- :mod:`.delta`: the three discrete delta kernels (2-point trilinear, 3-point Roma, 4-point Peskin)
  as Warp functions and numpy twins; wall and periodic handling of the stencils.
- :mod:`.spread`: vertex forces -> lattice force density; uniform counter force.
- :mod:`.interpolate`: lattice velocity -> vertex velocities; vertex advection.
- :mod:`.inside`: fluid nodes enclosed by the membrane (ray parity) and the interior external force.
"""
from .delta import KERNEL_IDS, kernel_id, kernel_width, phi_numpy, axis_stencil_numpy
from .geometry import LatticeGeometry
from .spread import spread_forces, add_uniform_force
from .interpolate import interpolate_velocity, advect_vertices
from .inside import InteriorMarker

__all__ = ["KERNEL_IDS", "kernel_id", "kernel_width", "phi_numpy", "axis_stencil_numpy",
           "LatticeGeometry", "spread_forces", "add_uniform_force", "interpolate_velocity",
           "advect_vertices", "InteriorMarker"]
