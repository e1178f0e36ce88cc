"""The pair-crossing observable (validation.analysis.pair_crossing) on synthetic trajectories with a
known answer: a fore-aft symmetric encounter (Delta x an even function of Delta y, as for rigid
spheres in Stokes shear) has zero asymmetry and zero net shift, a shifted one returns its shift, the
mirror point is interpolated; bad input is refused; the campaign measure is registered as one that
reads several particles, so pair_crossing.toml expands on its [[particles]] scene, and its measure and
report run end to end on a cheap form of the scene; the same for the LBM's pair_crossing_lbm.toml
(its two stiffnesses, and a tiny LBM run whose run.h5 holds both particles' series)."""
from pathlib import Path

import numpy as np
import pytest

from bead_model.particles.mesh import capsule_radius
from validation.analysis.pair_crossing import closest_vertex_gap, crossing_offsets
from validation.campaigns import hooks, load_campaign, run_campaign

ROOT = Path(__file__).resolve().parents[1]
R = 3.0


def _pair(dx_of_dy, dy):
    """Centres of mass of two particles whose difference is (dx_of_dy(dy), dy, 0) R, placed
    symmetrically about a point that drifts (the observable must see only the difference)."""
    d = np.stack([dx_of_dy(dy), dy, np.zeros_like(dy)], axis=1) * R
    mid = np.stack([0.3 * dy, 2.0 + dy, np.full_like(dy, -1.0)], axis=1)
    return mid + d / 2, mid - d / 2


def test_a_symmetric_encounter_has_no_asymmetry_and_no_shift():
    dy = np.linspace(-6.0, 6.0, 241)
    c0, c1 = _pair(lambda y: 2.0 + 0.3 * np.exp(-y ** 2 / 4), dy)
    out = crossing_offsets(c0, c1, R)
    assert out["dx0_over_R"] == pytest.approx(2.0 + 0.3 * np.exp(-9.0), rel=1e-12)
    assert out["asymmetry_over_R"] == pytest.approx(0.0, abs=1e-12)
    assert out["shift_over_R"] == pytest.approx(0.0, abs=1e-12)
    assert out["dy_end_over_R"] == pytest.approx(6.0)
    # the closest approach: |Delta| = 2.3 R at Delta y = 0
    assert out["min_gap_over_R"] == pytest.approx(0.3, abs=1e-12)


def test_an_irreversible_encounter_returns_its_shift_and_the_mirror_is_interpolated():
    """Delta x = 1 + 0.2 (1 + tanh(Delta y)) (a step of 0.4 R across the crossing), sampled so
    that no record falls on the mirror point Delta y = +5.3: the linear interpolation between the
    two records around it is exact for a linear Delta x there, and tanh is flat to 1e-4."""
    dy = np.concatenate([np.linspace(-5.3, 5.0, 104), [5.6, 8.0]])
    c0, c1 = _pair(lambda y: 1.0 + 0.2 * (1 + np.tanh(y)), dy)
    out = crossing_offsets(c0, c1, R)
    assert out["shift_over_R"] == pytest.approx(0.4, abs=1e-4)
    assert out["asymmetry_over_R"] == pytest.approx(0.4, abs=1e-4)
    assert out["dy_end_over_R"] == pytest.approx(8.0)


