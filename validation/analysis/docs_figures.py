"""The figures of docs/validation.md: which campaign report writes each one, and the copy that
refreshes them (``lbib figures``).

Each paper figure has one entry of :data:`FIGURES`: the name under ``docs/figures/``, the campaign
(its output directory name) and the file its report writes there. :func:`refresh` copies every
figure whose campaign output exists under ``runs_root`` (default ``out/``, where ``lbib campaign``
writes), and says which ones it did not find; nothing else is touched. The campaigns' reports draw
the figures (axis labels with units, legends, plain tick labels); this module only places them.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

__all__ = ["DocFigure", "FIGURES", "refresh"]


@dataclass(frozen=True)
class DocFigure:
    """One figure of the validation page: ``name`` (file under docs/figures/), ``campaign`` (the
    campaign's output directory name), ``source`` (the report's file there), ``paper`` (the paper
    figure it stands beside)."""

    name: str
    campaign: str
    source: str
    paper: str
    made_by: str = ""

    def how(self) -> str:
        """What writes the figure: ``made_by``, or the campaign of that name."""
        return self.made_by or f"python3 -m validation campaign campaigns/{self.campaign}.toml"


#: the validation page's figures, in the page's order
FIGURES = (
    DocFigure("fig1_6a_trajectories.png", "fig6a_trajectories", "trajectories.png", "Figs. 1 and 6(a)"),
    DocFigure("fig3_unbounded_poiseuille.png", "fig3_unbounded_poiseuille", "curves.png", "Fig. 3(a-d)"),
    DocFigure("fig4_sedimentation_wall.png", "fig4_sedimentation_wall", "curves.png", "Fig. 4"),
    DocFigure("fig5_walls_poiseuille.png", "fig5_walls_poiseuille", "curves.png", "Fig. 5"),
    DocFigure("fig6b_equilibrium.png", "fig6_equilibrium", "equilibrium.png", "Fig. 6(b)"),
    DocFigure("fig7_comparison.png", "comparison_quick", "comparison.png", "Fig. 7"),
    DocFigure("fig7_maximum.png", "fig7_maximum", "comparison.png", "Fig. 7 near its maximum (10 x the force)"),
    DocFigure("regime_map.png", "regime_map", "regime_map.png", "regime map (not in the paper)"),
    DocFigure("regime_paper_size.png", "regime_paper_size", "regime_map.png", "regime map at the paper's size",
              "validation.analysis.regime.regime_report on fig6_equilibrium's table (cuda profile) with the overlay "
              "of regime_lbm, written to regime_paper_size/ (docs/validation.md, section 7)"),
    DocFigure("regime_sizes.png", "regime_sizes", "regime_sizes.png", "the exponent of R/d in the regime boundary"),
    DocFigure("plateau_trajectories.png", "plateau_trajectories", "trajectories.png",
              "Figs. 1 and 6(a) above the regime boundary"),
    DocFigure("plateau_lbm.png", "plateau_lbm", "trajectories.png",
              "Figs. 1 and 6(a) above the regime boundary in both solvers (the reduced size)",
              "python3 -m validation campaign campaigns/plateau_lbm.toml --device cpu (the reduced size)"),
    DocFigure("plateau_lbm_paper.png", "plateau_lbm_paper", "trajectories.png",
              "Figs. 1 and 6(a) above the regime boundary, the LBM at the paper's size"),
    DocFigure("x_eq_force.png", "x_eq_force", "equilibrium.png", "x_eq against the force (why 0.85 d?)"),
    DocFigure("shear_cross_check.png", "shear_cross_check", "comparison.png", "linear shear (Sec. on shear)"),
    DocFigure("upstream_threshold.png", "upstream_threshold", "curves.png", "upstream threshold (last inequality)"),
    DocFigure("rbc_reversal.png", "rbc_reversal", "reversal.png", "the migration reversal with a red blood cell",
              "python3 -m validation campaign campaigns/rbc_reversal.toml --device cpu (the reduced size)"),
    DocFigure("rbc_tank_treading.png", "rbc_tank_treading", "tank_treading.png",
              "a red blood cell in shear against experiment: the tank-treading frequency (not in the paper)",
              "python3 -m validation campaign campaigns/rbc_tank_treading.toml --device cpu (the reduced size)"),
    DocFigure("pair_crossing.png", "pair_crossing", "pair_crossing.png",
              "two capsules crossing in shear against the rigid limit (not in the paper)",
              "python3 -m validation campaign campaigns/pair_crossing.toml --device cpu"),
    DocFigure("pair_crossing_lbm.png", "pair_crossing_lbm", "pair_crossing.png",
              "two capsules crossing in a wide channel's shear, LBM, against the rigid limit (not in the paper)",
              "python3 -m validation campaign campaigns/pair_crossing_lbm.toml --device cpu"),
)


def refresh(runs_root: str | Path = "out", docs_dir: str | Path = "docs/figures",
            figures=FIGURES) -> tuple[list[Path], list[DocFigure]]:
    """Copy each figure's report PNG from ``runs_root/<campaign>/<source>`` to
    ``docs_dir/<name>``. Returns (the paths written, the figures whose source was not found)."""
    root, dest = Path(runs_root), Path(docs_dir)
    dest.mkdir(parents=True, exist_ok=True)
    written, missing = [], []
    for f in figures:
        src = root / f.campaign / f.source
        if not src.is_file():
            missing.append(f)
            continue
        shutil.copyfile(src, dest / f.name)
        written.append(dest / f.name)
    return written, missing
