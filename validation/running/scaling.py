"""Resolution scaling of a lattice-Boltzmann scene at fixed physics (the accuracy study's
resolution knob, campaign derived key ``scale``).

Scaling every length of an LBM scene by ``s`` at fixed relaxation time tau (so fixed lattice
viscosity nu = (tau - 1/2)/3 and eta = rho0 nu) keeps every dimensionless group of the problem when
the other parameters follow (lattice units; R the capsule radius, d the half-width):

==========================  =================================  ===================
group                       definition                         needs
==========================  =================================  ===================
geometry                    R/d, L_y/R, L_z/R, x_c/d           lengths x s
particle Reynolds number    gammadot R^2 / nu                  gammadot / s^2
channel Reynolds number     u0 d / nu                          u0 / s
capillary number (on G_s)   Ca = eta gammadot R / G_s          G_s / s
reduced bending             kappa / (G_s R^2)                  kappa x s
reduced volume stiffness    k_v R / G_s  (E_V = k_v dV^2/2V0)  k_v / s^2
reduced area stiffness      k_a / G_s    (E_A = k_a dA^2/2A0)  k_a / s
membrane repulsion          eps / G_s, r_c / R                 eps / s, r_c x s
sedimentation number        F_g / (eta gammadot R^2)           F_g unchanged
                            F_g / (G_s R)                      (same)
strain of the run           gammadot t                         steps x s^2
==========================  =================================  ===================

Lattice extents are node counts: ``domain.length_*`` are rounded to integers and ``domain.d`` to a
half-integer (2 d nodes between the walls), so choose s with s L integral for exact similarity.
``scale(scene, s)`` then simulates the same physical problem with s times as many lattice nodes per
radius (s^3 more nodes, s^2 more steps: a cost ~ s^5). The membrane mesh is *not* changed: the
edge length grows with s, so choose ``particle.n_vertices`` with the scale to keep the vertex
spacing below about one lattice unit (e.g. N = 162 at s = 1, 642 at s = 2, 2562 at s = 4 for
b = 1 at s = 1). A scene of several particles (``[[particles]]``) has each particle scaled as
``[particle]`` is, and its ``[repulsion]`` (strength eps, cutoff r_c) as the table says. Bead-model
scenes have no lattice and are refused.
"""
from __future__ import annotations

import math
from typing import Any

from .scene import Domain
from .solvers import SOLVERS

__all__ = ["scale_scene", "LENGTH_KEYS"]

#: the domain's lengths [lattice units]: multiplied by s (a particle's: :data:`_PARTICLE_POWERS`)
LENGTH_KEYS = ("domain.d", "domain.length_x", "domain.length_y", "domain.length_z")


def _get(tree: dict, path: str):
    node = tree
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _set(tree: dict, path: str, value) -> None:
    *head, last = path.split(".")
    node = tree
    for part in head:
        node = node.setdefault(part, {})
    node[last] = value


def _number(path: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path} = {value!r} is not a finite number")
    return float(value)


#: per particle: key -> factor exponent of s (lengths 1, the centre 1, moduli as the table says)
_PARTICLE_POWERS = {"edge_length": 1, "bond_length": 1, "equivalent_radius": 1, "volume": 3, "shear_modulus": -1,
                    "bending": 1, "volume_modulus": -2, "area_modulus": -1, "spring_k": -1}


def _scale_particle(p: dict, s: float, where: str) -> None:
    """One particle's table ``p`` (a ``[particle]`` or one of ``[[particles]]``, at ``where``) in
    place: its lengths and centre x s, its moduli as the module docstring's table says."""
    for key, power in _PARTICLE_POWERS.items():
        if key in p and p[key] is not None:
            p[key] = _number(f"{where}.{key}", p[key]) * s ** power
    if p.get("center") is not None:
        p["center"] = [_number(f"{where}.center", x) * s for x in p["center"]]


def scale_scene(scene: dict, s: Any) -> None:
    """Scale the LBM scene dict ``scene`` in place by the resolution factor ``s`` (> 0) at fixed
    physics (module docstring's table): lengths (a cell's ``equivalent_radius`` too, its
    ``volume`` x s^3) and the particle centre x s; ``flow.u0`` / s;
    ``flow.gammadot`` / s^2; ``particle.shear_modulus`` / s, ``bending`` x s, ``volume_modulus`` /
    s^2, ``area_modulus`` / s (ring: ``spring_k`` / s), the same for every table of ``particles``;
    ``repulsion.strength`` / s and ``repulsion.range`` x s; ``run.steps``, ``output.every`` and
    ``output.fields_every`` x s^2 (rounded up to integers). Keys absent from the dict are filled
    from the scene defaults only where the scaling needs them (``domain.d``).

    Raises ValueError (message naming the key) for a non-positive or non-numeric s, a bead-model
    scene or a non-numeric value at a scaled key.
    """
    if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s <= 0:
        raise ValueError(f"scale must be a positive number, got {s!r}")
    s = float(s)
    solver = scene.get("solver", {})
    kind = SOLVERS.get(solver.get("kind")) if isinstance(solver, dict) else None
    if kind is None or not kind.lattice:
        raise ValueError("scale applies to LBM scenes only (solver.kind = 'lbm'): the bead model has no lattice")

    if _get(scene, "domain.d") is None:
        _set(scene, "domain.d", float(Domain.model_fields["d"].default))
    tables = [("particle", scene.get("particle"))] + [(f"particles.{k}", p) for k, p in
                                                        enumerate(scene.get("particles") or [])]
    for where, p in tables:  # every particle checked before any key changes
        if not isinstance(p, dict):
            continue
        cell = p.get("mesh") is not None or p.get("shape") not in (None, "sphere")
        if cell and p.get("equivalent_radius") is None and p.get("volume") is None:
            raise ValueError(f"scale needs the size of a mesh or Evans-Fung cell as a key: give "
                             f"{where}.equivalent_radius or {where}.volume")
    for path in LENGTH_KEYS:
        v = _get(scene, path)
        if v is None:
            continue
        v = _number(path, v) * s
        if path.startswith("domain.length"):
            v = max(1, int(round(v)))  # lattice extents are node counts
        elif path == "domain.d":
            v = max(0.5, round(2.0 * v) / 2.0)  # 2 d nodes between the walls
        _set(scene, path, v)
    for where, p in tables:
        if isinstance(p, dict):
            _scale_particle(p, s, where)
    factors = {"flow.u0": 1 / s, "flow.gammadot": 1 / s**2, "repulsion.strength": 1 / s, "repulsion.range": s}
    for path, f in factors.items():
        v = _get(scene, path)
        if v is not None:
            _set(scene, path, _number(path, v) * f)
    for path in ("run.steps", "output.every", "output.fields_every"):
        v = _get(scene, path)
        if v is not None:
            _set(scene, path, int(math.ceil(_number(path, v) * s * s - 1e-9)))
