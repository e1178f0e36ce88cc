"""Ring-polymer and capsule mechanics (reference geometry, energies, forces), used by both solvers.

Public API:
    ParticleModel, build_ring, build_capsule            static particle description + builders
    RingSpring, RingBending                              ring terms
    NeoHookeanMembrane, DihedralBending,
    VolumeConservation, AreaConservation                 capsule terms
    UniformForce                                         external force F/N per vertex
    center_of_mass, volume, surface_area, triangle_areas, gyration_tensor, inertia_tensor,
    principal_axes, taylor_deformation, inclination_angle   host-side geometry (numpy float64)
    ring_radius, ring_reference, capsule_radius, icosphere_reference   reference geometries
"""
from .external import UniformForce
from .geometry import (
    center_of_mass,
    gyration_tensor,
    inclination_angle,
    inertia_tensor,
    principal_axes,
    surface_area,
    taylor_deformation,
    triangle_areas,
    volume,
)
from .model import ParticleModel, build_ring
from .ring import RingBending, RingSpring, ring_radius, ring_reference

__all__ = [
    "ParticleModel",
    "build_ring",
    "RingSpring",
    "RingBending",
    "UniformForce",
    "center_of_mass",
    "volume",
    "surface_area",
    "triangle_areas",
    "gyration_tensor",
    "inertia_tensor",
    "principal_axes",
    "taylor_deformation",
    "inclination_angle",
    "ring_radius",
    "ring_reference",
]
