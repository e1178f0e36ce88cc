"""Figures (matplotlib's Figure without pyplot, so no backend is chosen for the caller): written
atomically as PNG."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
from matplotlib.figure import Figure

from .io.atomic import atomic_path


def plot_trajectory(h5_path: str | Path, png_path: str | Path) -> Path:
    """Plot a run's centre-of-mass trajectory from its H5MD file.

    Left: lateral position x_c(t) (paper frame, x wall-normal) with the walls when present; right:
    x_c against y_c (the trajectory in the flow plane, as in the paper's Fig. 1 and 6(a)).
    Reads ``/observables/center_of_mass`` (T, 3) (several particles: each
    ``/observables/<particle group>/center_of_mass``, one labelled line each) and
    ``/parameters/scene``. Returns the PNG path.
    """
    with h5py.File(h5_path, "r") as f:
        obs = f["observables"]
        names = [None] if "center_of_mass" in obs else [g for g in f["particles"] if f"{g}/center_of_mass" in obs]
        tracks = []
        for g in names:
            com = obs["center_of_mass" if g is None else f"{g}/center_of_mass"]
            tracks.append((g, com["time"][:], com["value"][:]))
        scene = json.loads(f["parameters/scene"][()])
        lu = f["parameters"].attrs.get("unit_length", "")
        tu = f["parameters"].attrs.get("unit_time", "")
    d, walls = scene["domain"]["d"], scene["domain"]["walls"]
    fig = Figure(figsize=(9, 3.6), constrained_layout=True)
    a, b = fig.subplots(1, 2)
    for k, (g, t, x) in enumerate(tracks):
        color = "C3" if g is None else f"C{k}"
        a.plot(t, x[:, 0], color=color, label=g)
        b.plot(x[:, 0] / d, x[:, 1], color=color, label=g)
    a.set_xlabel(f"t [{tu}]")
    a.set_ylabel(f"x_c [{lu}]")
    b.set_xlabel("x_c / d")
    b.set_ylabel(f"y_c [{lu}]")
    if names != [None]:
        b.legend(fontsize=8)
    if walls != "none":
        for xw in ([-d, d] if walls == "two" else [-d]):
            a.axhline(xw, color="k", lw=2)
            b.axvline(xw / d, color="k", lw=2)
    fig.suptitle(f"{scene['meta']['name']}: {scene['meta']['description']}", fontsize=9)
    with atomic_path(png_path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return Path(png_path)
