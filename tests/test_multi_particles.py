"""Scenes of several particles in the bead model ([[particles]]): the hydrodynamic interaction of
two sedimenting capsules is the Stokeslet of the other one at leading order, a far particle leaves
the first one's trajectory as it was alone up to that Stokeslet, swapping the particles permutes
the outputs and nothing else, the outputs hold one group per particle, and what cannot run is
refused before any step with its key named."""
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from particles_fixtures import with_particles

from validation.campaigns import load_campaign
from validation.running.runner import run, run_scene
from validation.running.scene import SceneError, load_scene, scene_from_dict
from validation.running.sims import built_effects
from validation.running.solvers import assemble, estimate_memory

ROOT = Path(__file__).resolve().parents[1]
CAP = {"kind": "capsule", "n_vertices": 42, "edge_length": 1.0, "bead_radius": 0.2, "shear_modulus": 0.5,
       "bending": 0.1, "volume_modulus": 5.0}
R42 = math.sqrt(40 * math.sqrt(3) / (8 * math.pi))  # the radius of the 42-vertex icosphere, b = 1
F_G = -0.01


def _scene(centers=None, particles=None, flow=None, steps=10, dt=0.1, **extra):
    """A bead scene (RPY, unbounded) of one capsule ([particle]) or several ([[particles]])."""
    data = {"domain": {"walls": "none"}, "solver": {"kind": "bead", "mobility": "rpy", "dt": dt},
            "external_force": {"F_g": F_G}, "run": {"steps": steps}, "output": {"every": steps}, "device": "cpu"}
    if flow is not None:
        data["flow"] = flow
    ps = particles if particles is not None else [{**CAP, "center": list(c)} for c in centers]
    return scene_from_dict(with_particles(data, ps) | extra)


def _velocity(traj) -> np.ndarray:
    return (traj.center_of_mass[-1] - traj.center_of_mass[0]) / (traj.time[-1] - traj.time[0])


# --- (a) two capsules side by side sediment faster, by the Stokeslet of the other ------------------
def test_two_capsules_side_by_side_sediment_together_faster_by_the_stokeslet():
    """Capsules at x = -+r/2 under the same F_g e_y: the same velocity (mirror symmetry), faster than
    one alone by the other's Stokeslet F_g / (8 pi eta r) (perpendicular to the line of centres),
    i.e. U2 / U1 = 1 + (3/4) a_eff / r with a_eff = F_g / (6 pi eta U1); the remainder falls off as
    (a / r)^2, so the speed-up -> 1 as the separation grows."""
    u1 = _velocity(run(_scene([(0.0, 0.0, 0.0)])))[1]
    a_eff = F_G / (6 * math.pi * u1)
    assert 0.9 * R42 < a_eff < 1.1 * R42  # a sphere of the capsule's size
    excess = []
    for r in (6 * R42, 12 * R42):
        parts = run(_scene([(-r / 2, 0.0, 0.0), (r / 2, 0.0, 0.0)])).particles
        ua, ub = _velocity(parts["particle_0"]), _velocity(parts["particle_1"])
        assert ua[1] == pytest.approx(ub[1], rel=1e-10) and abs(ua[0] + ub[0]) < 1e-10 * abs(ua[1])
        assert abs(ua[0]) < 1e-6 * abs(ua[1])  # no lateral drift at this order
        assert ua[1] / u1 > 1.0
        assert ua[1] / u1 == pytest.approx(1 + 0.75 * a_eff / r, rel=3e-3)
        excess.append((ua[1] - u1) * 8 * math.pi * r / F_G - 1.0)  # 0 for a bare Stokeslet
    assert 0 < excess[1] < excess[0] < 0.03
    assert excess[0] / excess[1] == pytest.approx(4.0, rel=0.1)  # (a / r)^2


