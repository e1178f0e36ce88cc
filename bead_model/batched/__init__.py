"""Batched bead model: B independent particles of one mesh advanced together in one set of
launches (:class:`BatchedBeadSolver`), each member bitwise its single run on the CPU; and the
particle group of copies of one particle whose members' terms go through the same batched terms
(:func:`build_group`)."""
from .group import BatchedMemberTerms, batchable_reason, build_group
from .solver import BatchedBeadSolver, BatchedBeadState
from .terms import BATCHED_TERMS, BatchedTerm, batch_mismatch, batched_terms, check_same_particle

__all__ = ["BatchedBeadSolver", "BatchedBeadState", "BatchedTerm", "batched_terms", "check_same_particle",
           "batch_mismatch", "BATCHED_TERMS", "BatchedMemberTerms", "batchable_reason", "build_group"]