def test_a_run_that_ends_before_the_mirror_point_has_no_mirror():
    dy = np.linspace(-6.0, 3.0, 50)
    c0, c1 = _pair(lambda y: 2.0 + 0 * y, dy)
    out = crossing_offsets(c0, c1, R)
    assert np.isnan(out["dx_mirror_over_R"]) and np.isnan(out["asymmetry_over_R"])
    assert out["shift_over_R"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("c0, c1, radius, words", [
    (np.zeros((5, 2)), np.zeros((5, 2)), 1.0, "(M, 3)"),
    (np.zeros((1, 3)), np.zeros((1, 3)), 1.0, "M >= 2"),
    (np.zeros((4, 3)), np.ones((4, 3)), 0.0, "R must be > 0"),
    (np.zeros((4, 3)), np.zeros((4, 3)), 1.0, "Delta y = 0"),
])
def test_bad_series_are_refused(c0, c1, radius, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        crossing_offsets(c0, c1, radius)


def test_the_measure_reads_several_particles_and_the_campaign_expands():
    target = hooks.MEASURES["measure_pair_crossing"]
    assert target in hooks.SEVERAL_PARTICLES and not hooks.reads_one_particle(target)
    specs = load_campaign(ROOT / "campaigns" / "pair_crossing.toml").expand("cpu")
    assert len(specs) == 4 and all(len(s.scene["particles"]) == 2 for s in specs)
    stiff = [s for s in specs if s.variant == "Ca0.01"]
    assert {s.scene["particles"][0]["shear_modulus"] for s in stiff} == {1.0}
    # Ca = eta gammadot R / G_s ten times smaller in the stiff variant, same flow
    assert {s.scene["flow"]["gammadot"] for s in specs} == {0.003}
    assert sorted(abs(s.scene["particles"][0]["center"][0] - s.scene["particles"][1]["center"][0])
                  for s in specs) == [1.66, 1.66, 6.64, 6.64]


def _run_small(tmp_path, scene: str, tail: str):
    """Run a one-run campaign of the pair-crossing measure and report on ``scene`` with 42-vertex
    capsules, ``tail`` its [sweep] or [[variant]] text; returns (the ok row, the output folder)."""
    base = (ROOT / "scenes" / scene).read_text().replace("n_vertices = 162", "n_vertices = 42")
    (tmp_path / "two.toml").write_text(base)
    (tmp_path / "c.toml").write_text(
        '[campaign]\nname = "pc"\nmeasure = "measure_pair_crossing"\nreport = "pair_crossing_report"\n'
        'base = "two.toml"\noutput = "out"\n' + tail)
    res = run_campaign(tmp_path / "c.toml", device="cpu", executor="local", progress=False,
                       output=tmp_path / "out")
    (row,) = [r for r in res.rows if r["status"] == "ok"]
    return row, Path(res.output_dir)


def test_the_campaign_measures_and_reports_a_short_crossing(tmp_path):
    """pair_crossing.toml's measure and report end to end on a cheap form of its scene (42-vertex
    capsules, 300 steps, one run): the row holds the offsets of the run's own run.h5 (the start's
    Delta x_0 = 2 x 0.9 / R, R the 42-vertex mesh's volume-equivalent radius), and the report writes
    its table and figure."""
    row, out = _run_small(tmp_path, "two_capsules_shear_bead.toml",
                          '[sweep]\n"run.steps" = [300]\n"output.every" = [30]\n'
                          '"particles.0.center" = [[0.9, -6.0, 0.0]]\n"particles.1.center" = [[-0.9, 6.0, 0.0]]\n'
                          'mode = "zip"\n')
    assert row["records"] == 11 and 1.0 < row["R"] < 1.66  # inside the icosphere's circumradius
    assert row["dx0_over_R"] == pytest.approx(1.8 / row["R"], rel=1e-9)
    assert row["Ca"] == pytest.approx(1.0 * 0.003 * row["R"] / 0.1, rel=1e-12)
    assert np.isnan(row["dx_mirror_over_R"])  # 300 steps: still approaching
    assert (out / "pair_crossing.csv").is_file() and (out / "pair_crossing.png").is_file()


def test_the_lbm_campaign_expands_to_the_two_stiffnesses_of_one_no_contact_start():
    """pair_crossing_lbm.toml: Ca = eta gammadot R / G_s = 0.1 and 0.01 (eta = (tau - 1/2)/3 = 1/6,
    R = 3.32 the icosphere's), the moduli and the repulsion in the bead scene's ratios to G_s, the
    same no-contact start (Delta x_0 = 6.64 = 2 R, Delta y_0 = -19.92 = -6 R), the wall speed
    gammadot d within the lattice's 0.08."""
    specs = {s.variant: s.scene for s in load_campaign(ROOT / "campaigns" / "pair_crossing_lbm.toml").expand("cpu")}
    assert sorted(specs) == ["Ca0.01", "Ca0.1"]
    for want_ca, sc in ((0.1, specs["Ca0.1"]), (0.01, specs["Ca0.01"])):
        assert sc["solver"]["kind"] == "lbm" and sc["solver"]["tau"] == 1.0
        p0, p1 = sc["particles"]
        G = p0["shear_modulus"]
        assert {k: p1[k] for k in ("shear_modulus", "bending", "volume_modulus")} == \
            {k: p0[k] for k in ("shear_modulus", "bending", "volume_modulus")}
        assert (1 / 6) * sc["flow"]["gammadot"] * 3.32 / G == pytest.approx(want_ca, rel=1e-3)
        assert p0["bending"] / G == pytest.approx(0.05) and p0["volume_modulus"] / G == pytest.approx(20.0)
        assert sc["repulsion"]["strength"] / G == pytest.approx(2.0)
        assert np.subtract(p0["center"], p1["center"]) == pytest.approx([6.64, -19.92, 0.0])
        assert sc["flow"]["gammadot"] * sc["domain"]["d"] <= 0.08 + 1e-12


def test_the_lbm_campaigns_cuda_profile_is_the_cpu_one_at_two_and_four_times_the_resolution():
    """The cuda profile is the resolution series: every length in lattice spacings x 2 and x 4 (R 3.32
    -> 6.64 -> 13.28, N 162 -> 642 -> 2562 at edge 1), every dimensionless group of the cpu profile
    kept: Re = gammadot R^2 / nu, Ca = eta gammadot R / G_s, kappa / (G_s R^2), k_v R / G_s,
    eps / G_s, the repulsion's cutoff, the start and the box in units of R, and the shear strain
    gammadot t of the run."""
    camp = load_campaign(ROOT / "campaigns" / "pair_crossing_lbm.toml")
    nu = 1.0 / 6.0  # tau = 1

    def groups(sc):
        p0, p1 = sc["particles"]
        R, G, gd = capsule_radius(p0["n_vertices"], p0["edge_length"]), p0["shear_modulus"], sc["flow"]["gammadot"]
        return np.array([gd * R * R / nu, nu * gd * R / G, p0["bending"] / (G * R * R), p0["volume_modulus"] * R / G,
                         sc["repulsion"]["strength"] / G, sc["repulsion"]["range"] / R,
                         *(np.subtract(p0["center"], p1["center"]) / R),
                         sc["domain"]["d"] / R, sc["domain"]["length_y"] / R, sc["domain"]["length_z"] / R,
                         gd * sc["run"]["steps"], p1["shear_modulus"] / G])

    cpu = {s.variant: s.scene for s in camp.expand("cpu")}
    cuda = [(s.variant, s.scene) for s in camp.expand("cuda:0")]
    assert sorted({v for v, _ in cuda}) == sorted(cpu) and len(cuda) == 2 * len(cpu)
    seen = set()
    for name, sc in cuda:
        p0 = sc["particles"][0]
        s = sc["domain"]["d"] / cpu[name]["domain"]["d"]
        assert (s, p0["n_vertices"], p0["edge_length"]) in ((2.0, 642, 1.0), (4.0, 2562, 1.0))
        seen.add((name, s))
        np.testing.assert_allclose(groups(sc), groups(cpu[name]), rtol=1e-9)
    assert len(seen) == 4


def test_the_lbm_campaign_measures_two_particles_of_a_tiny_run(tmp_path):
    """pair_crossing_lbm.toml's measure and report on a tiny form of its scene (42-vertex capsules,
    a 16 x 24 x 12 lattice, 100 steps): the row holds the offsets of both particles' centre-of-mass
    series in the LBM run's run.h5 (Delta x_0 = 3 / R, Delta y closing at the shear's relative
    speed), Ca from the LBM's eta = 1/6, and the report writes its table and figure."""
    row, out = _run_small(tmp_path, "two_capsules_shear_lbm_wide.toml",
                          '[[variant]]\nname = "tiny"\n"run.steps" = 100\n"output.every" = 20\n'
                          '"output.fields_every" = 100\n"domain.d" = 8\n"domain.length_y" = 24\n"domain.length_z" = 12\n'
                          '"particles.0.center" = [1.5, 9.0, 6.0]\n"particles.1.center" = [-1.5, 15.0, 6.0]\n')
    assert row["records"] == 6 and 1.0 < row["R"] < 1.66
    assert row["dx0_over_R"] == pytest.approx(3.0 / row["R"], rel=1e-9)
    # both series move: the pair closes in along the flow by about gammadot Delta x t = 0.6
    assert row["dy_end_over_R"] * row["R"] + 6.0 == pytest.approx(0.002 * 3.0 * 100, rel=0.1)
    assert row["Ca"] == pytest.approx((1 / 6) * 0.002 * row["R"] / 0.01107, rel=1e-12)
    assert np.isnan(row["dx_mirror_over_R"])  # 100 steps: still approaching
    # the membranes' closest vertices: at least the centres' gap less the capsules' extent, never
    # within the repulsion's cutoff in a start this far apart (0.75, the scene's)
    assert row["repulsion_range"] == 0.75
    assert 0.75 < row["min_vertex_gap"] < np.hypot(3.0, 6.0)
    assert (out / "pair_crossing.csv").is_file() and (out / "pair_crossing.png").is_file()


def test_the_closest_vertex_gap_of_two_point_sets_over_records():
    """Two square grids of vertices facing each other across x: the gap of their facing planes at
    each record, smallest at the record where they come closest; a record count mismatch is refused."""
    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0), indexing="ij"), axis=-1).reshape(-1, 2)
    plane = np.concatenate([np.zeros((len(g), 1)), g], axis=1)  # x = 0
    back = plane - np.array([1.0, 0.0, 0.0])  # a second layer behind, never the closest
    x0 = np.concatenate([plane, back])
    gaps = [2.5, 0.8, 1.7]
    x1 = np.stack([x0 * np.array([-1.0, 1.0, 1.0]) + np.array([d, 0.3, 0.0]) for d in gaps])
    x0s = np.repeat(x0[None], 3, axis=0)
    assert closest_vertex_gap(x0s, x1) == pytest.approx(np.hypot(0.8, 0.3), rel=1e-12)
    assert closest_vertex_gap(x0s[:1], x1[:1]) == pytest.approx(np.hypot(2.5, 0.3), rel=1e-12)
    with pytest.raises(ValueError, match="same T"):
        closest_vertex_gap(x0s[:2], x1)
