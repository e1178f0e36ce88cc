"""The particle of a scene, built once for either solver, and the observables both solvers report.

Both adapters (:mod:`validation.running.sims.bead`, :mod:`validation.running.sims.lbm`) build the
particle with :func:`build_particle` (the mechanics of :mod:`bead_model.particles`, written once)
and describe it with :func:`particle_observables` (the registry
:mod:`validation.running.sims.observables`), so a bead run and an LBM run of the same scene report
the same quantities with the same definitions.

A scene of several particles (``[[particles]]``, either solver) builds one model per particle
(:func:`build_particles`) and steps them as one :class:`bead_model.particles.ParticleGroup`
(:func:`stepped_particle`, with the scene's repulsion); each particle is a :class:`ParticlePart`
of the simulation's positions, which the writers store under its own name (:func:`part_names`),
with its own observables (:func:`parts_observables`) and effects (:func:`particle_effects`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import warp as wp

from bead_model.batched.group import build_group
from bead_model.particles import (MembraneRepulsion, ParticleGroup, build_capsule, build_membrane, build_ring,
                                  member_offsets, volume)
from bead_model.particles.terms import TERMS, term_effects

from ..effects import effect, particle_kinds
from ..scene import Scene
from .observables import batch_observables, with_units


@dataclass(frozen=True)
class ParticlePart:
    """One particle of a simulation's position array: its output name (the H5MD group
    ``/particles/<name>``, the VTK and XDMF files' stem), its vertices ``start ... stop - 1`` of
    :meth:`Simulation.positions` and its cells ((F, 3) triangles or (B, 2) bonds, int, indices
    within the part)."""

    name: str
    start: int
    stop: int
    cells: np.ndarray

    @property
    def vertices(self) -> slice:
        return slice(self.start, self.stop)


def cells_of(model) -> np.ndarray:
    """A :class:`bead_model.particles.ParticleModel`'s cells: its triangles, else its bonds."""
    return model.triangles_np if model.triangles_np is not None else model.bonds_np


def part_names(n: int) -> list[str]:
    """The output names of a scene's ``n`` particles: "particle" for the one ``[particle]``,
    "particle_0", "particle_1", ... for ``[[particles]]``."""
    return ["particle"] if n == 1 else [f"particle_{k}" for k in range(n)]


def particle_parts(models: list) -> list[ParticlePart]:
    """The :class:`ParticlePart` of each model, laid side by side in the order given."""
    out, start = [], 0
    for name, m in zip(part_names(len(models)), models):
        out.append(ParticlePart(name, start, start + m.n_vertices, cells_of(m)))
        start += m.n_vertices
    return out


def build_particle(scene: Scene, device: str, dtype=wp.float64, with_external_force: bool = True):
    """The :class:`bead_model.particles.ParticleModel` of ``scene.particle`` with exactly the declared
    terms. The surface external force F_g e_y (total) is a term when declared with
    ``apply = "surface"`` (and ``with_external_force``); the interior variant is the fluid's. A
    capsule is the icosphere (:func:`bead_model.particles.build_capsule`) or, for a mesh file or
    the Evans-Fung shape, a membrane about the scene's checked reference mesh
    (:meth:`validation.running.scene.Capsule.reference_mesh`, :func:`bead_model.particles.build_membrane`)."""
    return _build(scene.particle, scene, device, dtype, with_external_force)


def build_shared_particles(scenes: list[Scene], device: str, dtype=wp.float64,
                           with_external_force: bool = True) -> list:
    """:func:`build_particle` of each scene, built once per distinct declaration: scenes whose
    ``[particle]`` differs only in its ``center`` and whose surface force term is the same (none
    without ``with_external_force``) get the same :class:`bead_model.particles.ParticleModel` object (a model holds its reference geometry
    and parameters, which nothing changes after the build; its positions are the caller's). What
    a batch of members that differ in their flow or position builds once instead of once each.
    Returns one model per scene, in order."""
    built, out = {}, []
    for s in scenes:
        # the force only where the build makes it a term: without it, members differing in F_g share
        key = json.dumps([s.particle.model_dump(mode="json", exclude={"center"}),
                          _surface_force(s, with_external_force)], sort_keys=True, default=str)
        if key not in built:
            built[key] = build_particle(s, device, dtype, with_external_force)
        out.append(built[key])
    return out


def build_particles(scene: Scene, device: str, dtype=wp.float64, with_external_force: bool = True) -> list:
    """One :class:`bead_model.particles.ParticleModel` per particle of the scene (its
    :meth:`validation.running.scene.Scene.particle_entries`), each as :func:`build_particle` builds
    one; the surface external force F_g e_y acts on *each* particle (F_g its total)."""
    return [_build(p, scene, device, dtype, with_external_force) for _, p in scene.particle_entries()]


