"""The bead-model side of a scene: :class:`bead_model.solver.BeadSolver` built from the scene's
effects only (mobility: the declared one of :data:`bead_model.mobility.MOBILITIES`, Oseen/RPY
unbounded or Blake/RPYWall with the declared walls; imposed flow only when declared;
particle terms as declared), and the positivity check of the mobility before any step.

A scene of several particles (``[[particles]]``) steps them as one
:class:`bead_model.particles.ParticleGroup` (one mobility product over all their beads, the
``[repulsion]`` between them when given) and reports each as a part of its own
(:class:`validation.running.sims.particle.ParticlePart`: observables, watchdog, outputs).

Units: the bead model's own (the scene's: eta, d, F_g as given); time step ``solver.dt``.
"""
from __future__ import annotations

import json
import sys

import numpy as np
import warp as wp

from bead_model.flows import PoiseuilleFlow, ShearFlow
from bead_model.mobility import MOBILITIES, channel_walls, lower_wall, make_mobility
from bead_model.particles.repulsion import contact_partners, repulsion_step_limit
from bead_model.particles.watchdog import PARTICLE_COLUMNS, ParticleWatchModel, eval_particle_watch
from bead_model.solver import BeadSolver
from bead_model.batched import batched_terms
from bead_model.stability import (explicit_step_limit, smallest_eigenvalues, smallest_mobility_eigenvalue,
                                   step_limits)

from ..effects import effect
from ..scene import Scene, SceneError
from .particle import (build_particles, build_shared_particles, initial_positions, particle_effects, particle_parts,
                       parts_observables, reference_volume, stepped_particle)
from .state import StateMixin
from .watchdog import WatchBuffer, WatchdogLimits, format_failures, particle_failures


