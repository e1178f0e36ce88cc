"""Batched bead model: B independent particles of one mesh advanced together in one set of
launches (:class:`BatchedBeadSolver`), each member bitwise its single run on the CPU."""
from .solver import BatchedBeadSolver, BatchedBeadState
from .terms import BATCHED_TERMS, BatchedTerm, batched_terms, check_same_particle

__all__ = ["BatchedBeadSolver", "BatchedBeadState", "BatchedTerm", "batched_terms", "check_same_particle",
           "BATCHED_TERMS"]
