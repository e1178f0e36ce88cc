"""Helper shared by tests/test_multi_particles.py and tests/test_lbm_several_particles.py
(importable as ``particles_fixtures``: pytest puts tests/ on sys.path)."""


def with_particles(data: dict, particles: list) -> dict:
    """``data`` (a scene as a dict) with ``particles`` (a list of ``[particle]`` tables): the one
    as ``particle``, two or more as ``particles`` (``[[particles]]``)."""
    if len(particles) == 1:
        return data | {"particle": particles[0]}
    return data | {"particles": list(particles)}