class BeadSimulation(StateMixin):
    """A bead-model run of one scene: :class:`bead_model.solver.BeadSolver` + two states
    (ping-pong). Implements :class:`validation.running.sims.Simulation`. The whole state is the bead
    positions, the step and the time: Euler and Heun keep no history between steps (their scratch
    is rewritten before it is read in every step).

    ``models``: one :class:`bead_model.particles.ParticleModel` per particle; ``particle``: what the
    solver steps (the one model, or their :class:`bead_model.particles.ParticleGroup`); ``parts``:
    the :class:`validation.running.sims.particle.ParticlePart` of each."""

    particle_name = "particle"
    has_particle = True
    has_fields = False
    #: the scene's own unit system (the paper's: eta = 1, d = 60, ...): L = unit of d, T = unit of
    #: dt, F = unit of F_g (docs/user_guide.md, "Units")
    units = {"system": "bead model, scene units (L: length of d, T: time of dt, F: force of F_g)",
             "length": "L", "time": "T", "velocity": "L/T", "force": "F"}

    def __init__(self, scene: Scene, device: str):
        self.scene = scene
        self.device = device
        dom, sol, flow = scene.domain, scene.solver, scene.flow
        self.models = build_particles(scene, device)
        self.parts = particle_parts(self.models)
        self.particle = stepped_particle(scene, self.models)
        self._v0 = [reference_volume(m) for m in self.models]
        mobility = build_mobility(scene)
        imposed = None
        if flow.kind == "poiseuille":
            imposed = PoiseuilleFlow(u0=flow.u0, d=dom.d)
        elif flow.kind == "shear":
            imposed = ShearFlow(gammadot=flow.gammadot)
        self.solver = BeadSolver(self.particle, mobility, imposed, integrator=sol.integrator, device=device)
        self.dt = sol.dt
        preflight_once(scene, device)
        if len(self.models) == 1:
            self.a = self.solver.new_state(offset=scene.particle.center)
            self.b = self.solver.new_state(offset=scene.particle.center)
        else:
            x0 = initial_positions(scene, self.particle)
            self.a, self.b = self.solver.new_state(x0), self.solver.new_state(x0)
        self.limits = WatchdogLimits()
        self._pwatches = [ParticleWatchModel(m) for m in self.models]
        self._watch = WatchBuffer(device, [(part.name, PARTICLE_COLUMNS) for part in self.parts])
        self.last_watch: dict = {}

    # --- the Simulation interface -----------------------------------------------------------------
    @property
    def step(self) -> int:
        return self.a.step

    @property
    def time(self) -> float:
        return self.a.time

    def advance(self, n: int) -> None:
        """``n`` steps of ``solver.dt``; no host reads (pairs of steps replayed from a CUDA graph on
        the GPU)."""
        cur = self.solver.advance(self.a, self.b, n, self.dt)
        if cur is self.b:
            self.a, self.b = self.b, self.a

    def positions(self) -> np.ndarray:
        """(N, 3) float64 bead positions of every particle (:attr:`parts`), paper frame."""
        return self.a.positions_numpy()

    def particle_parts(self) -> list:
        """The :class:`validation.running.sims.particle.ParticlePart` of each particle."""
        return self.parts

    def connectivity(self) -> np.ndarray:
        """The one particle's cells; a scene of several has them per part (:meth:`particle_parts`)."""
        if len(self.parts) > 1:
            raise ValueError("a scene of several particles has cells per particle: particle_parts()")
        return self.parts[0].cells

    def box(self):
        """Edges (3,) [L]: 2 d across the channel with walls, 0 along unbounded axes (H5MD's
        non-periodic box); boundary "none" on every axis (the bead model has no periodic axis)."""
        d = self.scene.domain
        return [2.0 * d.d if d.walls != "none" else 0.0, 0.0, 0.0], ["none"] * 3

    def observables(self) -> dict:
        """name -> (value, unit): the registered observables of the particle, or of each of several
        as ``<part name>/<observable>`` (``particle_0/center_of_mass``, ...)."""
        return parts_observables(self.positions(), self.particle, self.models, self.parts, self._v0, self.units)

    def point_data(self) -> dict:
        """Per-bead ``velocity`` (dr/dt of the last evaluation: flow + M F) and ``force`` (N, 3)."""
        vel = wp.zeros_like(self.a.positions)
        self.solver.velocity(self.a.positions, vel)
        return {"velocity": vel.numpy().astype(np.float64), "force": self.solver.forces.numpy().astype(np.float64)}

    def fields(self):
        return None

    def check(self) -> tuple[bool, str]:
        """The watchdog (:func:`check_beads`): one device reduction over the beads and one small
        copy. Returns (ok, cause); the reduced values are kept in ``last_watch``."""
        ok, cause, self.last_watch = check_beads(self._pwatches, self._watch, self.a.positions, self.parts,
                                                 self.solver.mobility, self.limits)
        return ok, cause

    # --- the whole state (validation.running.sims.state) ---------------------------------------------------
    def state_arrays(self) -> dict:
        """``bead/positions``: ``(N,)`` vec3d of the current state (the integrators keep no history)."""
        return {"bead/positions": self.a.positions}

    def _set_counters(self, step: int, time: float) -> None:
        for s in (self.a, self.b):
            s.step, s.time = step, time

    def built_effects(self) -> list[str]:
        """Effects read back off the constructed objects (see :func:`validation.running.sims.built_effects`),
        named by the effects table (:mod:`validation.running.effects`)."""
        return bead_effects(self.solver.mobility, self.solver.flow.name if self.solver.flow is not None else None,
                            self.particle)


def bead_effects(mobility, flow: str | None, particle) -> list[str]:
    """The effects of a built bead model: the solver, the mobility's walls, the imposed ``flow``
    (its name, or None), the particle kinds and their built terms
    (:func:`bead_model.particles.terms.term_effects`; ``particle`` a model or a
    :class:`bead_model.particles.ParticleGroup`, whose members' kinds and terms count once each),
    the repulsion between them and the mobility (:mod:`validation.running.effects` names them all)."""
    eff = [effect("solver", "bead")]
    if mobility.walls:
        eff.append(effect("walls", "two" if len(mobility.walls) == 2 else "one"))
    if flow is not None:
        eff.append(effect("flow", flow))
    return eff + particle_effects(particle) + [effect("mobility", mobility.name)]


def check_beads(pwatches: list, watch: WatchBuffer, positions, parts: list, mobility,
                limits: WatchdogLimits) -> tuple[bool, str, dict]:
    """The bead model's watchdog (:mod:`validation.running.sims.watchdog`) on ``positions`` (``(N,)`` vec3d on
    the device): one reduction per particle (``pwatches`` and ``parts``, one each: finiteness, extent
    along x against the walls, the capsule's triangles and volume) into ``watch`` and one small
    copy. Returns (ok, cause: each failing particle's checks, named by its part for several, the
    reduced values: the columns of the one particle, else ``{part name: columns}``)."""
    watch.reset()
    one = len(parts) == 1
    for pw, part in zip(pwatches, parts):
        eval_particle_watch(pw, positions if one else positions[part.vertices], watch.values, watch.col(part.name))
    v = watch.read()
    causes = []
    for pw, part in zip(pwatches, parts):
        ok, cause = judge_beads(v[part.name], pw.volume0, mobility, limits)
        if not ok:
            causes.append(cause if one else f"{part.name}: {cause}")
    return not causes, "; ".join(causes), v[parts[0].name] if one else v


