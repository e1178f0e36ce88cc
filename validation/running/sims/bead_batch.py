"""A batch of bead-model scenes run as one :class:`bead_model.batched.BatchedBeadSolver`, each
member seen through a :class:`MemberSimulation` that reads like a single
:class:`validation.running.sims.bead.BeadSimulation` (the same observables, watchdog, outputs and
checkpoints), so the run loop's operations (recorder, writers, checker) serve each member unchanged.

Members share what one solver must share (:func:`batch_problems`): the particle's mesh and terms,
the mobility (kind, bead radius, viscosity, walls, pair precision), the integrator and the kind of imposed flow.
They may differ in the moduli, the external force, the flow's u0 or shear rate, the time step and
the initial position. Units: the scenes' own (bead model).
"""
from __future__ import annotations

import numpy as np
import warp as wp

from bead_model.batched import BatchedBeadSolver
from bead_model.flows import PoiseuilleFlow, ShearFlow
from bead_model.particles.watchdog import PARTICLE_COLUMNS, ParticleWatchModel, eval_particle_watch

from ..scene import Scene
from .bead import BeadSimulation, bead_effects, build_mobility, judge_beads, preflight_once
from .observables import batch_observables, with_units
from .particle import build_particle, cells_of, particle_parts, reference_volume
from .state import StateMixin
from .watchdog import WatchBuffer, WatchdogLimits


def _mobility_signature(mobility) -> tuple:
    return (type(mobility).__name__, float(mobility.a), float(mobility.eta), mobility.pair_precision,
            tuple((float(w.position), int(w.fluid_side)) for w in mobility.walls))


def batch_problems(scenes: list[Scene]) -> list[str]:
    """Why these scenes cannot run as one batch (empty: they can): each a sentence naming the
    member and what differs from member 0."""
    out = []
    s0 = scenes[0]
    for k, s in enumerate(scenes):
        if s.solver.kind != "bead" or s.particle is None:
            out.append(f"member {k} ({s.meta.name}) is not a bead-model scene with one [particle]")
            continue
        if s.solver.integrator != s0.solver.integrator:
            out.append(f"member {k}: integrator {s.solver.integrator!r}, member 0 {s0.solver.integrator!r}")
        if s.flow.kind != s0.flow.kind:
            out.append(f"member {k}: flow {s.flow.kind!r}, member 0 {s0.flow.kind!r}")
        if _mobility_signature(build_mobility(s)) != _mobility_signature(build_mobility(s0)):
            out.append(f"member {k}: another mobility ({s.resolved_mobility()}, a = {s.particle.bead_radius}, "
                       f"walls {s.domain.walls}, pair_precision {s.solver.pair_precision!r})")
    return out


class BatchedBeadSimulation:
    """The bead scenes ``scenes`` (:func:`batch_problems` empty) on one device as one batched solver.

    Attributes: ``members`` (one :class:`MemberSimulation` per scene), ``solver``, ``step`` (shared),
    ``device``. Raises :class:`validation.running.scene.SceneError` for a member whose preflight
    (:func:`preflight_once`) fails: build the batch from the members that pass
    (:func:`validation.running.batch.run_batch` does)."""

    def __init__(self, scenes: list[Scene], device: str):
        problems = batch_problems(scenes)
        if problems:
            raise ValueError("these scenes cannot share one batch: " + "; ".join(problems))
        self.scenes, self.device = list(scenes), device
        self.mobility = build_mobility(scenes[0])
        for s in scenes:
            preflight_once(s, device)
        particles = [build_particle(s, device) for s in scenes]
        flows = None
        if scenes[0].flow.kind == "poiseuille":
            flows = [PoiseuilleFlow(u0=s.flow.u0, d=s.domain.d) for s in scenes]
        elif scenes[0].flow.kind == "shear":
            flows = [ShearFlow(gammadot=s.flow.gammadot) for s in scenes]
        self.solver = BatchedBeadSolver(particles, self.mobility, flows, scenes[0].solver.integrator,
                                        [s.solver.dt for s in scenes], device=device)
        ref = particles[0].reference_positions
        x0 = np.stack([ref + np.asarray(s.particle.center, dtype=np.float64) for s in scenes])
        self.a, self.b = self.solver.new_state(x0), self.solver.new_state(x0)
        self._host = (None, None)
        self._obs = (None, None)
        self._vel = (None, None)
        self._watched = (None, None)
        # one watch array for all members: a check of the batch is one launch and one copy
        self._pwatch = ParticleWatchModel(particles[0])
        self._watch = WatchBuffer(device, [("particle", PARTICLE_COLUMNS)], members=len(scenes))
        self.members = [MemberSimulation(self, k, s, p) for k, (s, p) in enumerate(zip(scenes, particles))]

    @property
    def step(self) -> int:
        return self.a.step

    def advance(self, n: int) -> None:
        """``n`` steps of every active member (CUDA graphs on the GPU); no host reads."""
        cur = self.solver.advance(self.a, self.b, n)
        if cur is self.b:
            self.a, self.b = self.b, self.a

    def deactivate(self, k: int) -> None:
        """Stop member ``k`` (it diverged or failed): its positions stay, the others run on."""
        self.solver.deactivate([k])

    def host_positions(self) -> np.ndarray:
        """``(B, N, 3)`` float64 of the current step, one device-to-host copy per step however many
        members ask."""
        if self._host[0] != self.step:
            self._host = (self.step, self.a.member_positions())
        return self._host[1]

    def host_watch(self) -> list[dict]:
        """The particle watch columns (``PARTICLE_COLUMNS`` reduced) of every member at the current
        step: one launch over all members and one device-to-host copy, however many members are
        checked at this step (a stopped member's entry is computed but not read)."""
        if self._watched[0] != self.step:
            self._watch.reset()
            eval_particle_watch(self._pwatch, self.a.positions, self._watch.values, self._watch.col("particle"),
                                members=self.solver.n_members)
            self._watched = (self.step, [w["particle"] for w in self._watch.read_members()])
        return self._watched[1]

    def host_observables(self) -> list[dict]:
        """The observables of the current step (:func:`validation.running.sims.particle.batch_observables`),
        computed once per step for all active members together (None for a stopped member: it is
        read no more)."""
        if self._obs[0] != self.step:
            m0, x = self.members[0], self.host_positions()
            # a member that diverged holds non-finite positions: it is left out (nothing reads it again)
            ok = np.flatnonzero(np.all(np.isfinite(x), axis=(1, 2)) & (self.solver.active_np != 0))
            obs: list = [None] * len(x)
            for k, o in zip(ok, batch_observables(x[ok], m0.particle, m0._v0) if len(ok) else []):
                obs[k] = o
            self._obs = (self.step, obs)
        return self._obs[1]

    def host_point_data(self) -> tuple[np.ndarray, np.ndarray]:
        """``(B, N, 3)`` velocities (flow + M F) and forces at the current positions, evaluated once
        per step for the whole batch."""
        if self._vel[0] != self.step:
            vel = wp.zeros_like(self.a.positions)
            self.solver.velocity(self.a.positions, vel)
            n = self.solver.n_members
            self._vel = (self.step, (vel.numpy().astype(np.float64).reshape(n, -1, 3),
                                     self.solver.forces.numpy().astype(np.float64).reshape(n, -1, 3)))
        return self._vel[1]


