"""The accuracy study (validation.studies.accuracy, validation.running.scaling): resolution scaling keeps every
dimensionless group; Hasimoto's periodic drag; the settings table, the observed order and the
recommendation on synthetic data with a known answer; the whole study end to end in reduced form."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from validation.analysis import analytic
from validation.studies import accuracy as study
from validation.campaigns import load_campaign
from validation.running.scaling import scale_scene
from validation.running.scene import scene_from_dict

from campaign_fixtures import write_campaign

SCENES = Path(__file__).resolve().parents[1] / "scenes"

SHEAR = {
    "meta": {"name": "s"},
    "domain": {"walls": "two", "d": 16, "length_y": 28, "length_z": 28},
    "flow": {"kind": "shear", "gammadot": 0.002},
    "particle": {"kind": "capsule", "n_vertices": 162, "edge_length": 1.0, "shear_modulus": 0.0221,
                 "bending": 0.0055, "volume_modulus": 0.2, "area_modulus": 0.05, "center": [1.0, 14.0, 14.0]},
    "external_force": {"F_g": -3e-3},
    "solver": {"kind": "lbm", "tau": 1.0},
    "run": {"steps": 8000},
    "output": {"every": 25, "fields_every": 1000},
}


def _groups(sc):
    """The dimensionless groups of a (validated) shear scene."""
    p, dom = sc.particle, sc.domain
    R, eta, nu = p.radius(), sc.solver.viscosity(), sc.solver.viscosity() / sc.solver.rho0
    gd, G = sc.flow.gammadot, p.shear_modulus
    return {"R/d": R / dom.d, "Ly/R": dom.length_y / R, "Lz/R": dom.length_z / R, "xc/d": p.center[0] / dom.d,
            "Re_p": gd * R**2 / nu, "Ca": eta * gd * R / G, "kappa": p.bending / (G * R**2),
            "k_v": p.volume_modulus * R / G, "k_a": p.area_modulus / G,
            "F": sc.external_force.F_g / (eta * gd * R**2), "strain": gd * sc.run.steps,
            "out": gd * sc.output.every, "fields": gd * sc.output.fields_every}


@pytest.mark.parametrize("s", [1.5, 2.0, 4.0])
def test_scale_keeps_every_dimensionless_group(s):
    base = scene_from_dict(copy.deepcopy(SHEAR))
    scaled = copy.deepcopy(SHEAR)
    scale_scene(scaled, s)
    sc = scene_from_dict(scaled)
    g0, g1 = _groups(base), _groups(sc)
    for k in g0:  # output cadences are whole steps: rounded up
        assert g1[k] == pytest.approx(g0[k], rel=1e-12 if k not in ("out", "fields") else 0.02), k
    assert sc.lattice_shape() == tuple(int(round(n * s)) for n in base.lattice_shape())


def test_scale_refuses_bead_scenes_and_bad_factors():
    bead = copy.deepcopy(SHEAR) | {"solver": {"kind": "bead"}}
    with pytest.raises(ValueError, match="LBM scenes only"):
        scale_scene(bead, 2.0)
    for bad in (0, -1.0, float("nan"), True, "2"):
        with pytest.raises(ValueError, match="scale must be a positive number"):
            scale_scene(copy.deepcopy(SHEAR), bad)


def test_campaign_derived_scale_key(tmp_path):
    """``scale`` as a campaign sweep key gives the scaled scene; a bad value is refused naming it."""
    path = write_campaign(tmp_path, "[sweep]\nscale = [1.0, 2.0]\n", name="c",
                          measure="validation.studies.accuracy:measure_accuracy", base=SCENES / "shear_capsule_lbm.toml")
    specs = load_campaign(path).expand("cpu", tmp_path / "out")
    assert [s.scene["domain"]["d"] for s in specs] == [16.0, 32.0]
    assert [s.scene["run"]["steps"] for s in specs] == [8000, 32000]
    assert specs[1].scene["flow"]["gammadot"] == pytest.approx(0.0005)
    path.write_text(path.read_text().replace("scale = [1.0, 2.0]", "scale = [1.0, -2.0]"))
    with pytest.raises(Exception, match="scale"):
        load_campaign(path).expand("cpu", tmp_path / "out")


def test_hasimoto_limits_and_inverse():
    F, eta = 1e-3, 1.0 / 6.0
    stokes = F / (6 * math.pi * eta * 3.0)
    # dilute limit: Stokes; the leading correction is -1.7601 c^(1/3) = -2.8373 R / L
    for L in (1e3, 1e4):
        u = float(analytic.hasimoto_velocity(F, 3.0, L, eta))
        assert (u / stokes - 1) == pytest.approx(-1.7601 * (4 * math.pi / 3) ** (1 / 3) * 3.0 / L, rel=1e-3)
    for R, L in ((3.3, 16.0), (4.0, 24.0), (1.0, 50.0)):
        u = analytic.hasimoto_velocity(F, R, L, eta)
        assert analytic.hasimoto_radius(u, F, L, eta) == pytest.approx(R, rel=1e-9)
        assert analytic.hasimoto_radius(-u, -F, L, eta) == pytest.approx(R, rel=1e-9)  # signed alike
    with pytest.raises(ValueError, match="same sign"):
        analytic.hasimoto_radius(1e-5, -1e-3, 16.0, eta)


def _row(variant, F, vm, D=0.1, Ca=0.05, sec=1e-3, steps=1000, **extra):
    return {"status": "ok", "variant": variant, "F_g": F, "force_sign": 1 if F > 0 else -1, "vm": vm, "vm_se": 1e-9,
            "x_mean_over_d": 0.0, "D_mean": D, "Ca_local": Ca, "D_ratio": D / (25 / 12 * Ca),
            "vm_leading": 5 / 96 * abs(F) * Ca / (math.pi * (1 / 6) * 3.32) if F < 0 else -5 / 96 * abs(F) * Ca / (math.pi / 6 * 3.32),
            "wall_seconds": 2.0, "sec_per_step": sec, "sec_per_step_min": 0.9 * sec, "sec_per_step_max": 1.1 * sec,
            "steps": steps, "nodes": 100, "n_vertices": 162, "array_bytes": 1000, "device": "cpu"} | extra


def test_settings_table_on_synthetic_rows():
    """v_odd is the F-odd part of the pair; errors are against the knob's reference; the base
    variant is a point of every knob; cost is seconds per step times steps."""
    rows = [_row("base", -1e-3, 3e-6, D=0.1), _row("base", 1e-3, 1e-6, D=0.1),
            _row("delta.2pt", -1e-3, 2.2e-6, D=0.09), _row("delta.2pt", 1e-3, 0.2e-6, D=0.09),
            _row("precision.float64", -1e-3, 3.1e-6, D=0.1, sec=2e-3), _row("precision.float64", 1e-3, 1.1e-6, D=0.1, sec=2e-3)]
    opts = {"base": {"delta": "4pt", "precision": "float32"}, "reference": {"precision": "float64"}}
    st = study.settings_table(rows, ["force_sign"], opts, "synthetic")
    by = {(s["knob"], s["value"]): s for s in st}
    assert set(by) == {("delta", "4pt"), ("delta", "2pt"), ("precision", "float32"), ("precision", "float64")}
    assert by["delta", "4pt"]["v_odd"] == pytest.approx(1e-6)  # (3e-6 - 1e-6) / 2
    assert by["delta", "2pt"]["v_odd"] == pytest.approx(1e-6)
    assert by["delta", "2pt"]["err_D_ratio"] == pytest.approx(0.09 / 0.1 - 1)  # reference: the base value, 4pt
    assert by["precision", "float32"]["err_v_odd"] == pytest.approx(0.0)
    assert by["precision", "float32"]["err_D_ratio"] == pytest.approx(0.0)
    assert by["delta", "2pt"]["err_D_ratio_theory"] == pytest.approx(0.09 / (25 / 12 * 0.05) - 1)
    assert by["precision", "float64"]["compute_seconds"] == pytest.approx(2.0)
    assert {x["primary"] for x in st} == {"v_odd"}  # the first observable every setting has
    st = study.settings_table(rows, ["force_sign"], opts | {"primary": "D_ratio"}, "synthetic")
    rec = study.recommend(st, tolerances=(0.05,))
    assert [r["observable"] for r in rec] == ["D_ratio"]
    d = rec[0]
    assert d["setting"] in ("base", "precision.float64") and abs(d["err"]) <= 0.05
    assert d["compute_seconds"] == pytest.approx(1.0)  # the cheaper of the two within 5 %


def test_settings_table_refuses_an_unknown_primary():
    with pytest.raises(ValueError, match="primary"):
        study.settings_table([], [], {"primary": "vm"}, "x")


def test_observed_order_recovers_a_known_power():
    ser = [{"value": s, "D_ratio": 0.9 + 0.4 * s**-2.0} for s in (1.0, 1.5, 2.0, 3.0)]
    p, f_inf = study.observed_order(ser, "D_ratio")
    assert p == pytest.approx(2.0, rel=1e-6) and f_inf == pytest.approx(0.9, rel=1e-6)
    ser = [{"value": s, "Rh_ratio": 1.0 + 0.7 / s} for s in (1.0, 2.0, 4.0)]
    assert study.observed_order(ser, "Rh_ratio")[0] == pytest.approx(1.0, rel=1e-6)
    assert math.isnan(study.observed_order(ser[:2], "Rh_ratio")[0])  # two points: no order
    # increments that grow with resolution: not in the asymptotic range, no order reported
    ser = [{"value": 1.0, "D_ratio": 1.05}, {"value": 1.5, "D_ratio": 1.03}, {"value": 2.0, "D_ratio": 0.989}]
    assert math.isnan(study.observed_order(ser, "D_ratio")[0])


def _setting(bench, knob, value, obs, v, se, secs, **extra):
    return {"benchmark": bench, "variant": f"{knob}.{value}", "setting": f"{knob}.{value}", "knob": knob,
            "value": value, "primary": obs, obs: v, f"{obs}_se": se, "compute_seconds": secs,
            "is_base": False} | extra


def _synthetic_study(rng):
    """A benchmark with a resolution series D(s) = 0.9 + 0.4 s^-2 + noise (known answer 0.9) and a
    kernel knob, and one whose only target is the theory (v_odd against v_leading)."""
    sig = 2e-3
    st = [_setting("synth", "scale", s, "D_ratio", 0.9 + 0.4 * s**-2.0 + rng.normal(0, sig), sig, 2.0 * s**4)
          for s in (1.0, 1.5, 2.0, 3.0, 4.0)]
    st.append(_setting("synth", "delta", "2pt", "D_ratio", 1.2, sig, 1.5))
    base = _setting("synth", "delta", "4pt", "D_ratio", st[0]["D_ratio"], sig, 2.0, is_base=True, variant="base",
                    setting="base")
    st += [base, base | {"knob": "mesh", "value": "162"}]  # the base setting: a point of every knob
    vl = 1e-6
    st += [_setting("theory", "window", "1x", "v_odd", vl * (1 + 3e-8), 1e-9, 3.0, v_leading=vl),  # 0 within 1 se
           _setting("theory", "window", "2x", "v_odd", vl * (1 + 1e-6), 1e-13, 6.0, v_leading=vl),  # 1e-6: below 1e-4
           _setting("theory", "walls", "one", "v_odd", vl, 0.0, 1.0, v_leading=vl)]  # exactly the theory
    return st


def test_targets_are_the_extrapolated_value_or_the_theory():
    """Each benchmark's errors are against f_inf of its resolution series (with its error) where
    it has one, else against theory; the finest scale gets a real, non-zero error with a bar."""
    st = _synthetic_study(np.random.default_rng(3))
    rows = {(t["benchmark"], t["observable"]): t for t in study.add_targets(st)}
    t = rows["synth", "D_ratio"]
    assert t["source"] == "extrapolated" and t["scales"] == "1, 1.5, 2, 3, 4"
    assert abs(t["value"] - 0.9) < 3 * t["se"] and 0 < t["se"] < 0.01
    assert rows["theory", "v_odd"]["source"] == "theory"
    finest = next(s for s in st if s["knob"] == "scale" and s["value"] == 4.0)
    assert finest["err_D_ratio_target"] != 0.0 and finest["err_D_ratio_target_se"] > 0.0
    assert abs(finest["err_D_ratio_target"] - (0.9 + 0.4 / 16) / 0.9 + 1) < 3 * finest["err_D_ratio_target_se"]
    kernel = next(s for s in st if s["knob"] == "delta" and s["value"] == "2pt")  # a knob of the same benchmark
    assert kernel["target_D_ratio"] == t["value"] and kernel["target_D_ratio_source"] == "extrapolated"
    assert kernel["err_D_ratio_target"] == pytest.approx(1.2 / t["value"] - 1)
    w = next(s for s in st if s["value"] == "2x")
    assert w["err_v_odd_target"] == pytest.approx(1e-6, rel=1e-6) and w["target_v_odd_se"] == 0.0


def test_pareto_figure_draws_the_target_as_a_band_and_clips_nothing(tmp_path):
    """No point sits on a floor: the axis reaches below every point and bar; an error zero within
    its bar is an upper limit, an exact zero is marked as such; the extrapolated target is a band
    (its relative error), not a point; the base setting is drawn once."""
    st = _synthetic_study(np.random.default_rng(3))
    study.add_targets(st)
    fig = study.pareto_figure(tmp_path, st, "test")
    assert Path(fig["png"]).exists() and Path(fig["pdf"]).exists()
    pts = {(p["benchmark"], p["setting"]): p for p in fig["points"]}
    assert len(pts) == len(fig["points"]) == 10  # 5 scales + 2pt + base (once) + 3 theory settings
    assert pts["synth", "base"]["knob"] == "base"
    finest = pts["synth", "scale.4.0"]
    assert finest["kind"] == "point" and finest["y"] > 0 and finest["err_se"] > 0 and finest["measured_se"]
    assert pts["theory", "window.1x"]["kind"] == "upper"
    assert pts["theory", "walls.one"]["kind"] == "zero"
    tiny = pts["theory", "window.2x"]
    assert tiny["kind"] == "point" and tiny["y"] == pytest.approx(1e-6, rel=1e-6)  # not lifted to 1e-4
    lo, hi = fig["ylim"]
    drawn = [p["y"] - p["err_se"] for p in fig["points"] if p["kind"] == "point"]
    drawn += [(p["y"] + p["err_se"]) / 3.0 for p in fig["points"] if p["kind"] == "upper"]
    assert lo < min(drawn) and hi > max(p["y"] + p["err_se"] for p in fig["points"] if p["kind"] != "zero")
    t = next(s for s in st if s["benchmark"] == "synth")
    assert fig["bands"] == {"synth": pytest.approx(t["target_D_ratio_se"] / t["target_D_ratio"])}


def test_replot_of_the_stored_h100_study(tmp_path):
    """The H100 resolution series stored in docs/bench redraws against its targets: D over s >= 1.5
    (s = 1 misfits the power law far beyond its error), R_h/R against the theory (no power law fits
    its precise values; the limit of the IBM's radius excess is R_h = R); every point carries its
    stored measurement error and a bar."""
    table = Path(__file__).resolve().parents[1] / "docs" / "bench" / "study_h100" / "accuracy.csv"
    res = study.replot(table, tmp_path)
    t = {(r["benchmark"], r["observable"]): r for r in res["targets"]}
    assert t["shear", "D_ratio"]["scales"] == "1.5, 2, 3, 4" and t["shear", "D_ratio"]["source"] == "extrapolated"
    assert t["shear", "D_ratio"]["value"] == pytest.approx(0.896, abs=1e-3)
    assert t["sediment", "Rh_ratio"]["source"] == "theory" and t["sediment", "Rh_ratio"]["value"] == 1.0
    assert res["device"] == "cuda:0" and len(res["points"]) == 10
    for p in res["points"]:
        assert p["kind"] == "point" and p["y"] > 0 and p["err_se"] > 0 and p["measured_se"]


def test_replot_into_a_page_redraws_its_tables_and_keeps_the_measurement_line(tmp_path, capsys):
    """``lbib study accuracy --replot TABLE --docs PAGE`` rewrites the device section's tables with
    the recomputed targets (the D target of the stored H100 table over s >= 1.5) and keeps the
    section's line naming where and when the runs were measured; the text around it is untouched."""
    table = Path(__file__).resolve().parents[1] / "docs" / "bench" / "study_h100" / "accuracy.csv"
    page = tmp_path / "docs" / "accuracy.md"
    page.parent.mkdir()
    page.write_text("# Accuracy\n\nbefore\n\n<!-- study:cuda:begin -->\nMeasured on **X** (`cuda:0`), "
                    "then.\n\nold tables\n<!-- study:cuda:end -->\n\nafter\n")
    assert study.main(["accuracy", "--replot", str(table), "--docs", str(page), "--out", str(tmp_path / "o")]) == 0
    text = page.read_text()
    assert text.startswith("# Accuracy\n\nbefore\n") and text.endswith("\nafter\n")
    section = text[text.index("<!-- study:cuda:begin -->"):text.index("<!-- study:cuda:end -->")]
    assert "Measured on **X** (`cuda:0`), then." in section and "old tables" not in section
    assert "| shear | D_ratio | extrapolated | 0.8964 |" in section and "| sediment | Rh_ratio | theory | 1 |" in section
    assert (page.parent / "figures" / "accuracy_pareto_cuda.png").is_file()


def test_step_timer_medians_blocks_after_the_first():
    from validation.studies.probes import StepTimer

    t = StepTimer(steps=100, device="cpu", n_blocks=5)
    assert t.period == 20
    t.marks = [(0, 0.0), (20, 5.0), (40, 5.2), (60, 5.5), (80, 5.7), (100, 6.1)]  # first block: compile
    med, lo, hi = t.seconds_per_step()
    assert (med, lo, hi) == pytest.approx((0.2 / 20 * 1.25, 0.01, 0.02))


TINY = """
[campaign]
name = "tiny_sediment"
measure = "validation.studies.accuracy:measure_sedimentation"
report = "validation.studies.accuracy:accuracy_report"
base = "{scene}"
output = "out/{{name}}"
[[variant]]
name = "base"
[[variant]]
name = "delta.2pt"
"solver.delta" = "2pt"
[report]
benchmark = "tiny"
base = {{ delta = "4pt" }}
"""


def test_study_end_to_end_reduced(tmp_path, monkeypatch):
    """A reduced study (a 42-vertex capsule sedimenting in a 10^3 periodic box, two kernels) runs
    through ``lbib study``: tables, Pareto figure, recommendation, and the docs section. The 4-point
    kernel's capsule is hydrodynamically larger than the 2-point one's (the kernel widens the
    particle by about its half-width), and both are larger than the mesh radius."""
    scene = tmp_path / "scene.toml"
    text = (SCENES / "sediment_capsule_lbm.toml").read_text()
    text = (text.replace("n_vertices = 162", "n_vertices = 42").replace("edge_length = 1.0", "edge_length = 1.2")
            .replace("length_x = 16", "length_x = 10").replace("length_y = 16", "length_y = 10")
            .replace("length_z = 16", "length_z = 10").replace("center = [0.0, 8.0, 8.0]", "center = [0.0, 5.0, 5.0]")
            .replace("steps = 1200", "steps = 400"))
    scene.write_text(text)
    sdir = tmp_path / "study"
    sdir.mkdir()
    (sdir / "tiny.toml").write_text(TINY.format(scene=scene))
    monkeypatch.setitem(study.STUDIES, "tiny", sdir)
    docs = tmp_path / "accuracy.md"
    docs.write_text("# Accuracy\n\nhand-written text stays\n")
    out = tmp_path / "out"
    rc = study.main(["tiny", "--device", "cpu", "--out", str(out), "--docs", str(docs), "--executor", "local",
                     "--no-progress"])
    assert rc == 0
    for f in ("accuracy.csv", "accuracy.h5", "pareto.png", "study.md", "recommendation.csv",
              "tiny_sediment/settings.csv", "tiny_sediment/knobs_Rh_ratio.png"):
        assert (out / f).exists(), f
    from validation.campaigns import load_table

    table = load_table(out / "accuracy.h5")
    assert [t["knob"] for t in table] == ["delta", "delta"]
    r = {t["value"]: t["Rh_ratio"] for t in table}
    assert 1.0 < r["2pt"] < r["4pt"] < 1.6, r
    # no resolution series: the figure's errors are against the theory, R_h/R = 1, with the settling
    # speed's error carried through Hasimoto's drag
    for t in table:
        assert t["target_Rh_ratio_source"] == "theory" and t["err_Rh_ratio_target"] == pytest.approx(t["Rh_ratio"] - 1)
        assert 0 < t["Rh_ratio_se"] < 0.05 and t["err_Rh_ratio_target_se"] == pytest.approx(t["Rh_ratio_se"])
    assert "| tiny | Rh_ratio | theory | 1 |" in (out / "study.md").read_text()
    page = docs.read_text()
    assert "hand-written text stays" in page and "<!-- study:cpu:begin -->" in page
    # a second invocation replaces the section (nothing rerun) instead of appending another
    assert study.main(["tiny", "--device", "cpu", "--out", str(out), "--docs", str(docs), "--executor", "local",
                       "--no-progress"]) == 0
    assert docs.read_text().count("<!-- study:cpu:begin -->") == 1


def test_study_refuses_unknown_names(capsys):
    assert study.main(["nonsense", "--device", "cpu"]) == 2
    assert "study 'nonsense' unknown" in capsys.readouterr().err
    assert study.main(["accuracy", "--device", "cpu", "--only", "nope"]) == 2
    assert "nope" in capsys.readouterr().err


def test_the_accuracy_study_holds_the_projects_accuracy_campaigns():
    """The registry points at the project's campaigns/accuracy/: its six campaign files, each a valid
    campaign."""
    root = Path(study.__file__).resolve().parents[2]
    files = study.study_campaigns("accuracy")
    assert files == sorted((root / "campaigns" / "accuracy").glob("*.toml"))
    assert [f.stem for f in files] == ["comparison_bead", "comparison_lbm", "sediment_resolution",
                                       "sediment_settings", "shear_resolution", "shear_settings"]
    for f in files:
        load_campaign(f)


def test_a_study_without_campaigns_is_refused_and_leaves_the_docs(tmp_path, monkeypatch, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setitem(study.STUDIES, "empty", empty)
    docs = tmp_path / "accuracy.md"
    docs.write_text("# Accuracy\n\nhand-written text stays\n")
    assert study.main(["empty", "--device", "cpu", "--out", str(tmp_path / "out"), "--docs", str(docs)]) == 2
    assert "no campaign files" in capsys.readouterr().err
    assert docs.read_text() == "# Accuracy\n\nhand-written text stays\n"
    assert not (tmp_path / "out").exists()


def test_lbib_command_has_study_and_separate(capsys):
    """``lbib study`` and ``lbib separate`` are subcommands of the one command line, and refuse bad
    input with exit code 2 and a message naming it."""
    from validation import cli

    assert cli.main(["study", "nonsense", "--device", "cpu"]) == 2
    assert "nonsense" in capsys.readouterr().err
    assert cli.main(["separate", "/nonexistent/a.toml", "/nonexistent/b.toml", "--device", "cpu"]) == 2
    assert "/nonexistent/a.toml" in capsys.readouterr().err


def test_memory_probe_counts_the_bytes_of_live_arrays():
    """Allocating one more array of a known size raises the count by exactly that size; a view of
    it (same address) is not counted twice."""
    import warp as wp

    from validation.studies.probes import MemoryProbe

    def count():
        p = MemoryProbe("cpu")
        p.attach(None, None)
        return p.array_bytes

    before = count()
    a = wp.zeros(12345, dtype=wp.float64, device="cpu")
    view = a[:]  # noqa: F841 - a second wp.array object on the same allocation
    assert count() - before == 12345 * 8
    del a, view
    assert count() == before


def test_repeat_makes_identical_scenes_distinct_runs(tmp_path):
    """``repeat`` changes nothing in the scene but gives each repeat its own run; without it the
    same scene twice is refused."""
    from validation.campaigns import CampaignError

    path = write_campaign(tmp_path, "[sweep]\nrepeat = [0, 1, 2]\n", name="c",
                          measure="validation.studies.accuracy:measure_sedimentation", base=SCENES / "sediment_capsule_lbm.toml")
    specs = load_campaign(path).expand("cpu", tmp_path / "out")
    assert len({s.run_id for s in specs}) == 3
    assert specs[0].scene == specs[1].scene == specs[2].scene
    path.write_text(path.read_text().replace("repeat = [0, 1, 2]", '"run.steps" = [1200, 1200]'))
    with pytest.raises(CampaignError, match="same scene"):
        load_campaign(path).expand("cpu", tmp_path / "out")


def test_measure_accuracy_reports_the_batch_means_error_of_D(tmp_path):
    """D_ratio's standard error is the batch-means error of D over summarize's window (8 blocks),
    over (25/12) |Ca|: a short bead-model run in shear (42 beads)."""
    import tomllib

    import h5py

    from validation.analysis.measure import block_mean
    from validation.analysis.vm import N_BLOCKS

    scene = tomllib.loads((SCENES / "shear_capsule_bead.toml").read_text())
    scene["particle"] |= {"n_vertices": 42, "edge_length": 1.2}
    scene["run"], scene["output"] = {"steps": 600}, {"every": 5}
    out = study.measure_accuracy(scene, tmp_path, "cpu")
    with h5py.File(tmp_path / "run.h5") as f:
        t = f["observables/taylor_deformation/time"][:]
        D = f["observables/taylor_deformation/value"][:]
    k0 = int(np.searchsorted(t, out["t_start"]))
    m, se = block_mean(D[k0:], N_BLOCKS)
    assert out["D_mean"] == pytest.approx(m, rel=1e-12) and out["D_mean_se"] == pytest.approx(se, rel=1e-12)
    assert 0 < out["D_mean_se"] < out["D_mean"]
    assert out["D_ratio_se"] == pytest.approx(out["D_mean_se"] / (25 / 12 * abs(out["Ca_local"])))


@pytest.mark.parametrize("s", [2.0, 4.0])
def test_scale_keeps_the_groups_of_a_scene_of_two_particles(s):
    """``scale`` on the LBM pair-crossing scene ([[particles]], [repulsion]): each particle's Ca,
    reduced bending and volume stiffness, the repulsion's eps / G_s and r_c / R, the start and the box
    in units of R, Re and the strain stay; the particles' tables are scaled alike."""
    import tomllib

    data = tomllib.loads((SCENES / "two_capsules_shear_lbm_wide.toml").read_text())
    base = scene_from_dict(copy.deepcopy(data))
    scaled = copy.deepcopy(data)
    scale_scene(scaled, s)
    sc = scene_from_dict(scaled)

    def groups(x):
        p0, p1 = x.particles
        R, G, gd = p0.radius(), p0.shear_modulus, x.flow.gammadot
        eta, nu = x.solver.viscosity(), x.solver.viscosity() / x.solver.rho0
        return [gd * R * R / nu, eta * gd * R / G, p0.bending / (G * R * R), p0.volume_modulus * R / G,
                x.repulsion.strength / G, x.repulsion.range / R, *(np.subtract(p0.center, p1.center) / R),
                x.domain.d / R, x.domain.length_y / R, x.domain.length_z / R, gd * x.run.steps,
                p1.shear_modulus / G, p1.bending / p0.bending, p1.center[1] / R]

    np.testing.assert_allclose(groups(sc), groups(base), rtol=1e-12)
    assert sc.particles[0].radius() == pytest.approx(s * base.particles[0].radius(), rel=1e-12)
