"""Ring-polymer and capsule mechanics (reference geometry, energies, forces), used by both solvers.

Public API:
    ParticleModel, build_ring, build_capsule,
    build_membrane                                       static particle description + builders
                                                         (build_membrane: a closed mesh of any shape)
    RingSpring, RingBending                              ring terms
    NeoHookeanMembrane, SkalakMembrane, DihedralBending,
    VolumeConservation, AreaConservation                 capsule terms
    UniformForce                                         external force F/N per vertex
    ParticleGroup                                        several particles on one position array
    MembraneRepulsion                                    short-range repulsion between particles
    center_of_mass, volume, surface_area, triangle_areas, gyration_tensor, inertia_tensor,
    principal_axes, vertex_taylor_deformation, inclination_angle
                                                         host-side geometry (numpy float64); D and
                                                         angle of the vertex cloud (a capsule's
                                                         shape D: bead_model.particles.shape)
    ring_radius, ring_reference, capsule_radius, icosphere_reference, edge_hinges,
    dihedral_angles                                      reference geometries and connectivity
    evans_fung_reference, membrane_from_file             a red blood cell's shape; a mesh file's
    check_membrane_mesh, mesh_defects, MeshError         checks of a membrane mesh
"""
from .bending import DihedralBending, dihedral_angles
from .external import UniformForce
from .group import ParticleGroup, member_offsets
from .geometry import (
    center_of_mass,
    gyration_tensor,
    inclination_angle,
    inertia_tensor,
    principal_axes,
    surface_area,
    triangle_areas,
    vertex_taylor_deformation,
    volume,
)
from .evans_fung import evans_fung_reference
from .membrane import NeoHookeanMembrane
from .mesh import capsule_radius, edge_hinges, icosphere_reference
from .mesh_check import MeshError, check_membrane_mesh, mesh_defects
from .mesh_file import membrane_from_file
from .model import ParticleModel, build_capsule, build_membrane, build_ring
from .repulsion import MembraneRepulsion
from .ring import RingBending, RingSpring, ring_radius, ring_reference
from .conservation import AreaConservation, VolumeConservation
from .skalak import SkalakMembrane

__all__ = [
    "ParticleModel",
    "build_ring",
    "build_capsule",
    "build_membrane",
    "NeoHookeanMembrane",
    "SkalakMembrane",
    "DihedralBending",
    "VolumeConservation",
    "AreaConservation",
    "dihedral_angles",
    "capsule_radius",
    "icosphere_reference",
    "edge_hinges",
    "RingSpring",
    "RingBending",
    "UniformForce",
    "ParticleGroup", "member_offsets",
    "MembraneRepulsion",
    "center_of_mass",
    "volume",
    "surface_area",
    "triangle_areas",
    "gyration_tensor",
    "inertia_tensor",
    "principal_axes",
    "vertex_taylor_deformation",
    "inclination_angle",
    "ring_radius",
    "ring_reference",
    "evans_fung_reference",
    "membrane_from_file",
    "check_membrane_mesh",
    "mesh_defects",
    "MeshError",
]
