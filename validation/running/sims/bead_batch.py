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
from .frame import HostCopies
from .observables import batch_observables, with_units
from .particle import build_shared_particles, cells_of, particle_parts, reference_volume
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
        particles = build_shared_particles(scenes, device)  # one build per distinct particle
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
        self._frame = BatchFrame(self.a.positions, self._watch.values)
        self._capture()
        self.members = [MemberSimulation(self, k, s, p) for k, (s, p) in enumerate(zip(scenes, particles))]

    @property
    def step(self) -> int:
        """The step of the frame the members read (the live state may be ahead: :meth:`launch_ahead`)."""
        return self._frame.step

    def frame_time(self, k: int) -> float:
        """Member ``k``'s simulated time at the frame's step."""
        return float(self._frame.time[k])

    def _launch(self, target: int) -> None:
        # steps from the live state's step up to target; asynchronous on CUDA (graphs), no host reads
        if target > self.a.step:
            cur = self.solver.advance(self.a, self.b, target - self.a.step)
            if cur is self.b:
                self.a, self.b = self.b, self.a

    def _capture(self) -> None:
        self._watch.reset()
        self._frame.capture(self.a, lambda pos: eval_particle_watch(
            self._pwatch, pos, self._watch.values, self._watch.col("particle"), members=self.solver.n_members))

    def advance(self, n: int) -> None:
        """Move the frame ``n`` steps on: the live state is stepped to the frame's step + ``n``
        (the steps :meth:`launch_ahead` queued already are not taken again), then copied into the
        frame (positions, the watch reduction of them, and their host copy on the way). On CUDA
        nothing here waits for the device; the first host read of the frame does."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        self._launch(self.step + int(n))
        self._capture()

    def launch_ahead(self, n: int) -> None:
        """Queue the live state's steps up to the frame's step + ``n`` and return at once, leaving the
        frame where it is: on CUDA the device steps while the host reads the frame (records, checks,
        writers). The members' trajectories are unchanged by it (the same launches, in the same
        order); a member stopped while these steps run has its later steps discarded."""
        self._launch(self.step + int(n))

    def deactivate(self, k: int) -> None:
        """Stop member ``k`` (it diverged or failed): none of its kernels runs from the steps queued
        after this on; the others run on."""
        self.solver.deactivate([k])

    @property
    def frame_positions(self) -> wp.array:
        """The frame's ``(B N,)`` vec3d positions on the device (a copy of the live state at
        :attr:`step`; it stays until the next :meth:`advance`)."""
        return self._frame.positions

    def host_positions(self) -> np.ndarray:
        """``(B, N, 3)`` float64 of the frame's step, one device-to-host copy per frame however many
        members ask."""
        if self._host[0] != self.step:
            self._host = (self.step, self.a.member_positions(self._frame.host_positions()))
        return self._host[1]

    def host_watch(self) -> list[dict]:
        """The particle watch columns (``PARTICLE_COLUMNS`` reduced) of every member at the frame's
        step: reduced on the device when the frame was taken (one launch for all members) and copied
        with its positions (a stopped member's entry is computed but not read)."""
        if self._watched[0] != self.step:
            self._watched = (self.step, [w["particle"] for w in self._watch.read_members(self._frame.host_watch())])
        return self._watched[1]

    def host_observables(self) -> list[dict]:
        """The observables of the frame's step (:func:`validation.running.sims.particle.batch_observables`),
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
        """``(B, N, 3)`` velocities (flow + M F) and forces at the frame's positions, evaluated once
        per step for the whole batch (queued after any :meth:`launch_ahead` steps, whose scratch
        arrays it reuses: each step computes its forces afresh)."""
        if self._vel[0] != self.step:
            vel = wp.zeros_like(self._frame.positions)
            self.solver.velocity(self._frame.positions, vel)
            n = self.solver.n_members
            self._vel = (self.step, (vel.numpy().astype(np.float64).reshape(n, -1, 3),
                                     self.solver.forces.numpy().astype(np.float64).reshape(n, -1, 3)))
        return self._vel[1]


class BatchFrame:
    """The state a batch's members read between two advances: a device copy of the live positions
    (``positions``, ``(B N,)`` vec3d), their watch reduction (into the batch's watch array), the
    step and each member's time, and on CUDA their host copies in page-locked memory, queued behind
    the copy and waited for at the first host read (:class:`validation.running.sims.frame.HostCopies`).
    The live state can then step on (the device works while the host records) without the members'
    view of this step changing."""

    def __init__(self, positions: wp.array, watch_values: wp.array):
        self.positions = wp.empty_like(positions)
        self.step, self.time = 0, np.zeros(0)
        self._host = HostCopies([self.positions, watch_values])

    def capture(self, state, reduce_watch) -> None:
        """Copy ``state`` (a :class:`bead_model.batched.BatchedBeadState`) into the frame and run
        ``reduce_watch(positions)`` on the copy; on CUDA queue the two host copies and an event."""
        wp.copy(self.positions, state.positions)
        reduce_watch(self.positions)
        self.step, self.time = state.step, state.time.copy()
        self._host.queue()

    def host_positions(self) -> np.ndarray:
        """``(B N, 3)`` float64, a fresh host array of the frame's positions."""
        return self._host.get(0)

    def host_watch(self) -> np.ndarray:
        """The watch array's values of the frame (``(B S, M)`` float64, a fresh host array)."""
        return self._host.get(1)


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
        return self.batch.step

    @property
    def time(self) -> float:
        return self.batch.frame_time(self.k)

    def _view(self) -> wp.array:
        n = self.batch.solver.n
        return self.batch.frame_positions[self.k * n:(self.k + 1) * n]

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
        """``bead/positions``: this member's ``(N,)`` vec3d (a view into the batch's frame, the copy
        of the state at :attr:`step`)."""
        return {"bead/positions": self._view()}

    def mark_good(self) -> None:
        """Keep a device copy of this member's positions as its last good state (the frame is
        overwritten at the next advance, so the copy is of the current view, not a reference to it)."""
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
