"""Several particles on one concatenated position array, so that a solver moves them together and
the hydrodynamic interaction of every bead with every other, of its own particle or another, goes
through the one mobility product over all N = sum_k N_k beads.

Particle k owns the vertices ``offsets[k] ... offsets[k+1] - 1`` of the ``(N,)`` position and force
arrays. Its own terms (:class:`bead_model.particles.ParticleModel`: membrane law, bending, volume,
external force...) are evaluated in one of two ways:

- by default, by their single-particle kernels on *views* of those arrays (a Warp slice of a 1-d
  array is the same memory at an offset), so no kernel is written twice and particles of different
  kinds and sizes mix freely: P launches per term;
- through a ``member_terms`` evaluator over the whole arrays, given at construction, e.g. the
  batched terms of :mod:`bead_model.batched.group` when every member is a copy of one particle
  (one mesh and term list, parameters free): one launch per term for all P members.
  :func:`bead_model.batched.group.build_group` builds a group with it where the members allow.

The member terms touch only their own particle's vertices, so either way each vertex receives its
contributions in the same order (bitwise the same forces on the CPU, where a launch's threads run in
order). Terms between particles (the repulsion of :mod:`.repulsion`) act on the whole arrays, after
the members' own.

A group reads like one particle to :class:`bead_model.solver.BeadSolver`,
:func:`bead_model.stability.explicit_step_limit` (``n_vertices``, ``dtype``, ``device``,
``compute_forces``, ``energy``) and the immersed boundary of :class:`lbib.coupled.IBMSolver`
(``zeros_forces``, ``vec_type``, ``triangles``/``triangles_np``: every member's faces in the
group's vertex numbering).
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ._common import LAUNCH_CACHE_SIZE, VEC_TYPES, host_positions

__all__ = ["ParticleGroup", "member_offsets"]


def member_offsets(members: list) -> np.ndarray:
    """numpy (P + 1,) int64: where each of the P ``members`` starts in a group's concatenated
    vertex arrays (``offsets[k]``; ``offsets[P]`` = N, the total vertex count), as
    :class:`ParticleGroup` lays them out and terms between particles
    (:class:`.repulsion.MembraneRepulsion`) expect them."""
    return np.concatenate([[0], np.cumsum([m.n_vertices for m in members])]).astype(np.int64)


class ParticleGroup:
    """P particles side by side in one array, and the terms acting between them.

    Args:
        members: P :class:`bead_model.particles.ParticleModel` of one dtype and device.
        interactions: terms over the whole ``(N,)`` arrays (``eval_forces(positions, forces)``,
            ``energy(positions)``, ``name``), e.g. :class:`.repulsion.MembraneRepulsion` built on
            :attr:`offsets`; evaluated after the members' own terms.
        member_terms: None (each member's terms on its views of the arrays), or an evaluator of
            every member's own terms over the whole arrays: ``eval_forces(positions, forces)``
            accumulating into the ``(N,)`` forces (no zeroing), with ``n_vertices`` (N) and
            ``device``; it must add exactly the members' terms, in each member's term order.

    Attributes: members, interactions, member_terms, offsets (numpy (P + 1,) int64), n_vertices
    (N), dtype, vec_type, device; triangles_np (numpy (F, 3) int32, every member's faces shifted by its
    offset, in member order) and triangles (the same as wp.array(dtype=wp.vec3i) (F,)) when every
    member is a capsule, else None.
    """

    def __init__(self, members: list, interactions=(), member_terms=None):
        if not members:
            raise ValueError("a particle group needs at least one member")
        m0 = members[0]
        for k, m in enumerate(members):
            if m.dtype != m0.dtype or wp.get_device(m.device) != wp.get_device(m0.device):
                raise ValueError(f"member {k} is {m.dtype.__name__} on {m.device}, member 0 "
                                 f"{m0.dtype.__name__} on {m0.device}: a group has one dtype and device")
        self.members = list(members)
        self.offsets = member_offsets(members)
        self.n_vertices = int(self.offsets[-1])
        self.dtype, self.device = m0.dtype, wp.get_device(m0.device)
        self.vec_type = VEC_TYPES[self.dtype]
        self.interactions = list(interactions)
        for t in self.interactions:
            if t.n_vertices != self.n_vertices:
                raise ValueError(f"interaction {t.name!r} is built for {t.n_vertices} vertices, the group has "
                                 f"{self.n_vertices}")
        if member_terms is not None and (member_terms.n_vertices != self.n_vertices
                                         or wp.get_device(member_terms.device) != self.device):
            raise ValueError(f"member_terms are built for {member_terms.n_vertices} vertices on "
                             f"{member_terms.device}, the group has {self.n_vertices} on {self.device}")
        self.member_terms = member_terms
        self._views: dict = {}
        self.triangles_np = self.triangles = None
        if all(m.triangles_np is not None for m in self.members):
            self.triangles_np = np.concatenate([m.triangles_np + np.int32(o) for m, o in
                                                zip(self.members, self.offsets[:-1])]).astype(np.int32)
            self.triangles = wp.array(self.triangles_np, dtype=wp.vec3i, device=self.device)

    def slices(self) -> list[slice]:
        """The vertex range of each member in the group's arrays."""
        return [slice(int(a), int(b)) for a, b in zip(self.offsets[:-1], self.offsets[1:])]

    @property
    def term_names(self) -> list[str]:
        """The interactions' names (the members' own terms are ``members[k].term_names``)."""
        return [t.name for t in self.interactions]

    def zeros_forces(self) -> wp.array:
        """A zeroed force array (dtype ``vec_type``, shape (N,), on ``device``)."""
        return wp.zeros(self.n_vertices, dtype=self.vec_type, device=self.device)

    def placed(self, centers) -> np.ndarray:
        """``(N, 3)`` float64: each member's reference shape shifted by its centre (``centers``
        (P, 3) [length])."""
        c = np.asarray(centers, dtype=np.float64)
        if c.shape != (len(self.members), 3):
            raise ValueError(f"centers must have shape ({len(self.members)}, 3), got {c.shape}")
        return np.concatenate([m.reference_positions + c[k] for k, m in enumerate(self.members)])

    def _member_views(self, positions: wp.array, forces: wp.array) -> list:
        """Each member's (positions, forces) views of the two arrays, made once per array pair and
        kept (with the arrays) so that the members' recorded launches are found again."""
        key = (id(positions), id(forces))
        entry = self._views.get(key)
        if entry is None or entry[0] is not positions or entry[1] is not forces:
            entry = (positions, forces, [(positions[s], forces[s]) for s in self.slices()])
            self._views[key] = entry
            while len(self._views) > LAUNCH_CACHE_SIZE:
                self._views.pop(next(iter(self._views)))
        return entry[2]

    def compute_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Zero ``forces`` and accumulate every member's terms on its own vertices (through
        ``member_terms`` when given, else member by member on views), then the interactions over
        all. ``positions``, ``forces``: wp.array(dtype=vec_type), shape (N,), on ``device``; no
        host synchronisation."""
        if positions.shape != (self.n_vertices,) or forces.shape != (self.n_vertices,):
            raise ValueError(f"positions and forces must have shape ({self.n_vertices},), got "
                             f"{positions.shape} and {forces.shape}")
        forces.zero_()
        if self.member_terms is not None:
            self.member_terms.eval_forces(positions, forces)
        else:
            for m, (x, f) in zip(self.members, self._member_views(positions, forces)):
                for t in m.terms:
                    t.eval_forces(x, f)
        for t in self.interactions:
            t.eval_forces(positions, forces)

    def energy(self, positions) -> float:
        """Total energy (host float64) of every member's terms and the interactions at
        ``positions`` (Warp array or numpy (N, 3))."""
        x = host_positions(positions)
        own = sum(m.energy(x[s]) for m, s in zip(self.members, self.slices()))
        return float(own + sum(t.energy(x) for t in self.interactions))
