"""A new mobility is its own module plus one registration: a toy mobility (half the Oseen pair
interaction, the same self term) defined here and registered in MOBILITIES is accepted by the scene
schema, builds, runs in the single solver and in a batch, and moves the beads as its pair rule says."""
from typing import Any

import numpy as np
import pytest
import warp as wp

from bead_model.mobility import MOBILITIES, Mobility, Oseen, _stokeslet_apply, eval_pair_velocities, pair_kernel
from validation.batch import run_batch
from validation.runner import run
from validation.scene import scene_from_dict


@wp.func
def _toy_accumulate(acc: Any, xi: Any, xj: Any, fj: Any, other: int, a: Any, wall_pos: wp.array(dtype=Any),
                    wall_side: wp.array(dtype=Any)):
    out = acc
    if other != 0:
        out = acc + _stokeslet_apply(xi - xj, fj) * type(a)(0.5)
    return out


_TOY_KERNEL = pair_kernel(_toy_accumulate)


class ToyMobility(Oseen):
    name = "toy_half_oseen"

    def velocities(self, positions, forces, out, members=1, active=None):
        eval_pair_velocities(self, _TOY_KERNEL, None, positions, forces, out, members, active)

    def dense(self, positions):
        n = len(positions)
        M = Oseen.dense(self, positions)
        diag = np.kron(np.eye(n), np.ones((3, 3))).astype(bool)
        return np.where(diag, M, 0.5 * M)


@pytest.fixture
def toy_registered():
    MOBILITIES[ToyMobility.name] = ToyMobility  # the one registration
    yield
    MOBILITIES.pop(ToyMobility.name)


def _scene(xc=0.0, fg=-0.01):
    return scene_from_dict({
        "domain": {"d": 60.0, "walls": "none"}, "flow": {"kind": "poiseuille", "u0": 0.05},
        "external_force": {"F_g": fg},
        "particle": {"kind": "capsule", "n_vertices": 42, "shear_modulus": 0.1, "bending": 0.1,
                     "volume_modulus": 3.0, "bead_radius": 0.2, "center": [xc, 0.0, 0.0]},
        "solver": {"kind": "bead", "mobility": ToyMobility.name, "dt": 0.1, "integrator": "heun"},
        "run": {"steps": 40}, "output": {"every": 10}})


def test_a_registered_toy_mobility_runs_single_and_batched(toy_registered):
    rng = np.random.default_rng(0)
    p, F = rng.normal(size=(12, 3)) * 3, rng.normal(size=(12, 3))
    toy = ToyMobility(0.2)
    x, f, u = (wp.array(v, dtype=wp.vec3d) for v in (p, F, np.zeros_like(p)))
    toy.velocities(x, f, u)
    np.testing.assert_allclose(u.numpy(), (toy.dense(p) @ F.ravel()).reshape(-1, 3), rtol=1e-12)
    assert isinstance(toy, Mobility)
    sc = _scene(5.0)
    single = run(sc, "cpu")
    (batched, other) = run_batch([sc, _scene(-7.0, -0.02)], "cpu")
    assert np.array_equal(single.center_of_mass, batched.center_of_mass)
    assert "mobility:toy_half_oseen" in sc.effects()
    # the toy's weaker pair interaction sediments the capsule slower than Oseen does
    oseen = run(scene_from_dict({**_scene(5.0).model_dump(mode="json"),
                                 "solver": {"kind": "bead", "mobility": "oseen", "dt": 0.1, "integrator": "heun"}}), "cpu")
    vy = lambda t: (t.center_of_mass[-1, 1] - t.center_of_mass[0, 1]) / (t.time[-1] - t.time[0])  # noqa: E731
    assert vy(oseen) < vy(single)  # both carried by the same flow; F_g < 0 sediments along -y


def test_an_unregistered_name_is_refused():
    with pytest.raises(Exception, match="unknown mobility"):
        _scene()
