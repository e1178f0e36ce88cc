"""The run-time watchdog of a simulation: device reductions, one small copy, the verdict.

A check (``Simulation.check``, every ``run.check_every`` steps and before any output) resets one
small float64 *watch array* on the device, launches the reduction kernels of the layers that own the
data (:func:`lbib.watchdog.eval_fluid_watch` over the populations and the IBM box,
:func:`bead_model.particles.watchdog.eval_particle_watch` over the vertices and triangles: one
launch each), copies the array to the host once (``WATCH_SLOTS`` x M float64, 1.5-3 KiB: the only
host synchronisation of a check) and compares the reduced values with :class:`WatchdogLimits`.

The checks (:data:`CHECKS`, the registry; every one that fails is named in the cause, with its values):
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from bead_model.watch import reduce_watch, watch_init
from lbib.fluid import MAX_LATTICE_SPEED

#: check name -> what it trips on
CHECKS = {
    "populations_finite": "a NaN or infinity in the lattice populations (counted per cell)",
    "positions_finite": "a NaN or infinity in a vertex / bead position",
    "lattice_speed": "max |u| over the lattice above WatchdogLimits.max_speed",
    "ibm_box": "the particle outgrew the fused IBM's marking/force box (sticky flag), or its current "
               "bounding box no longer fits the box",
    "triangles": "an inverted membrane triangle (normal against its neighbours') or a degenerate one "
                 "(area below WatchdogLimits.min_area_ratio of its reference area)",
    "volume": "|V/V0 - 1| of the enclosed volume above WatchdogLimits.volume_drift",
    "walls": "a bead within one bead radius of a wall (bead model; the Blake mobility's validity)",
}
__doc__ += "\n".join(f"- ``{k}``: {v};" for k, v in CHECKS.items()) + "\n"

SPEED_FACTOR = 1.5
"""The lattice-speed check trips above ``SPEED_FACTOR * MAX_LATTICE_SPEED``: the scene validator
admits imposed speeds up to MAX_LATTICE_SPEED (a healthy Poiseuille run at that limit reaches 0.994
of it, docs/reliability.md); the margin is for local transients beside a membrane."""


@dataclass(frozen=True)
class WatchdogLimits:
    """Bounds of the watchdog. ``max_speed`` [dx/dt] (LBM), ``volume_drift`` (|V/V0 - 1|, capsules),
    ``min_area_ratio`` (smallest A_t / A_t^0 of a membrane triangle)."""

    max_speed: float = SPEED_FACTOR * MAX_LATTICE_SPEED
    volume_drift: float = 0.1
    min_area_ratio: float = 0.01


class WatchBuffer:
    """The device watch array of one simulation, or of the ``members`` of a batch: parts
    ``[(name, columns), ...]`` laid side by side.

    ``values`` ``(members WATCH_SLOTS, M)`` float64 on ``device`` (member m owns rows
    ``m WATCH_SLOTS ...``); :meth:`col` gives a part's first column; :meth:`reset` re-initialises it
    (one device copy); :meth:`read` is the one host copy and returns ``{part: {column: value}}`` of a
    single simulation, :meth:`read_members` the same for every member of a batch (one copy for all)."""

    def __init__(self, device, parts, members: int = 1):
        self.parts = list(parts)
        self.members = int(members)
        self._cols, cols = {}, []
        for name, columns in self.parts:
            self._cols[name] = len(cols)
            cols += list(columns)
        init = np.tile(watch_init(cols), (self.members, 1))
        self.values = wp.array(init, dtype=wp.float64, device=device)
        self._init = wp.array(init, dtype=wp.float64, device=device)

    def col(self, part: str) -> int:
        return self._cols[part]

    def reset(self) -> None:
        wp.copy(self.values, self._init)

    def _reduce(self, host: np.ndarray) -> dict:
        out = {}
        for name, columns in self.parts:
            c = self._cols[name]
            out[name] = reduce_watch(host[:, c:c + len(columns)], columns)
        return out

    def read(self) -> dict:
        """``{part: {column: value}}`` of member 0 (the single simulation)."""
        return self.read_members()[0]

    def read_members(self, host: np.ndarray | None = None) -> list[dict]:
        """One ``{part: {column: value}}`` per member, from one device -> host copy (or from ``host``,
        a host copy of ``values`` taken earlier)."""
        if host is None:
            host = self.values.numpy()  # the check's one device -> host copy
        rows = host.shape[0] // self.members
        return [self._reduce(host[m * rows:(m + 1) * rows]) for m in range(self.members)]


def particle_failures(v: dict, what: str, plural: str, volume0: float | None,
                      limits: WatchdogLimits) -> list[tuple[str, str]]:
    """``(check, message)`` pairs for the particle columns ``v`` (``PARTICLE_COLUMNS`` reduced);
    ``what`` names the positions ("bead", "membrane vertex"), ``plural`` the vertices ("beads",
    "vertices"); ``volume0`` the reference volume (None: no volume check)."""
    bad = int(v["nonfinite_vertices"])
    if bad:
        return [("positions_finite", f"non-finite {what} positions ({bad} {plural})")]
    out = []
    if v["area_ratio_max"] > -1e300:  # a mesh
        if v["inverted_triangles"] > 0:
            out.append(("triangles", f"{int(v['inverted_triangles'])} inverted membrane triangles (smallest "
                                     f"cos(normal, neighbours' normals) = {v['orientation_min']:.3g} < 0)"))
        if v["area_ratio_min"] < limits.min_area_ratio:
            out.append(("triangles", f"a degenerate membrane triangle (smallest area ratio A/A0 = "
                                     f"{v['area_ratio_min']:.3g} < {limits.min_area_ratio:g})"))
        if volume0:
            drift = v["volume"] / volume0 - 1.0
            if not np.isfinite(drift) or abs(drift) > limits.volume_drift:
                out.append(("volume", f"volume drift V/V0 - 1 = {drift:.3g} beyond +-{limits.volume_drift:g}"))
    return out


def format_failures(failures: list[tuple[str, str]]) -> str:
    """The cause string of a failed check: ``watchdog <check>: <message>`` joined by "; "."""
    return "; ".join(f"watchdog {name}: {msg}" for name, msg in failures)
