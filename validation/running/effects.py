"""The effects table: every effect a scene may declare, the scene key that declares it and what
builds it. A scene's effect list (:meth:`validation.running.scene.Scene.effects`), the effects the
simulations read back off what they built (``built_effects``) and the docs all read this table.

An effect is a string ``"<family>:<variant>"`` (``"walls:two"``) or a bare family (``"volume"``).
A scene of several particles (``[[particles]]``) declares a particle effect and a term effect when
any of its particles does (each once: ``"particle:ring"`` before ``"particle:capsule"``, the terms
in the order of their registry), and ``"repulsion"`` when it gives ``[repulsion]``.
The particle's force terms come from their own registry, :data:`bead_model.particles.terms.TERMS`
(one row per term: its class, the key that declares it and its effect string); the collision
operators and mobilities likewise from :data:`lbib.collision.COLLISIONS` and
:data:`bead_model.mobility.MOBILITIES`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from bead_model.particles.terms import TERMS, declared_terms


@dataclass(frozen=True)
class Effect:
    """One row of :data:`EFFECTS`.

    Attributes: ``family`` (the effect's name before the colon, or the whole bare effect);
    ``declared_by`` (the scene key(s) that declare it); ``built_by`` (what a run builds for it);
    ``solvers`` (the solver kinds, ``solver.kind``, that can declare it); ``declare`` (scene ->
    the variant, or a tuple of variants for one effect each; True for a bare effect, whose
    ``family`` is the whole string; None when the scene does not declare it)."""

    family: str
    declared_by: str
    built_by: str
    solvers: tuple[str, ...]
    declare: Callable


def _particle(fn):
    """``fn`` for scenes with a particle, None for a fluid-only scene."""
    return lambda s: None if not s.particle_entries() else fn(s)


def _declares(term):
    """The reader of a particle term's row: True when one of the scene's particles declares ``term``."""
    def read(s):
        return True if any(term in declared_terms(p.kind, lambda key: getattr(p, key, None),
                                                  getattr(p, "membrane_law", None))
                           for _, p in s.particle_entries()) else None
    return _particle(read)


#: the particle kinds in the order a scene of several lists their effects
PARTICLE_KINDS = ("ring", "capsule")


def particle_kinds(kinds) -> tuple[str, ...]:
    """The distinct particle kinds among ``kinds``, in the order of :data:`PARTICLE_KINDS`."""
    given = set(kinds)
    return tuple(k for k in PARTICLE_KINDS if k in given)


def _kinds(s):
    kinds = particle_kinds(p.kind for _, p in s.particle_entries())
    return kinds[0] if len(kinds) == 1 else kinds


BOTH = ("lbm", "bead")

EFFECTS: tuple[Effect, ...] = (
    Effect("solver", "solver.kind", "the simulation of the solver registry (validation.running.solvers.SOLVERS)", BOTH,
           lambda s: s.solver.kind),
    Effect("fluid", "solver.collision", "lbib.fluid.FluidModel(collision=): an operator of lbib.collision.COLLISIONS",
           ("lbm",), lambda s: s.solver.collision),
    Effect("walls", "domain.walls", "LBM: lbib.fluid.FluidModel(walls=) (bounce-back); bead: the mobility's walls "
           "(bead_model.mobility.channel_walls, lower_wall)", BOTH,
           lambda s: None if s.domain.walls == "none" else s.domain.walls),
    Effect("flow", "flow.kind", "LBM: the drive below; bead: bead_model.flows.PoiseuilleFlow, ShearFlow", BOTH,
           lambda s: None if s.flow.kind == "none" else s.flow.kind),
    Effect("drive", "flow.drive", "lbib.fluid.FluidModel(body_force=) or (wall_velocity=) (lbib.flows)", ("lbm",),
           lambda s: None if s.flow.kind == "none" else s.flow.resolved_drive()),
    Effect("particle", "particle.kind (particles.<i>.kind)",
           "bead_model.particles.build_ring, build_capsule, build_membrane (several: bead_model.particles.ParticleGroup)",
           BOTH, _particle(_kinds)),
    *(Effect(t.effect, f"particle.{t.parameter}" + (f" with particle.membrane_law = {t.law!r}" if t.law else ""),
             f"{t.cls.__module__}.{t.cls.__name__}", BOTH, _declares(t))
      for t in TERMS.values() if t.parameter != "external_force"),
    Effect("external_force", "external_force.apply", "surface: the particle's "
           f"{TERMS['external_force'].cls.__name__} term; interior: lbib.coupled.IBMSolver(interior_force=)", BOTH,
           _particle(lambda s: None if s.external_force is None else s.external_force.apply)),
    Effect("repulsion", "repulsion.strength, repulsion.range (with [[particles]])",
           "bead_model.particles.MembraneRepulsion in the bead_model.particles.ParticleGroup", ("bead",),
           lambda s: True if s.repulsion is not None and len(s.particle_entries()) > 1 else None),
    Effect("ibm", "solver.delta", "lbib.coupled.IBMSolver(delta=)", ("lbm",), _particle(lambda s: s.solver.delta)),
    Effect("fluid_force_field", "a particle in an LBM scene", "lbib.fluid.FluidModel(force_field=True)", ("lbm",),
           _particle(lambda s: True)),
    Effect("mobility", "solver.mobility", "an entry of bead_model.mobility.MOBILITIES", ("bead",),
           _particle(lambda s: s.resolved_mobility())),
)
"""Every effect, in the order a scene lists them."""

_FAMILIES = {e.family for e in EFFECTS}


def effect(family: str, variant: str | None = None) -> str:
    """The effect string of ``family`` (a row of :data:`EFFECTS`) and ``variant``:
    ``"family:variant"``, or ``family`` alone for a bare effect. ValueError for a family the table
    does not name."""
    if family not in _FAMILIES:
        raise ValueError(f"effect family {family!r} is not in the effects table ({', '.join(sorted(_FAMILIES))})")
    return family if variant is None else f"{family}:{variant}"


def declared_effects(scene) -> list[str]:
    """The effects ``scene`` (a validated :class:`validation.running.scene.Scene`) declares, in the order of
    :data:`EFFECTS`."""
    out: list[str] = []
    for row in EFFECTS:
        if scene.solver.kind not in row.solvers:
            continue
        value = row.declare(scene)
        if value is not None:
            for v in (value if isinstance(value, tuple) else (value,)):
                out.append(effect(row.family, None if v is True else v))
    return out
