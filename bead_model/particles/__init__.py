"""Ring-polymer and capsule mechanics (reference geometry, energies, forces), used by both solvers."""
