"""The matrix-free Lanczos estimate of the smallest mobility eigenvalue (used to refuse bead models
that are not dissipative before any step) agrees with a dense eigen-decomposition."""
import numpy as np
import pytest

from bead_model.mobility import Blake, Oseen, channel_walls
from bead_model.particles import build_capsule
from validation.assemble import smallest_mobility_eigenvalue


@pytest.mark.parametrize("a", [0.25, 0.5, 0.8])
@pytest.mark.parametrize("walls", [False, True])
def test_lanczos_smallest_eigenvalue_matches_dense(a, walls):
    x = build_capsule(162, 2.0, shear_modulus=0.1).reference_positions + [40.0, 0.0, 0.0]
    mob = Blake(a, walls=channel_walls(50.0)) if walls else Oseen(a)
    m = mob.dense(x)
    exact = np.linalg.eigvalsh(0.5 * (m + m.T))[0]
    assert smallest_mobility_eigenvalue(mob, x) == pytest.approx(exact, rel=1e-6, abs=1e-9)
    assert (exact > 0) == (a < 0.6)  # the inflation mode turns negative between a = 0.5 and 0.8
