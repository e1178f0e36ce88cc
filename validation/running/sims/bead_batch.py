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

from collections import deque

import numpy as np
import warp as wp

from bead_model.batched import BatchedBeadSolver
from bead_model.flows import PoiseuilleFlow, ShearFlow
from bead_model.particles.watchdog import PARTICLE_COLUMNS, ParticleWatchModel, eval_particle_watch

from ..scene import Scene
from .bead import BeadSimulation, bead_effects, build_mobility, judge_beads, mobility_signature, preflight_many
from .frame import HostCopies
from .observables import batch_observables, with_units
from .particle import build_shared_particles, cells_of, particle_parts, reference_volume
from .state import StateMixin
from .watchdog import WatchBuffer, WatchdogLimits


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
        if mobility_signature(build_mobility(s)) != mobility_signature(build_mobility(s0)):
            out.append(f"member {k}: another mobility ({s.resolved_mobility()}, a = {s.particle.bead_radius}, "
                       f"walls {s.domain.walls}, pair_precision {s.solver.pair_precision!r})")
    return out


#: frames a batch captures ahead of the one its members read (``run_batch(ahead=True)``): the device
#: runs up to that many events ahead of the host, so a slow event on the host (the members' files
#: created before the first record, a block of H5MD writes for every member at once) does not leave
#: it idle; a performance knob, with the frames' memory capped by :data:`FRAME_RING_BYTES`
FRAMES_AHEAD = 8
#: the most device memory the frames ahead may take (the host holds as much, page-locked, on CUDA)
FRAME_RING_BYTES = 64 << 20