# --- (b) a far particle changes the first one's run by its Stokeslet only ---------------------------
def test_a_far_particle_leaves_the_trajectory_of_the_first_as_alone():
    """A capsule in shear under F_g, and the same with a second one at distance L along the neutral
    axis z: its centre of mass follows its single run up to the second's Stokeslet, |F_g| t /
    (8 pi eta L), which vanishes as L grows; its deformation is the single run's to 1e-8."""
    flow = {"kind": "shear", "gammadot": 0.01}
    soft = {**CAP, "shear_modulus": 0.05, "bending": 0.01, "volume_modulus": 2.0}
    one = run(_scene(particles=[{**soft, "center": [2.0, 0.0, 0.0]}], flow=flow, steps=100, dt=0.2))
    scaled = []
    for L in (50.0, 200.0):
        two = run(_scene(particles=[{**soft, "center": [2.0, 0.0, 0.0]}, {**soft, "center": [2.0, 0.0, L]}],
                         flow=flow, steps=100, dt=0.2)).particles["particle_0"]
        assert np.array_equal(two.time, one.time)
        err = np.abs(two.center_of_mass - one.center_of_mass).max()
        stokeslet = abs(F_G) * one.time[-1] / (8 * math.pi * L)
        assert 0.95 * stokeslet < err < 1.05 * stokeslet
        assert np.abs(two.taylor_deformation - one.taylor_deformation).max() < 1e-8
        scaled.append(err * L)
    assert scaled[1] == pytest.approx(scaled[0], rel=0.01)  # err ~ 1/L -> 0


# --- (c) the order of the list is a labelling -------------------------------------------------------
RING = {"kind": "ring", "n_beads": 16, "bond_length": 1.0, "spring_k": 0.5, "bending": 1.0, "bead_radius": 0.2}


def test_swapping_the_particles_permutes_the_outputs_and_nothing_else(tmp_path):
    cap, ring = {**CAP, "center": [-3.0, -6.0, 0.0]}, {**RING, "center": [3.0, 6.0, 0.0]}
    kw = dict(flow={"kind": "shear", "gammadot": 0.02}, steps=60, repulsion={"strength": 0.2, "range": 0.6},
              output={"every": 20, "formats": ["hdf5", "vtk", "xdmf"]})
    a = _scene(particles=[cap, ring], **kw)
    b = _scene(particles=[ring, cap], **kw)
    assert a.effects() == b.effects() == ["solver:bead", "flow:shear", "particle:ring", "particle:capsule",
                                          "springs", "bending:ring", "membrane:neo_hookean", "bending:dihedral",
                                          "volume", "external_force:surface", "repulsion", "mobility:rpy"]
    ra = run_scene(a, out_dir=tmp_path / "a", progress=False)
    rb = run_scene(b, out_dir=tmp_path / "b", progress=False)
    for mine, theirs in (("particle_0", "particle_1"), ("particle_1", "particle_0")):
        ta, tb = ra.trajectory.particles[mine], rb.trajectory.particles[theirs]
        for name in ta._FIELDS:
            np.testing.assert_allclose(getattr(ta, name), getattr(tb, name), rtol=1e-12, atol=1e-15)
    with h5py.File(ra.h5) as fa, h5py.File(rb.h5) as fb:
        assert set(fa["particles"]) == set(fb["particles"]) == {"particle_0", "particle_1"}
        assert set(fa["connectivity"]) == {"particle_0_triangles", "particle_1_bonds"}
        assert set(fb["connectivity"]) == {"particle_0_bonds", "particle_1_triangles"}
        np.testing.assert_allclose(fa["particles/particle_0/position/value"][()],
                                   fb["particles/particle_1/position/value"][()], rtol=0, atol=1e-12)
        assert fa["parameters/effects"][()].tolist() == fb["parameters/effects"][()].tolist()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == sorted(p.name for p in (tmp_path / "b").iterdir())


# --- outputs of several particles -------------------------------------------------------------------
def test_outputs_hold_one_group_per_particle(tmp_path):
    """run.h5: one /particles/<name> group (its own box and positions), connectivity and
    observables group per particle, the units of the single particle's observables; VTK: one .vtp
    per particle and output step, each a part of series.pvd; XDMF: one series per particle; the
    effects the simulation built are the declared ones."""
    s = _scene([(-4.0, 0.0, 0.0), (4.0, 0.0, 0.0)], steps=4,
               output={"every": 2, "formats": ["hdf5", "vtk", "xdmf"]}, repulsion={"strength": 0.2, "range": 0.5})
    assert built_effects(assemble(s, "cpu")) == s.effects()
    res = run_scene(s, out_dir=tmp_path, progress=False)
    with h5py.File(res.h5) as f:
        for k in (0, 1):
            g = f[f"particles/particle_{k}"]
            assert g["position/value"].shape == (3, 42, 3) and "edges" in g["box"]
            assert f[f"connectivity/particle_{k}_triangles"].attrs["particles_group"] == f"/particles/particle_{k}"
            com = f[f"observables/particle_{k}/center_of_mass"]
            assert com["value"].attrs["unit"] == "L" and com["value"].shape == (3, 3)
            assert f[f"observables/particle_{k}/volume_ratio/value"].attrs["unit"] == "1"
        assert "center_of_mass" not in f["observables"] and "particle" not in f["particles"]
        x0 = f["particles/particle_0/position/value"][0].mean(axis=0)
        np.testing.assert_allclose(x0, [-4.0, 0.0, 0.0], atol=1e-12)
    vtk = sorted(p.name for p in (tmp_path / "vtk").glob("*.vtp"))
    assert vtk == [f"particle_{k}_{step:08d}.vtp" for k in (0, 1) for step in (0, 2, 4)]
    pvd = (tmp_path / "vtk" / "series.pvd").read_text()
    assert pvd.count('part="0"') == 3 and pvd.count('part="1"') == 3
    assert (tmp_path / "particle_0.xdmf").exists() and (tmp_path / "particle_1.xdmf").exists()
    assert set(res.observables) >= {"particle_0/center_of_mass", "particle_1/taylor_deformation"}
    # the memory estimate counts both particles' beads
    one = {i.name: i.nbytes for i in estimate_memory(_scene([(0.0, 0.0, 0.0)])).items}
    two = {i.name: i.nbytes for i in estimate_memory(s).items}
    assert two["particle mesh and terms"] == 2 * one["particle mesh and terms"]
    assert two["last good state (watchdog copy)"] == 2 * one["last good state (watchdog copy)"]
    assert two["repulsion"] == 84 * 8