class MemberSimulation(StateMixin):
    """Member ``k`` of a :class:`BatchedBeadSimulation`, with the read side of
    :class:`validation.running.sims.Simulation` (``advance`` belongs to the batch): the same observables,
    units, watchdog, connectivity, box and checkpoints as a single :class:`BeadSimulation` of its
    scene."""

    particle_name = BeadSimulation.particle_name
    has_particle = True
    has_fields = False
    units = BeadSimulation.units

    def __init__(self, batch: BatchedBeadSimulation, k: int, scene: Scene, particle):
        self.batch, self.k, self.scene, self.particle = batch, int(k), scene, particle
        self.device = batch.device
        self._v0 = reference_volume(particle)
        self.limits = WatchdogLimits()
        self.last_watch: dict = {}

    @property
    def step(self) -> int:
        return self.batch.a.step

    @property
    def time(self) -> float:
        return float(self.batch.a.time[self.k])

    def _view(self) -> wp.array:
        n = self.batch.solver.n
        return self.batch.a.positions[self.k * n:(self.k + 1) * n]

    def positions(self) -> np.ndarray:
        """(N, 3) float64 bead positions of this member, paper frame."""
        return self.batch.host_positions()[self.k]

    def connectivity(self) -> np.ndarray:
        return cells_of(self.particle)

    def particle_parts(self) -> list:
        """The member's particle as a :class:`validation.running.sims.particle.ParticlePart`."""
        return particle_parts([self.particle])

    box = BeadSimulation.box

    def observables(self) -> dict:
        return with_units(self.batch.host_observables()[self.k], self.units)

    def point_data(self) -> dict:
        vel, force = self.batch.host_point_data()
        return {"velocity": vel[self.k], "force": force[self.k]}

    def fields(self):
        return None

    def check(self) -> tuple[bool, str]:
        """The single run's watchdog (:func:`validation.running.sims.bead.check_beads`) on this member, from
        the batch's one reduction over all members (:meth:`BatchedBeadSimulation.host_watch`)."""
        self.last_watch = self.batch.host_watch()[self.k]
        return judge_beads(self.last_watch, self.batch._pwatch.volume0, self.batch.mobility, self.limits)

    def state_arrays(self) -> dict:
        """``bead/positions``: this member's ``(N,)`` vec3d (a view into the batch's state)."""
        return {"bead/positions": self._view()}

    def mark_good(self) -> None:
        """Keep a device copy of this member's positions as its last good state (the batch's state
        pair swaps, so the copy is of the current view, not a reference to it)."""
        good = getattr(self, "_good", None)
        view = self._view()
        if good is None:
            good = self._good = {"bead/positions": wp.empty_like(view)}
        wp.copy(good["bead/positions"], view)
        self._good_counters = (self.step, self.time)

    def _set_counters(self, step: int, time: float) -> None:
        raise NotImplementedError("a batch member's counters are the batch's (restart a member as a single run)")

    def built_effects(self) -> list[str]:
        return bead_effects(self.batch.mobility, self.batch.solver.flow_kind, self.particle)
