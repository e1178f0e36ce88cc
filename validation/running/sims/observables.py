"""The registry of particle observables: name -> how it is computed, its unit and the particles
it applies to. Both adapters report the observables of :data:`OBSERVABLES` that apply to their
particle (:func:`batch_observables`), the writers store them under these names with these units
and the memory estimate counts one H5MD element per entry.

Definitions (host, float64, paper frame; a batch of B configurations of one particle at once):

- ``center_of_mass`` (3,) mean vertex position [length];
- ``taylor_deformation_vertices``: D = (L - B)/(L + B) of the vertex gyration tensor in the flow
  (x-y) plane (biased low for a tank-treading membrane; kept for comparison with earlier results);
- ``taylor_deformation``: D of the *shape* in the flow plane: for a capsule from the second moments
  of the enclosed volume (equivalent ellipsoid, :mod:`bead_model.particles.shape`; insensitive to
  tank-treading of the vertices), for a ring from the gyration tensor of its beads (the ring is a
  curve, its beads are its shape);
- ``inclination_angle`` of that shape's major axis to +y, radians in (-pi/2, pi/2];
- ``volume_ratio`` V/V0 (capsules only: a ring has no enclosed volume).

Adding an observable: a function of :class:`Shapes` and one :class:`Observable` row.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np

from bead_model.particles.moments import moments_about, vertex_sums
from bead_model.particles.shape import batch_flow_plane_axes, batch_volume_moments


class Shapes:
    """What the observables of B configurations share, each computed once when first asked for:
    ``x`` (B, N, 3) float64 positions, the vertex cloud's centre and x-y gyration axes, and (capsules)
    the enclosed volume's moments and flow-plane axes."""

    def __init__(self, positions: np.ndarray, particle, reference_volume: float | None):
        self.x = np.asarray(positions, dtype=np.float64)
        self.particle, self.reference_volume = particle, reference_volume

    @cached_property
    def com(self) -> np.ndarray:
        return vertex_sums(self.x) / self.x.shape[1]

    @cached_property
    def vertex_axes(self) -> tuple[np.ndarray, np.ndarray]:
        # the vertex cloud's x-y gyration block (sum over the vertices about their mean, over N)
        g = moments_about(self.x, self.com, None)[:, 10:13] / self.x.shape[1]
        return np.linalg.eigh(np.stack([g[:, [0, 1]], g[:, [1, 2]]], axis=1))

    @cached_property
    def d_vertices(self) -> np.ndarray:
        w = self.vertex_axes[0]
        lv, bv = np.sqrt(np.maximum(w[:, 1], 0.0)), np.sqrt(np.maximum(w[:, 0], 0.0))
        return (lv - bv) / (lv + bv)

    @cached_property
    def volume_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(V, L, B, theta) of the enclosed volume (capsules)."""
        V, _, J = batch_volume_moments(self.x, self.particle.triangles_np)
        return (V, *batch_flow_plane_axes(V, J))


def _taylor(s: Shapes) -> list:
    if s.particle.kind != "capsule":
        return [float(d) for d in s.d_vertices]
    _, L, B, _ = s.volume_axes
    return [float(d) for d in (L - B) / (L + B)]


def _inclination(s: Shapes) -> list:
    if s.particle.kind == "capsule":
        return [float(t) for t in s.volume_axes[3]]
    major = s.vertex_axes[1][:, :, 1]
    flip = (major[:, 1] < 0) | ((major[:, 1] == 0) & (major[:, 0] < 0))
    major = np.where(flip[:, None], -major, major)
    return [float(t) for t in np.arctan2(major[:, 0], major[:, 1])]


@dataclass(frozen=True)
class Observable:
    """One row of :data:`OBSERVABLES`: ``name``; ``unit`` (a key of the simulation's unit table,
    e.g. "length", or the unit itself: "1" dimensionless, "rad"); ``kinds`` (the particle kinds it
    applies to); ``components`` (3 for a vector, 1 for a scalar, per record); ``compute``
    (:class:`Shapes` -> one value per configuration)."""

    name: str
    unit: str
    kinds: tuple[str, ...]
    components: int
    compute: Callable


OBSERVABLES: tuple[Observable, ...] = (
    Observable("center_of_mass", "length", ("ring", "capsule"), 3, lambda s: list(s.com)),
    Observable("taylor_deformation_vertices", "1", ("ring", "capsule"), 1, lambda s: [float(d) for d in s.d_vertices]),
    Observable("taylor_deformation", "1", ("ring", "capsule"), 1, _taylor),
    Observable("inclination_angle", "rad", ("ring", "capsule"), 1, _inclination),
    Observable("volume_ratio", "1", ("capsule",), 1,
               lambda s: [float(v / s.reference_volume) for v in s.volume_axes[0]]),
)
"""Every particle observable, in the order a run reports them."""


def observables_of(kind: str) -> tuple[Observable, ...]:
    """The rows of :data:`OBSERVABLES` that apply to a particle of ``kind``."""
    return tuple(o for o in OBSERVABLES if kind in o.kinds)


def batch_observables(positions: np.ndarray, particle, reference_volume: float | None) -> list[dict]:
    """The observables of B configurations of one particle: positions ``(B, N, 3)`` float64 ->
    one dict per member, name -> value (the rows of :data:`OBSERVABLES` for ``particle.kind``).
    The shared moments are computed for all members together; member b's values are those of a
    batch of one on ``positions[b]``, so a batch member reports what its single run reports."""
    s = Shapes(positions, particle, reference_volume)
    out = [{} for _ in range(len(s.x))]
    for o in observables_of(particle.kind):
        for d, value in zip(out, o.compute(s)):
            d[o.name] = value
    return out


def with_units(obs: dict, units: dict) -> dict:
    """``{name: value}`` -> ``{name: (value, unit string)}`` with the simulation's ``units`` table
    (an observable's unit that names a unit key is looked up there; names not in
    :data:`OBSERVABLES` are dimensionless). A name ``<part>/<observable>`` (one particle of
    several) has its observable's unit."""
    unit = {o.name: o.unit for o in OBSERVABLES}
    out = {}
    for name, value in obs.items():
        u = unit.get(name.rsplit("/", 1)[-1], "1")
        out[name] = (value, units.get(u, u) or "1")
    return out