def judge_beads(v: dict, volume0: float | None, mobility, limits: WatchdogLimits) -> tuple[bool, str]:
    """The verdict of the bead watchdog on the reduced particle columns ``v`` (``PARTICLE_COLUMNS``):
    :func:`validation.running.sims.watchdog.particle_failures`, then every bead more than the bead radius
    from each wall of ``mobility``. Returns (ok, cause)."""
    fails = particle_failures(v, "bead", "beads", volume0, limits)
    if not fails:
        for wall in mobility.walls:
            h = wall.heights(np.array([v["x_min"], v["x_max"]]))
            k = int(np.argmin(h))
            if h[k] <= mobility.a:
                x = (v["x_min"], v["x_max"])[k]
                where = "is not in the fluid of" if h[k] <= 0.0 else f"overlaps (h = {h[k]:.4g} <= {mobility.a:.4g})"
                fails.append(("walls", f"a bead at x = {x!r} {where} the wall at x = {wall.position}"))
    return (not fails), format_failures(fails)


def build_mobility(scene: Scene):
    """The declared mobility (``scene.resolved_mobility()``, a name of the registry
    :data:`bead_model.mobility.MOBILITIES`: "oseen", "rpy" unbounded; "blake", "rpy_wall" with the
    declared walls, one at x = -d or two at x = +-d by superposition); bead radius
    ``particle.bead_radius`` (of several particles: theirs, one for all), viscosity ``solver.eta``,
    pair arithmetic ``solver.pair_precision``."""
    a, eta, dom = scene.particle_entries()[0][1].bead_radius, scene.solver.eta, scene.domain
    name = scene.resolved_mobility()
    walls = []
    if MOBILITIES[name].needs_walls:
        walls = channel_walls(dom.d) if dom.walls == "two" else [lower_wall(dom.d)]
    return make_mobility(name, a, eta, walls, scene.solver.pair_precision)


def preflight(scene: Scene, device="cpu") -> None:
    """What a bead run checks before its first step, without building a solver: the mobility of
    the initial shape is positive definite (:func:`check_positive_mobility`) and the time step is
    inside the explicit stability limit (:func:`check_time_step`), with their products on
    ``device`` (default the CPU; :func:`preflight_once`)."""
    preflight_once(scene, device)


def mobility_signature(mobility) -> tuple:
    """What makes two mobilities the same product: kind, bead radius, viscosity, pair precision and walls."""
    return (type(mobility).__name__, float(mobility.a), float(mobility.eta), mobility.pair_precision,
            tuple((float(w.position), int(w.fluid_side)) for w in mobility.walls))


#: preflight verdicts already reached in this process, by the key of what they depend on
_PREFLIGHT: dict = {}


def preflight_key(scene: Scene) -> str:
    """What a scene's preflight verdict depends on: its particles (their centres included), the
    repulsion, the solver and the domain, as JSON; members of a sweep that differ only in their
    flow or force share it."""
    return json.dumps([[p.model_dump(mode="json") for _, p in scene.particle_entries()],
                       scene.repulsion.model_dump(mode="json") if scene.repulsion is not None else None,
                       scene.solver.model_dump(mode="json"), scene.domain.model_dump(mode="json")],
                      sort_keys=True, default=str)


def preflight_once(scene: Scene, device="cpu") -> None:
    """The single run's checks before its first step (positive mobility, explicit time-step limit,
    as :func:`validation.running.sims.bead.preflight`), their O(N^2) products on ``device`` (the
    run's: on a GPU a distinct scene costs tens of milliseconds instead of about 2 s of CPU for
    N = 642), reached once per distinct :func:`preflight_key` in this process (on any device: the
    verdicts differ only at round-off). Raises the check's :class:`validation.running.scene.SceneError`."""
    key = preflight_key(scene)
    if key not in _PREFLIGHT:
        mobility = build_mobility(scene)
        particle = stepped_particle(scene, build_particles(scene, device, with_external_force=False))
        try:
            check_positive_mobility(scene, mobility, particle)
            check_time_step(scene, mobility, particle)
            _PREFLIGHT[key] = None
        except SceneError as exc:  # the verdict is kept and re-raised for every member it fits
            _PREFLIGHT[key] = exc
    if _PREFLIGHT[key] is not None:
        raise _PREFLIGHT[key]


