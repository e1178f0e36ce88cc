"""The migration reversal report (validation.analysis.reversal) on synthetic records whose drift is
odd in u0 by construction, and the campaign file campaigns/rbc_reversal.toml (expanded and
validated on both device kinds, nothing run)."""
import io
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from validation.analysis.reversal import drift_sign, reversal_pairs, reversal_report, write_reversal
from validation.analysis.reports import pair_runs
from validation.campaign import load_campaign
from validation.running.scene import scene_from_dict
from validation.running.solvers import preflight

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "campaigns" / "rbc_reversal.toml"
#: the synthetic drift v = A F_g u0 x + B F_g x + C x (x = x_c/d): A the part odd in u0, B the
#: force-induced part even in u0, C the force-independent part
A, B, C = 3e-3, 2e-6, -5e-7


def _rows(specs, a=A, b=B, c=C):
    rows = []
    for s in specs:
        x, F, u0 = s.sweep["x_over_d"], float(s.scene["external_force"]["F_g"]), float(s.sweep["flow.u0"])
        rows.append({"run_id": s.run_id, "label": s.label, "variant": s.variant, "x_over_d": x,
                     "flow.u0": u0, "force_sign": s.sweep["force_sign"], "F_g": F, "status": "ok",
                     "vm": a * F * u0 * x + b * F * x + c * x, "vm_se": 1e-10, "x_mean_over_d": x,
                     "D_mean": 0.05, "Ca_local": -0.1 * x * math.copysign(1.0, u0), "wall_seconds": 1.0})
    return rows


def test_reversal_pairs_recover_the_parts_odd_and_even_in_u0(tmp_path):
    """v_odd = -(A u0 + B)|F| x, so v_rev = -A |u0| |F| x and v_same = -B |F| x exactly; the C x
    part (even in F_g) drops out; with A |u0| > B the two directions have opposite signs."""
    camp = load_campaign(CAMPAIGN)
    specs = camp.expand("cpu", tmp_path)
    recs = reversal_pairs(pair_runs(_rows(specs), list(camp.sweep)))
    assert len(recs) == 3 * 3  # variants x positions, both directions joined
    F, u0 = 6e-3, 0.02
    for r in recs:
        x = r["x_over_d"]
        assert (r["F"], r["u0"]) == pytest.approx((F, u0))
        assert r["v_odd_anti"] == pytest.approx(-(A * u0 + B) * F * x, rel=1e-12)
        assert r["v_odd_par"] == pytest.approx(-(-A * u0 + B) * F * x, rel=1e-12)
        assert r["v_rev"] == pytest.approx(-A * u0 * F * x, rel=1e-12)
        assert r["v_same"] == pytest.approx(-B * F * x, rel=1e-9)
        assert (r["sign_anti"], r["sign_par"], r["reversed"]) == (-1, 1, 1)
        assert math.isnan(r["v_odd_x_anti"])  # no trajectory fits in these records
    # a drift even in u0 (A = 0): no reversal anywhere, v_rev = 0
    same = reversal_pairs(pair_runs(_rows(specs, a=0.0), list(camp.sweep)))
    assert all(r["reversed"] == 0 and r["v_rev"] == 0.0 and r["sign_anti"] == r["sign_par"] == -1 for r in same)


def test_drift_sign_reads_only_significant_drifts():
    assert drift_sign(3e-9, 1e-9) == 1 and drift_sign(-3e-9, 1e-9) == -1
    assert drift_sign(1.5e-9, 1e-9) == 0 and drift_sign(math.nan, 1e-9) == 0


def test_reversal_report_writes_table_csv_and_figure(tmp_path):
    camp = load_campaign(CAMPAIGN)
    specs = camp.expand("cpu", tmp_path)
    stream = io.StringIO()
    res = reversal_report(camp, SimpleNamespace(rows=_rows(specs), output_dir=tmp_path), "cpu", stream=stream)
    assert {p.name for p in res["paths"].values()} == {"reversal.csv", "reversal.png", "reversal.pdf"}
    lines = (tmp_path / "reversal.csv").read_text().splitlines()
    assert lines[0].startswith("# units: ") and lines[1].split(",")[:2] == ["variant", "x_over_d"]
    assert len(lines) == 2 + 9
    text = stream.getvalue()
    assert text.count(" yes") == 9 and "antiparallel" in text


def test_reversal_report_refuses_a_campaign_without_both_flow_directions(tmp_path):
    camp = load_campaign(CAMPAIGN)
    specs = camp.expand("cpu", tmp_path)
    keys = [k for k in camp.sweep if k != "flow.u0"]
    with pytest.raises(ValueError, match="flow.u0"):
        write_reversal(tmp_path, _rows(specs), keys, specs[0].scene)
    one_way = [r for r in _rows(specs) if r["flow.u0"] > 0]
    with pytest.raises(ValueError, match="both flow directions"):
        write_reversal(tmp_path, one_way, list(camp.sweep), specs[0].scene)


@pytest.mark.parametrize("kind, n_vertices, d, xs, u0", [
    ("cpu", 162, 20, {0.2, 0.4, 0.6}, 0.02), ("cuda:0", 642, 60, {0.2, 0.4, 0.6, 0.8}, 0.01)])
def test_rbc_reversal_campaign_expands_and_validates(kind, n_vertices, d, xs, u0):
    """Both flow directions at +-F_g, three methods, the Evans-Fung cell (axis along z) with the
    RBC scenes' reduced moduli; every LBM run keeps the disc 2 nodes or more from the wall (the
    4-point kernel's reach) and passes the preflight."""
    camp = load_campaign(CAMPAIGN)
    assert camp.report == "validation.analysis.reversal:reversal_report"
    specs = camp.expand(kind)
    assert len(specs) == 3 * len(xs) * 2 * 2
    assert {s.variant for s in specs} == {"lbm_surface", "lbm_interior", "bead_blake"}
    assert {s.sweep["x_over_d"] for s in specs} == xs
    assert {s.scene["flow"]["u0"] for s in specs} == {u0, -u0}
    for s in specs:
        sc = scene_from_dict(s.scene)
        p = sc.particle
        assert (p.shape, p.membrane_law, p.n_vertices, p.rotation_axis) == ("evans_fung", "skalak", n_vertices, None)
        R = p.equivalent_radius
        G = p.shear_modulus
        assert (p.bending / (G * R**2), p.volume_modulus * R / G, p.area_modulus / G, p.skalak_C) == pytest.approx(
            (0.005, 100.0, 10.0, 10.0), rel=2e-3)
        assert sc.domain.walls == "two" and sc.domain.d == d
        if sc.solver.kind == "lbm":
            assert d - abs(p.center[0]) - p.radius() >= 2.0
            preflight(sc)
        else:
            assert (sc.solver.mobility, p.bead_radius) == ("blake", 0.2)