def test_a_restart_of_several_particles_continues_bitwise(tmp_path):
    """The whole state is the beads of all particles: a checkpoint at step 6, restarted to 12,
    ends where the straight run does, bit for bit."""
    s = _scene([(-4.0, 0.0, 0.0), (4.0, 1.0, 0.0)], steps=12, flow={"kind": "shear", "gammadot": 0.01},
               output={"every": 6, "checkpoint_every": 6, "formats": ["hdf5"]}, repulsion={"strength": 0.2, "range": 0.5})
    straight = run_scene(s, out_dir=tmp_path / "straight", progress=False)
    half = run_scene(s, out_dir=tmp_path / "half", steps=6, progress=False)
    rest = run_scene(None, out_dir=tmp_path / "half", restart=half.directory / "checkpoint.h5", progress=False)
    for name in ("particle_0", "particle_1"):
        assert np.array_equal(rest.trajectory.particles[name].center_of_mass[-1],
                              straight.trajectory.particles[name].center_of_mass[-1])


def test_the_shipped_two_capsule_scene_runs():
    """scenes/two_capsules_shear_bead.toml, its first 200 steps: both capsules advance with the
    shear towards each other, their volumes kept."""
    s = load_scene(ROOT / "scenes" / "two_capsules_shear_bead.toml")
    assert len(s.particles) == 2 and s.repulsion is not None and "repulsion" in s.effects()
    parts = run(s, steps=200, record_every=100).particles
    y0 = parts["particle_0"].center_of_mass[:, 1]
    y1 = parts["particle_1"].center_of_mass[:, 1]
    assert y0[-1] > y0[0] and y1[-1] < y1[0]  # x > 0 moves along +y, x < 0 along -y
    assert np.all(np.abs(parts["particle_0"].volume_ratio - 1) < 1e-2)


# --- (d) refused before any step, the key named -------------------------------------------------
def _problems(data) -> list:
    with pytest.raises(SceneError) as exc:
        scene_from_dict(data)
    return exc.value.problems


BASE = {"domain": {"walls": "none"}, "solver": {"kind": "bead", "mobility": "rpy", "dt": 0.1}, "run": {"steps": 5},
        "particles": [{**CAP, "center": [-4.0, 0.0, 0.0]}, {**CAP, "center": [4.0, 0.0, 0.0]}]}


def _has(problems, key, *words):
    return any(k == key and all(w in r for w in words) for k, _, r in problems)


def test_both_particle_and_particles_are_refused():
    p = _problems(BASE | {"particle": {**CAP, "center": [0.0, 0.0, 0.0]}})
    assert _has(p, "particles", "[particle]", "not both"), p