def preflight_many(scenes: list[Scene], device="cpu") -> dict[int, SceneError]:
    """:func:`preflight_once` of each scene, returned as ``{index: its SceneError}`` for the refused
    ones. The distinct scenes not yet checked in this process are checked together when they are
    one-particle scenes of one mesh and one mobility without a repulsion (a batch's members,
    :func:`validation.running.sims.bead_batch.batch_problems`): each iteration of the two checks is
    one batched product for all of them (:func:`bead_model.stability.smallest_eigenvalues`,
    :func:`bead_model.stability.step_limits`: the batched terms and the mobility's member-major
    product), each member's values bitwise its single check's on the CPU. Others are checked one by
    one."""
    todo: dict[str, Scene] = {}
    for s in scenes:
        key = preflight_key(s)
        if key not in _PREFLIGHT:
            todo.setdefault(key, s)
    if len(todo) > 1:
        try:
            _preflight_together(list(todo), list(todo.values()), device)
        except ValueError:  # not one-particle scenes of one mesh, terms and mobility: one by one below
            pass
    out = {}
    for k, s in enumerate(scenes):
        try:
            preflight_once(s, device)
        except SceneError as exc:
            out[k] = exc
    return out


def batched_preflight_values(scenes: list[Scene], device="cpu") -> tuple[np.ndarray, dict[int, float]]:
    """The preflight's two numbers for several one-particle scenes of one mesh, one term list and
    one mobility (ValueError otherwise), every iteration one batched product for all of them: the
    smallest mobility eigenvalue of each initial shape (``(B,)`` float64,
    :func:`bead_model.stability.smallest_eigenvalues`) and, for each scene whose
    ``solver.stability_check`` is not "off", index -> its explicit step limit [time]
    (:func:`bead_model.stability.step_limits`), the external force left out as in the single check.
    On the CPU each value is bitwise :func:`check_positive_mobility`'s and :func:`check_time_step`'s."""
    mobility = build_mobility(scenes[0])
    if any(mobility_signature(build_mobility(s)) != mobility_signature(mobility) for s in scenes):
        raise ValueError("the scenes' mobilities differ")
    if any(s.particle is None or s.repulsion is not None for s in scenes):
        raise ValueError("batched preflight values are for one-particle scenes without a repulsion")
    particles = build_shared_particles(scenes, device, with_external_force=False)
    terms = batched_terms(particles, device)  # ValueError unless one mesh and one term list
    b, n = len(scenes), particles[0].n_vertices
    dev = wp.get_device(device)
    active = wp.array(np.ones(b, dtype=np.int32), dtype=wp.int32, device=dev)
    xw = wp.zeros(b * n, dtype=wp.vec3d, device=dev)
    fw = wp.zeros(b * n, dtype=wp.vec3d, device=dev)
    uw = wp.zeros(b * n, dtype=wp.vec3d, device=dev)

    def forces(x):
        xw.assign(x.reshape(-1, 3))
        fw.zero_()
        for t in terms:
            t.eval_forces(xw, fw, active)
        return fw.numpy().reshape(b, n, 3).copy()

    def mobility_product(x, f):
        xw.assign(x.reshape(-1, 3))
        fw.assign(f.reshape(-1, 3))
        mobility.velocities(xw, fw, uw, members=b, active=active)
        return uw.numpy().reshape(b, n, 3).copy()

    x0 = np.stack([initial_positions(s, p) for s, p in zip(scenes, particles)])
    lam = smallest_eigenvalues(lambda v: mobility_product(x0, v.reshape(b, n, 3)).reshape(b, -1), b, 3 * n)
    timed = [k for k, s in enumerate(scenes) if s.solver.stability_check != "off"]
    if not timed:
        return lam, {}
    limits = step_limits(forces, mobility_product, x0)  # the untimed members ride along unread
    return lam, {k: float(limits[k]) for k in timed}


def _preflight_together(keys: list[str], scenes: list[Scene], device) -> None:
    # preflight_once's verdicts for several one-particle scenes from their batched values
    lam, limits = batched_preflight_values(scenes, device)
    for k, (key, s) in enumerate(zip(keys, scenes)):
        try:
            mobility_verdict(s, float(lam[k]))
            if k in limits:
                step_verdict(s, limits[k], None)
            _PREFLIGHT[key] = None
        except SceneError as exc:
            _PREFLIGHT[key] = exc


