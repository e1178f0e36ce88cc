"""The particle cases of the coupled benchmark (:func:`lbib.bench.run_coupled_benchmark`,
``lbib bench fluid --particles NAME ...``): what the comparison scene's channel holds.

- ``capsule642``: the comparison capsule (642-vertex icosphere, b = 1, R = 6.641; neo-Hookean
  G = 0.001, bending kappa = 0.001, volume k_v = 0.01) at (0.25 nx, ny / 2, nz / 2), the IBM box of
  :class:`lbib.coupled.IBMSolver`'s default 3 R + 4 (scenes/fig7_lbm_capsule_*_force.toml);
- ``rbc2562``: one red blood cell, the Evans-Fung shape (:mod:`bead_model.particles.evans_fung`)
  on the 2562-vertex icosphere, scaled so that its mean edge is :data:`RBC_MEAN_EDGE` = 1 lattice
  spacing (equivalent radius R = 11.31, disc diameter 31.4, thickness 10.3; the longest edge 1.29,
  checked against :func:`lbib.ibm.delta.max_membrane_edge`), its axis turned onto x (the disc
  parallel to the walls, as scenes/rbc_shear_lbm.toml), at the comparison capsule's centre; Skalak
  membrane G_s = 0.001, C = 10, bending kappa = 0.005 G_s R^2, volume k_v = 100 G_s / R and area
  k_a = 10 G_s (the ratios of scenes/rbc_shear_lbm.toml), the default box 3 R + 4 (R its reach);
- ``capsules10x642``: ten comparison capsules as one
  :class:`bead_model.particles.group.ParticleGroup` (:func:`bead_model.batched.group.build_group`:
  one launch per term for the ten), their centres the ten points nearest the
  origin of a cubic lattice of spacing 2 R + :data:`GROUP_GAP`
  (:func:`bead_model.bench_group.lattice_centers`: no two membranes closer than the gap, every one
  at least the gap from the walls; a 3 x 3 x 3 block less 17 points, spans 2 (2 R + gap) along
  each axis), the cluster's middle at the lattice's, one IBM box per capsule (the solver's default
  3 R + 4, as a scene of ``[[particles]]``).

Every case sits in the comparison lattice (:data:`COMPARISON_SHAPE`); positions are in the paper
frame of :mod:`lbib.ibm.geometry` (walls at x = +-nx/2, y in [0, ny], z in [0, nz]), so the
comparison capsule is at x = nx / 4, halfway between the channel's middle and a wall, and the group
around (0, ny / 2, nz / 2). :func:`quick_case` shrinks a case for a CPU smoke run
(:data:`QUICK_SHAPE`, 42-vertex capsules, a 162-vertex cell, at most two particles). Lattice units;
float64 particles.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from bead_model.batched.group import build_group
from bead_model.bench_group import lattice_centers
from bead_model.particles.evans_fung import evans_fung_reference
from bead_model.particles.mesh_check import edge_lengths, long_edges
from bead_model.particles.mesh_file import place_mesh
from bead_model.particles.model import build_capsule, build_membrane

from .box import MARGIN
from .ibm.delta import kernel_width, max_membrane_edge

COMPARISON_SHAPE = (120, 100, 100)
"""Lattice of the comparison scenes (scenes/fig7_lbm_capsule_*.toml)."""
QUICK_SHAPE = (24, 20, 22)
"""Lattice of the ``--quick`` cases (CPU smoke runs)."""
QUICK_VERTICES = {"capsule": 42, "rbc": 162}
"""Vertices of each cell kind in the ``--quick`` cases."""
QUICK_MAX_COUNT = 2
"""Particles of a group in the ``--quick`` cases."""
DELTA = "peskin"
"""The IBM kernel of every case (4-point)."""
GROUP_GAP = float(kernel_width(DELTA))
"""Lattice spacings between the bounding spheres of neighbouring capsules of a group and between
each and a wall: the 4-point kernel's support, so that no two membranes spread onto a common node
at the start."""
CAPSULE_MODULI = dict(shear_modulus=0.001, bending=0.001, volume_modulus=0.01)
"""The comparison capsule's terms (neo-Hookean G, dihedral kappa, volume k_v)."""
RBC_MEAN_EDGE = 1.0
"""Mean edge of the red blood cell's mesh [lattice spacings] (the validated scenes' resolution)."""
RBC_SHEAR_MODULUS, RBC_SKALAK_C = 0.001, 10.0
"""The cell's Skalak law: G_s (the comparison capsule's G) and C."""


@dataclass(frozen=True)
class ParticleCase:
    """One case: ``count`` cells of kind ``cell`` ("capsule" or "rbc") of ``n_vertices`` each in a
    lattice ``shape`` (nx, ny, nz) with walls normal to x; ``name`` is its key in :data:`CASES`."""

    name: str
    shape: tuple[int, int, int]
    cell: str
    n_vertices: int
    count: int

    @property
    def title(self) -> str:
        """The case as the benchmark's rows name it, e.g. ``"10 capsules x 642"``."""
        what = {"capsule": "capsule", "rbc": "RBC"}[self.cell]
        return f"{self.count} {what}{'s' if self.count > 1 else ''} x {self.n_vertices}"

    @property
    def total_vertices(self) -> int:
        return self.count * self.n_vertices