def frames_ahead(n_members: int, n_vertices: int, ahead) -> int:
    """How many frames a batch of ``n_members`` particles of ``n_vertices`` beads captures ahead:
    ``ahead`` False (or 0) none, True :data:`FRAMES_AHEAD` within :data:`FRAME_RING_BYTES` (at
    least one), an int that many. Raises ValueError for a negative int or another type."""
    if isinstance(ahead, bool):
        if not ahead:
            return 0
        per_frame = 24 * int(n_members) * int(n_vertices)
        return max(1, min(FRAMES_AHEAD, FRAME_RING_BYTES // max(per_frame, 1)))
    if not isinstance(ahead, int) or ahead < 0:
        raise ValueError(f"ahead must be True, False or an int >= 0, got ahead={ahead!r}")
    return ahead


class BatchedBeadSimulation:
    """The bead scenes ``scenes`` (:func:`batch_problems` empty) on one device as one batched solver.

    Attributes: ``members`` (one :class:`MemberSimulation` per scene), ``solver``, ``step`` (shared),
    ``device``. Raises :class:`validation.running.scene.SceneError` for a member whose preflight
    (:func:`validation.running.sims.bead.preflight_many`) fails: build the batch from the members that pass
    (:func:`validation.running.batch.run_batch` does)."""

    def __init__(self, scenes: list[Scene], device: str, frames: int = 1):
        problems = batch_problems(scenes)
        if problems:
            raise ValueError("these scenes cannot share one batch: " + "; ".join(problems))
        self.scenes, self.device = list(scenes), device
        self.mobility = build_mobility(scenes[0])
        refused = preflight_many(scenes, device)  # the distinct scenes' checks together
        if refused:
            raise refused[min(refused)]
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
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise ValueError(f"frames must be an int >= 1, got frames={frames!r}")
        self._free = [BatchFrame(self.a.positions, WatchBuffer(device, [("particle", PARTICLE_COLUMNS)],
                                                               members=len(scenes))) for _ in range(frames)]
        self._ahead: deque = deque()  # frames captured ahead of the members' one, oldest first
        self._frame = self._capture()
        self.members = [MemberSimulation(self, k, s, p) for k, (s, p) in enumerate(zip(scenes, particles))]

    @property
    def step(self) -> int:
        """The step of the frame the members read (the live state may be ahead: :meth:`queue_frame`)."""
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

    def _capture(self) -> "BatchFrame":
        # the live state into a free frame (positions, their watch reduction, the host copies queued)
        frame = self._free.pop()
        frame.capture(self.a, lambda pos, values: eval_particle_watch(
            self._pwatch, pos, values, frame.watch.col("particle"), members=self.solver.n_members))
        return frame

    def advance(self, n: int) -> None:
        """Move the frame ``n`` steps on. A frame captured ahead at that step (:meth:`queue_frame`)
        becomes the members' one (frames ahead of it stay, those before it are dropped); otherwise
        the live state is stepped there (the steps queued already are not taken again) and copied
        into a frame (positions, the watch reduction of them, and their host copy on the way). On
        CUDA nothing here waits for the device; the first host read of the frame does. Raises
        ValueError for ``n < 0``, or for a step the live state has passed with no frame there."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        if n == 0:
            return
        target = self.step + int(n)
        while self._ahead and self._ahead[0].step < target:
            self._free.append(self._ahead.popleft())
        if self._ahead and self._ahead[0].step == target:
            self._free.append(self._frame)
            self._frame = self._ahead.popleft()
            return
        if target < self.a.step:
            raise ValueError(f"no frame at step {target}, and the live state is at step {self.a.step} already")
        self._launch(target)
        # the members are done with their frame: it may take the copy (queued after their reads of it)
        self._free.append(self._frame)
        self._frame = self._capture()

    def queue_frame(self, n: int) -> None:
        """Capture a frame ``n`` steps past the newest one (the members' frame or the last queued)
        and return at once: the live state is stepped there and copied into a free frame, which
        :meth:`advance` to that step takes without a step or a copy more. On CUDA the device then
        steps through the frames queued while the host reads the members' one (records, checks,
        writers): as many frames can be queued as the batch has besides the members' one. The
        trajectories are unchanged (the same launches in the same order; a frame is a copy); a
        member stopped while they run has its later steps discarded. Raises RuntimeError when no
        frame is free, ValueError for ``n < 1``."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        if not self._free:  # before any step is taken
            raise RuntimeError(f"all {len(self._ahead) + 1} frames are in use: read one (advance) before "
                               "capturing another")
        last = self._ahead[-1].step if self._ahead else self.step
        self._launch(last + int(n))
        self._ahead.append(self._capture())

    @property
    def queued_steps(self) -> list[int]:
        """The steps of the frames captured ahead (:meth:`queue_frame`), oldest first."""
        return [f.step for f in self._ahead]

    @property
    def free_frames(self) -> int:
        """How many more frames :meth:`queue_frame` can capture now."""
        return len(self._free)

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
            frame = self._frame
            self._watched = (self.step, [w["particle"] for w in frame.watch.read_members(frame.host_watch())])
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
        per step for the whole batch (queued after any steps :meth:`queue_frame` queued, whose scratch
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
    (``positions``, ``(B N,)`` vec3d), their watch reduction (into its own ``watch``, a
    :class:`validation.running.sims.watchdog.WatchBuffer` of the members), the step and each
    member's time, and on CUDA their host copies in page-locked memory, queued behind the copy and
    waited for at the first host read (:class:`validation.running.sims.frame.HostCopies`). The live
    state can then step on (the device works while the host records) without the members' view of
    this step changing; a batch holds several, to capture frames ahead of the one being read.
    Memory: B N 24 bytes of positions and the watch array, on the device and (CUDA) pinned on the host."""

    def __init__(self, positions: wp.array, watch):
        self.positions = wp.empty_like(positions)
        self.watch = watch
        self.step, self.time = 0, np.zeros(0)
        self._host = HostCopies([self.positions, watch.values])

    def capture(self, state, reduce_watch) -> None:
        """Copy ``state`` (a :class:`bead_model.batched.BatchedBeadState`) into the frame and run
        ``reduce_watch(positions, watch_values)`` on the copy (into the reset watch array); on CUDA
        queue the two host copies and an event."""
        wp.copy(self.positions, state.positions)
        self.watch.reset()
        reduce_watch(self.positions, self.watch.values)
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
