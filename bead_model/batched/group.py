"""A :class:`bead_model.particles.ParticleGroup` of copies of one particle that evaluates its members'
own terms through the batched terms (:mod:`.terms`): one launch per term for all P members
(two for a volume or area constraint: its sum and its force), instead of P per term.

The group's members are laid end to end (member k at ``offsets[k] = k N``), which is the batched
terms' member-major layout, so the batched kernels run on the group's ``(P N,)`` arrays as they
are. Each member's forces are accumulated in the order of its single evaluation (the same element
functions over the same elements in the same order; the members touch disjoint vertices), so on
the CPU the forces are bitwise those of the member-by-member group; on CUDA they agree to
round-off (atomic sums in another order).

:func:`build_group` is how groups are built (the scene adapters, the benchmarks): it takes the
batched path when the members allow (:func:`batchable_reason`) and the member-by-member one otherwise
(members of different kinds, sizes, meshes or term lists; float32). Units: the bead model's own;
positions and forces ``wp.vec3d`` (float64) on the batched path.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..particles.group import ParticleGroup
from .terms import BATCHED_TERMS, batch_mismatch, batched_terms

__all__ = ["BatchedMemberTerms", "batchable_reason", "build_group"]


class BatchedMemberTerms:
    """The own terms of P copies of one particle over a group's ``(P N,)`` arrays, for
    :class:`bead_model.particles.ParticleGroup`'s ``member_terms``.

    Args:
        members: P float64 :class:`bead_model.particles.ParticleModel` of one mesh and term list
            (:func:`.terms.check_same_particle`; moduli and external forces may differ), on one device.

    Attributes: terms (the :class:`.terms.BatchedTerm` of each of the particle's terms, in its
    evaluation order), active (wp.array int32 (P,), all 1: every member is evaluated), n_members (P),
    n_vertices (P N), device.
    """

    def __init__(self, members: list):
        why = batchable_reason(members)
        if why is not None:
            raise ValueError(f"members: {why}")
        self.device = wp.get_device(members[0].device)
        self.terms = batched_terms(members, self.device)
        self.n_members = len(members)
        self.n_vertices = self.n_members * members[0].n_vertices
        self.active = wp.array(np.ones(self.n_members, dtype=np.int32), dtype=wp.int32, device=self.device)

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate every member's own terms into ``forces``; ``positions``, ``forces``:
        wp.array(dtype=wp.vec3d), shape (P N,), on ``device``. No zeroing, no host synchronisation."""
        for t in self.terms:
            t.eval_forces(positions, forces, self.active)


def batchable_reason(members: list) -> str | None:
    """Why ``members`` cannot share batched terms (in words, naming the first member that differs),
    or None when they can: one device, one particle up to its parameters
    (:func:`.terms.batch_mismatch`: kind, vertex count, float64, term names, reference mesh) and
    every term with a batched form (:data:`.terms.BATCHED_TERMS`)."""
    why = batch_mismatch(members)
    if why is not None:
        return why
    dev = wp.get_device(members[0].device)
    for k, m in enumerate(members):
        if wp.get_device(m.device) != dev:
            return f"member {k} is on {m.device}, member 0 on {members[0].device}"
    missing = [n for n in members[0].term_names if n not in BATCHED_TERMS]
    if missing:
        return f"terms {missing} have no batched form (known: {list(BATCHED_TERMS)})"
    return None


def build_group(members: list, interactions=()) -> ParticleGroup:
    """A :class:`bead_model.particles.ParticleGroup` of ``members`` with ``interactions``, whose
    members' own terms are :class:`BatchedMemberTerms` (one launch per term) when the members are
    copies of one float64 particle (:func:`batchable_reason` is None), else evaluated member by
    member. The forces are the same either way (bitwise on the CPU); the arguments and errors are
    ``ParticleGroup``'s."""
    member_terms = BatchedMemberTerms(members) if batchable_reason(members) is None else None
    return ParticleGroup(members, interactions, member_terms=member_terms)