def repulsion_limit(scene: Scene, particle) -> tuple[float, int] | None:
    """The repulsion's explicit step limit (:func:`bead_model.particles.repulsion.repulsion_step_limit`:
    6 pi eta a / (z eps)) and its z, the most contact partners of a vertex over the particles'
    reference meshes (:func:`bead_model.particles.repulsion.contact_partners`); None without a
    repulsion. ``particle``: the stepped particle (:func:`validation.running.sims.particle.stepped_particle`)."""
    rep = scene.repulsion
    members = getattr(particle, "members", None)
    if rep is None or not members:
        return None
    z = max(contact_partners(m.reference_positions, rep.range) for m in members)
    a = scene.particle_entries()[0][1].bead_radius
    return repulsion_step_limit(rep.strength, a, scene.solver.eta, z), z


def check_time_step(scene: Scene, mobility, particle) -> None:
    """Refuse (SceneError on ``solver.dt``) or warn, as ``solver.stability_check`` says, when the
    time step exceeds :func:`explicit_step_limit` at the initial shape (of all particles together,
    ``particle`` the stepped one, without the external force; the products run on its device) or,
    with a ``[repulsion]``, its contacts' limit (:func:`repulsion_limit`)."""
    if scene.solver.stability_check == "off":
        return
    limit = explicit_step_limit(mobility, particle, initial_positions(scene, particle))
    step_verdict(scene, limit, repulsion_limit(scene, particle))


def step_verdict(scene: Scene, limit: float, contacts: tuple[float, int] | None) -> None:
    """:func:`check_time_step`'s verdict from the explicit step limit ``limit`` [time] and the
    repulsion's ``(limit, z)`` (:func:`repulsion_limit`, None without one): nothing, a warning on
    stderr, or SceneError on ``solver.dt``, as ``solver.stability_check`` says."""
    mode = scene.solver.stability_check
    if mode == "off":
        return
    dt = scene.solver.dt
    if dt <= limit and (contacts is None or dt <= contacts[0]):
        return
    if dt > limit:
        whose = "this particle's" if scene.particle is not None else "the particles'"
        msg = (f"above the explicit stability limit 2 / lambda_max(M K) = {limit:.3g} of {whose} "
               f"stiffness and mobility at its initial shape: the run would blow up; use dt <= {limit:.3g}")
    else:
        rep, (dt_rep, z) = scene.repulsion, contacts
        msg = (f"above the repulsion's explicit step limit 6 pi eta a / (z eps) = {dt_rep:.3g} (repulsion.strength "
               f"eps = {rep.strength:g}, z = {z} contact partners of a vertex within repulsion.range = "
               f"{rep.range:g}): contacts would blow up; use dt <= {dt_rep:.3g} or a weaker repulsion.strength")
    if mode == "refuse":
        raise SceneError([("solver.dt", dt, msg)], scene.meta.name)
    print(f"warning: {scene.meta.name}: solver.dt = {dt!r} is {msg}", file=sys.stderr)


def check_positive_mobility(scene: Scene, mobility, particle) -> None:
    """Refuse (SceneError on ``particle.bead_radius``, or ``particles.0.bead_radius``: one radius
    for all) a bead model whose mobility matrix at the initial shape (of all its particles) is not
    positive definite: beads too large for their spacing make the Oseen tensor indefinite, and the
    inflation mode then grows without bound (seen with the paper's capsule, N = 642, b = 1,
    a = 0.4: smallest eigenvalue -0.034)."""
    lam = smallest_mobility_eigenvalue(mobility, initial_positions(scene, particle), device=particle.device)
    mobility_verdict(scene, lam)


def mobility_verdict(scene: Scene, lam: float) -> None:
    """:func:`check_positive_mobility`'s verdict from the smallest mobility eigenvalue ``lam``:
    SceneError on the bead radius when ``lam <= 0``."""
    key, p = scene.particle_entries()[0]
    if lam <= 0.0:
        raise SceneError([(f"{key}.bead_radius", p.bead_radius,
                           f"the {scene.resolved_mobility()} mobility of the initial shape is not positive "
                           f"definite (smallest eigenvalue {lam:.3g}): beads too large for their spacing; "
                           f"the run would blow up. Use a smaller bead_radius")], scene.meta.name)