CASES = {
    "capsule642": ParticleCase("capsule642", COMPARISON_SHAPE, "capsule", 642, 1),
    "rbc2562": ParticleCase("rbc2562", COMPARISON_SHAPE, "rbc", 2562, 1),
    "capsules10x642": ParticleCase("capsules10x642", COMPARISON_SHAPE, "capsule", 642, 10),
    # the growth of the step with the count (with capsule642 and capsules10x642)
    "capsules2x642": ParticleCase("capsules2x642", COMPARISON_SHAPE, "capsule", 642, 2),
    "capsules5x642": ParticleCase("capsules5x642", COMPARISON_SHAPE, "capsule", 642, 5),
}
"""The named cases of ``--particles`` (module docstring); ``capsules2x642`` and ``capsules5x642``
place 2 and 5 comparison capsules as ``capsules10x642`` places ten, so that ``capsule642``,
``capsules2x642``, ``capsules5x642``, ``capsules10x642`` give the step's growth with the count."""


def get_case(name: str) -> ParticleCase:
    """The case of :data:`CASES` named ``name``; ValueError naming the choices otherwise."""
    if name not in CASES:
        raise ValueError(f"particles must be among {sorted(CASES)}, got {name!r}")
    return CASES[name]


def quick_case(case: ParticleCase) -> ParticleCase:
    """``case`` shrunk for a smoke run: :data:`QUICK_SHAPE`, :data:`QUICK_VERTICES` per cell,
    at most :data:`QUICK_MAX_COUNT` particles."""
    return replace(case, shape=QUICK_SHAPE, n_vertices=QUICK_VERTICES[case.cell],
                   count=min(case.count, QUICK_MAX_COUNT))


def rbc_reference(n_vertices: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The cell's reference mesh: vertices numpy (N, 3) float64 (mean 0, axis along x), triangles
    numpy (F, 3) int32, and its volume-equivalent radius R [lattice units], chosen so that the mean
    edge is :data:`RBC_MEAN_EDGE`. ValueError when an edge exceeds the kernel's
    :func:`lbib.ibm.delta.max_membrane_edge`."""
    x0, tri = evans_fung_reference(n_vertices)
    unit = place_mesh(x0, tri, equivalent_radius=1.0)
    radius = RBC_MEAN_EDGE / float(np.mean(edge_lengths(unit, tri)[1]))
    x = place_mesh(x0, tri, equivalent_radius=radius, rotation_axis=(0.0, 1.0, 0.0), rotation_angle=90.0)
    msg = long_edges(x, tri, max_membrane_edge(DELTA))
    if msg is not None:
        raise ValueError(f"rbc n_vertices={n_vertices}: {msg}")
    return x, tri, radius


def _cell(case: ParticleCase, external_force, device):
    """One particle of ``case`` (float64), with ``external_force`` (3 floats or None) on its surface."""
    if case.cell == "capsule":
        return build_capsule(case.n_vertices, 1.0, external_force=external_force, device=str(device),
                             **CAPSULE_MODULI)
    x, tri, radius = rbc_reference(case.n_vertices)
    g = RBC_SHEAR_MODULUS
    return build_membrane(x, tri, shear_modulus=g, bending=0.005 * g * radius ** 2, volume_modulus=100.0 * g / radius,
                          area_modulus=10.0 * g, external_force=external_force, device=str(device),
                          membrane_law="skalak", skalak_C=RBC_SKALAK_C)


def build_case(case: ParticleCase, external_force, device):
    """The immersed particles of ``case``.

    Args:
        case: a :class:`ParticleCase`.
        external_force: F_g (3 floats, lattice units) on each particle's surface, or None.
        device: Warp device.

    Returns:
        (particle, positions): a ``ParticleModel`` (one cell) or a ``ParticleGroup``; numpy (N, 3)
        float64 vertex positions in the paper frame (module docstring). The IBM boxes are the
        solver's default (3 R + 4, for a group one per member).

    Raises:
        ValueError: a vertex lies less than :data:`lbib.box.MARGIN` from a wall or from a periodic
        face of the lattice, or a membrane edge is longer than the kernel couples.
    """
    nx, ny, nz = case.shape
    members = [_cell(case, external_force, device) for _ in range(case.count)]
    if case.count == 1:
        particle = members[0]
        positions = particle.reference_positions + np.array([0.25 * nx, 0.5 * ny, 0.5 * nz])
    else:
        reach = members[0].radius
        centers = lattice_centers(case.count, reach, d=0.5 * nx, gap=GROUP_GAP)
        centers += 0.5 * (np.array([0.0, ny, nz]) - centers.max(axis=0) - centers.min(axis=0))  # mid-lattice
        particle = build_group(members)
        positions = particle.placed(centers)
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    low, high = np.array([-0.5 * nx, 0.0, 0.0]), np.array([0.5 * nx, ny, nz])
    if np.any(lo < low + MARGIN) or np.any(hi > high - MARGIN):
        raise ValueError(f"particles={case.name!r}: the particles span {np.round(lo, 2).tolist()} .. "
                         f"{np.round(hi, 2).tolist()}, beyond the lattice {low.tolist()} .. {high.tolist()} "
                         f"less {MARGIN} nodes")
    return particle, positions