def stepped_particle(scene: Scene, models: list):
    """What the bead solver steps: the one model, or for several a
    :class:`bead_model.particles.ParticleGroup` of them (:func:`bead_model.batched.group.build_group`:
    one launch per term for copies of one float64 particle) with the scene's ``[repulsion]``
    (:class:`bead_model.particles.MembraneRepulsion`) between them when it is given."""
    if len(models) == 1:
        return models[0]
    rep = scene.repulsion
    if rep is None:
        return build_group(models)
    m0 = models[0]
    return build_group(models, [MembraneRepulsion(member_offsets(models), rep.strength, rep.range, m0.dtype,
                                                  m0.device)])


def initial_positions(scene: Scene, particle) -> np.ndarray:
    """``(N, 3)`` float64: the stepped particle (:func:`stepped_particle`) at the scene's centres,
    every reference shape shifted by its particle's ``center``."""
    centers = [p.center for _, p in scene.particle_entries()]
    if isinstance(particle, ParticleGroup):
        return particle.placed(centers)
    return particle.reference_positions + np.asarray(centers[0], dtype=np.float64)


def _surface_force(scene: Scene, with_external_force: bool) -> tuple | None:
    # the total F_g e_y the particle model carries as a term (surface force), or None
    ef = scene.external_force
    if with_external_force and ef is not None and ef.apply == "surface":
        return (0.0, float(ef.F_g), 0.0)
    return None


def _build(p, scene: Scene, device: str, dtype, with_external_force: bool):
    fext = _surface_force(scene, with_external_force)
    if p.kind == "ring":
        return build_ring(n_beads=p.n_beads, bond_length=p.bond_length, spring_k=p.spring_k,
                          bending=p.bending, external_force=fext, dtype=dtype, device=device)
    terms = dict(shear_modulus=p.shear_modulus, bending=p.bending, volume_modulus=p.volume_modulus,
                 area_modulus=p.area_modulus, external_force=fext, dtype=dtype, device=device,
                 membrane_law=p.membrane_law, skalak_C=p.skalak_C)
    if p.is_icosphere():
        return build_capsule(n_vertices=p.n_vertices, edge_length=p.edge_length, **terms)
    vertices, triangles = p.reference_mesh()
    return build_membrane(vertices, triangles, **terms)


def particle_observables(positions: np.ndarray, particle, reference_volume: float | None) -> dict:
    """Observables of one particle configuration (host, float64): :func:`batch_observables` of a
    batch of one.

    Args:
        positions: ``(N, 3)`` float64 vertex/bead positions, paper frame.
        particle: its :class:`bead_model.particles.ParticleModel` (kind, triangles).
        reference_volume: enclosed volume V0 of the rest shape (capsules), else None.

    Returns a dict name -> value of the rows of :data:`validation.running.sims.observables.OBSERVABLES`
    that apply to the particle (their definitions and units are there).
    """
    return batch_observables(np.asarray(positions, dtype=np.float64)[None], particle, reference_volume)[0]


def parts_observables(positions: np.ndarray, particle, models: list, parts: list, volumes: list,
                      units: dict) -> dict:
    """name -> (value, unit) of a simulation's particles at ``positions`` (``(N, 3)`` float64, all
    of them): the observables of the one particle (``particle`` the stepped model), or of each of
    several as ``<part name>/<observable>`` (``particle_0/center_of_mass``, ...), ``models``,
    ``parts`` (:class:`ParticlePart`) and ``volumes`` (:func:`reference_volume`) one per particle;
    ``units`` the simulation's unit table (:func:`validation.running.sims.observables.with_units`)."""
    if len(parts) == 1:
        return with_units(particle_observables(positions, particle, volumes[0]), units)
    obs = {}
    for part, m, v0 in zip(parts, models, volumes):
        obs.update({f"{part.name}/{k}": v for k, v in particle_observables(positions[part.vertices], m, v0).items()})
    return with_units(obs, units)


def particle_effects(particle) -> list[str]:
    """The effects of a built particle (:mod:`validation.running.effects`): its kinds, its built
    terms (:func:`bead_model.particles.terms.term_effects`; of a
    :class:`bead_model.particles.ParticleGroup`, its members' kinds and terms once each) and the
    repulsion between several."""
    members = getattr(particle, "members", [particle])
    eff = [effect("particle", k) for k in particle_kinds(m.kind for m in members)]
    eff += term_effects([n for n in TERMS if any(n in m.term_names for m in members)])
    if MembraneRepulsion.name in getattr(particle, "term_names", []) and len(members) > 1:
        eff.append(effect("repulsion"))
    return eff


def reference_volume(particle) -> float | None:
    """Enclosed volume of the particle's rest shape (capsules), None for rings."""
    if particle.kind != "capsule":
        return None
    return float(volume(particle.reference_positions, particle.triangles_np))
