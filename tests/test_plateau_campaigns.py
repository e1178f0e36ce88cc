"""The paper-size LBM plateau campaign sits at the bead model's plateau point.

``campaigns/plateau_lbm_paper.toml`` runs the LBM at other units than ``plateau_trajectories.toml``
(tau = 3.5, u0 = 0.017 against the bead model's eta = 1, u0 = 0.2), with its moduli and force worked
out by hand so that the dimensionless groups are the bead point's. These tests expand both campaigns'
cuda profiles and compare the groups of :mod:`validation.analysis.groups` (Ca on G_s), so a slip in
those hand-set numbers fails here rather than in a GPU run.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from validation.analysis.groups import capillary_numbers, collapse_ratio, scene_parameters
from validation.campaign import load_campaign

CAMPAIGNS = Path(__file__).resolve().parents[1] / "campaigns"


def _groups(name: str, device: str = "cuda") -> list[dict]:
    runs = load_campaign(CAMPAIGNS / f"{name}.toml").expand(device=device, output="/tmp/unused")
    out = []
    for r in runs:
        p = scene_parameters(r.scene)
        ca_flow, ca_f = capillary_numbers(p["u0"], p["F_g"], p["eta"], p["R"], p["d"], p["G"])
        out.append({"u0": p["u0"], "ca_flow": ca_flow, "ca_f": ca_f, "r_over_d": p["R"] / p["d"],
                    "lam": collapse_ratio(ca_flow, ca_f, p["R"] / p["d"]),
                    "solver": p["solver"], "x": r.sweep.get("x_over_d"), "eta": p["eta"], "d": p["d"]})
    return out


def test_the_paper_size_lbm_plateau_has_the_bead_plateau_points_groups():
    bead = [g for g in _groups("plateau_trajectories") if g["u0"] > 0]
    lbm = _groups("plateau_lbm_paper")
    assert {g["solver"] for g in lbm} == {"lbm"} and {g["solver"] for g in bead} == {"bead"}
    ref = bead[0]
    assert ref["lam"] == pytest.approx(1.30, rel=0.01)  # the point docs/validation.md section 10 names
    for g in lbm:
        assert g["r_over_d"] == pytest.approx(ref["r_over_d"], rel=1e-12)  # the same capsule and channel
        assert abs(g["ca_flow"]) == pytest.approx(abs(ref["ca_flow"]), rel=0.01)
        assert g["ca_f"] == pytest.approx(ref["ca_f"], rel=0.01)
        assert g["lam"] == pytest.approx(ref["lam"], rel=0.01)
    # upward (antiparallel) runs on either side of the bead plateau (0.40-0.45 d), one downward run
    up = sorted(g["x"] for g in lbm if g["ca_flow"] > 0)
    down = [g["x"] for g in lbm if g["ca_flow"] < 0]
    assert up[0] < 0.40 and up[-1] > 0.45 and len(down) == 1


def test_the_paper_size_lbm_plateau_runs_near_the_stokes_regime():
    """Re = u0 d / nu of order 1 (the LBM's boundary was measured at Re = 0.97) and a runtime of the
    bead runs' t |u0| / d."""
    lbm = _groups("plateau_lbm_paper")
    spec = load_campaign(CAMPAIGNS / "plateau_lbm_paper.toml").expand(device="cuda", output="/tmp/unused")
    bead_spec = load_campaign(CAMPAIGNS / "plateau_trajectories.toml").expand(device="cuda", output="/tmp/unused")
    for g, r in zip(lbm, spec):
        nu = g["eta"]  # rho = 1 in lattice units
        assert 0.5 < abs(g["u0"]) * g["d"] / nu < 1.5
        lbm_span = r.scene["run"]["steps"] * abs(g["u0"]) / g["d"]  # dt = 1
        b = bead_spec[0].scene
        bead_span = b["run"]["steps"] * b["solver"]["dt"] * abs(b["flow"]["u0"]) / b["domain"]["d"]
        assert lbm_span == pytest.approx(bead_span, rel=0.02)