@pytest.mark.parametrize("centers, words", [
    ([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "intersect"),
    ([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], "intersect"),
    ([[-R42 - 0.2, 0.0, 0.0], [R42 + 0.2, 0.0, 0.0]], "closer than repulsion.range"),
])
def test_overlapping_initial_particles_are_refused(centers, words):
    data = BASE | {"particles": [{**CAP, "center": c} for c in centers], "repulsion": {"strength": 0.1, "range": 0.5}}
    p = _problems(data)
    assert _has(p, "particles.1.center", words), p
    # apart by more than the range: accepted
    scene_from_dict(BASE | {"repulsion": {"strength": 0.1, "range": 0.5}})


def test_dt_above_the_repulsion_limit_is_refused_before_any_step():
    strong = BASE | {"repulsion": {"strength": 5.0, "range": 0.75}}
    with pytest.raises(SceneError) as exc:
        assemble(scene_from_dict(strong), "cpu")
    assert _has(exc.value.problems, "solver.dt", "repulsion's explicit step limit", "repulsion.strength"), exc.value
    assemble(scene_from_dict(BASE | {"repulsion": {"strength": 0.5, "range": 0.75}}), "cpu")  # weaker: fine


@pytest.mark.parametrize("change, key, words", [
    ({"particles": [{**CAP, "center": [0.0, 0.0, 0.0]}]}, "particles", "give one particle as [particle]"),
    ({"particles": [{**CAP, "center": [-4.0, 0.0, 0.0]}, {**CAP, "bead_radius": 0.25, "center": [4.0, 0.0, 0.0]}]},
     "particles.1.bead_radius", "one bead radius"),
    ({"particles": [{**CAP, "center": [-4.0, 0.0, 0.0]}, {**CAP, "n_vertices": 43, "center": [4.0, 0.0, 0.0]}]},
     "particles.1.n_vertices", ""),
    ({"particles": [{**CAP, "center": [-4.0, 0.0, 0.0]}, {**CAP, "rotation_angle": 5.0, "center": [4.0, 0.0, 0.0]}]},
     "particles.1.rotation_angle", "particles.1.mesh"),
    ({"domain": {"walls": "two", "d": 5.0}, "solver": {"kind": "bead", "dt": 0.1}}, "particles.1.center",
     "does not fit between the walls"),
    ({"solver": {"kind": "bead", "mobility": "oseen", "dt": 0.1}, "repulsion": {"strength": 0.1, "range": 0.3}},
     "repulsion.range", "below 2 a"),
])
def test_other_problems_of_several_particles_name_their_key(change, key, words):
    p = _problems(BASE | change)
    assert _has(p, key, words), p


def test_a_repulsion_needs_several_particles():
    data = {k: v for k, v in BASE.items() if k != "particles"} | {"particle": {**CAP}, "repulsion": {"strength": 1.0,
                                                                                                  "range": 0.5}}
    assert _has(_problems(data), "repulsion", "acts between particles")


def test_campaign_sweeps_particles_by_index_and_refuses_particle_keys(tmp_path):
    """A campaign over a [[particles]] scene sweeps ``particles.<i>.<key>``; ``particle.center``
    (which would add a [particle]) and ``x_over_d`` (which moves the one [particle]) are refused
    before any run, each naming the key. (A plugin's measure: the built-in ones read one particle
    and are refused on such a scene, tests/test_campaign_hooks.py.)"""
    base = tmp_path / "two.toml"
    base.write_text('[domain]\nwalls = "none"\n[solver]\nkind = "bead"\nmobility = "rpy"\n[run]\nsteps = 5\n'
                    + "".join('[[particles]]\nkind = "capsule"\nn_vertices = 42\nbead_radius = 0.2\n'
                              f"center = [{x}, 0.0, 0.0]\n" for x in (-4.0, 4.0)))

    def campaign(sweep):
        path = tmp_path / "c.toml"
        path.write_text(f'[campaign]\nname = "c"\nmeasure = "campaign_fixtures:measure_ok"\nbase = "{base.name}"\n'
                        f'output = "out"\n[sweep]\n{sweep}\n')
        return load_campaign(path, plugins=["campaign_fixtures:measure_ok"])

    specs = campaign('"particles.1.center" = [[5.0, 0.0, 0.0], [6.0, 0.0, 0.0]]').expand(device="cpu")
    assert [s.scene["particles"][1]["center"] for s in specs] == [[5.0, 0.0, 0.0], [6.0, 0.0, 0.0]]
    assert all(s.scene["particles"][0]["center"] == [-4.0, 0.0, 0.0] for s in specs)
    with pytest.raises(SceneError) as exc:
        campaign('"particle.center" = [[5.0, 0.0, 0.0]]').expand(device="cpu")
    assert any(k.endswith(": particles") and "not both" in r for k, _, r in exc.value.problems)
    with pytest.raises(SceneError) as exc:
        campaign("x_over_d = [0.1]").expand(device="cpu")
    assert any(k.endswith(": x_over_d") and "particles.<i>.center" in r for k, _, r in exc.value.problems)
