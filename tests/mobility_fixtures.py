"""Helper shared by tests/test_mobility.py and tests/test_mobility_rpy.py (importable as
``mobility_fixtures``: pytest puts tests/ on sys.path)."""
import numpy as np
import warp as wp


def kernel_velocities(mob, p, F, device, vec=wp.vec3d):
    """Bead velocities (N, 3) float64 from ``mob.velocities`` on ``device`` for positions ``p`` and
    forces ``F`` ((N, 3) arrays), through Warp arrays of ``vec``."""
    x = wp.array(p, dtype=vec, device=device)
    f = wp.array(F, dtype=vec, device=device)
    out = wp.empty(len(p), dtype=vec, device=device)
    mob.velocities(x, f, out)
    return out.numpy().astype(np.float64)
