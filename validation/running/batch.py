"""Run several bead-model scenes as one batch: the run loop of :func:`validation.running.runner.run` for a
:class:`validation.running.sims.bead_batch.BatchedBeadSimulation`, member by member.

All members advance together (one set of launches per step). At every step where an operation of
any member is due, each active member is checked by its own watchdog and its own operations run on
its :class:`~validation.running.sims.bead_batch.MemberSimulation` (the recorder, writers and checker of a
single run, unchanged). A member whose check fails stops alone: its last good state is written to
its ``last_good_state.h5``, its writers keep what they wrote, its result is the
:class:`~validation.running.runner.SimulationDiverged`, and the others run on. A member refused before the
first step (its preflight: mobility positivity, time-step limit) gets its
:class:`~validation.running.scene.SceneError` as result and is left out of the batch.

The members read a frame, a copy of the state at the event's step
(:class:`~validation.running.sims.bead_batch.BatchFrame`). Frames of the next events (up to
:data:`~validation.running.sims.bead_batch.FRAMES_AHEAD`) are captured before the host reads the
current one, so on CUDA the device steps while the host records, checks and writes, and a slow event
on the host (the members' files created before the first record) does not leave it idle; a member
stopped at an event has the steps already queued for it discarded.

Each member's :class:`~validation.running.runner.Trajectory` is its single run's: bitwise on the CPU (the
positions are, and the observables are the same host functions of them), to round-off on CUDA.
``Trajectory.wall_seconds`` of a member is its share of the batch's stepping loop (the loop's wall
time over the number of members), so that a campaign's table adds up to the time spent.
"""
from __future__ import annotations

import sys
import time as _time
from pathlib import Path

import warp as wp

from .devices import resolve_device
from .runner import Checker, Recorder, RunContext, SimulationDiverged, Trajectory
from .scene import Scene, SceneError
from .sims.bead import preflight_many
from .sims.bead_batch import BatchedBeadSimulation, frames_ahead


def run_batch(scenes: list[Scene], device: str | None = None, out_dirs: list | None = None,
              operations=None, record_every: int | None = None, progress: bool = False,
              ahead: bool | int = True) -> list:
    """Run bead scenes together; returns, per scene in order, its :class:`Trajectory` or the
    exception that ended it (:class:`SimulationDiverged`, :class:`SceneError`).

    Parameters
    ----------
    scenes : validated bead scenes that can share a batch
        (:func:`validation.running.sims.bead_batch.batch_problems`), with the same ``run.steps``,
        ``output.every`` and ``run.check_every``.
    device : as for :func:`validation.running.runner.run` (default the first scene's).
    out_dirs : per member, where a failed check writes its ``last_good_state.h5`` (None: nowhere).
    operations : ``operations(k) -> list[Operation]``, the extra operations of member k (its writers),
        run after its recorder.
    record_every : recording cadence (default ``output.every``).
    progress : one line per 10 % of the steps on stderr.
    ahead : capture the frames of the next events before the host reads the current one
        (:meth:`~validation.running.sims.bead_batch.BatchedBeadSimulation.queue_frame`), so that on
        CUDA the recording overlaps the stepping: True as many as
        :func:`~validation.running.sims.bead_batch.frames_ahead` allows, an int that many. It changes
        no result (every member's trajectory is the same bits either way); False reads each event's
        state before the next steps are queued.
    """
    if not scenes:
        return []
    s0 = scenes[0]
    for k, sc in enumerate(scenes):
        same = (sc.run.steps, sc.output.every, sc.check_every())
        if same != (s0.run.steps, s0.output.every, s0.check_every()):
            raise ValueError(f"member {k}: (steps, output.every, check_every) = {same}, member 0 "
                             f"{(s0.run.steps, s0.output.every, s0.check_every())}; a batch steps in lockstep")
    dev = resolve_device(device or s0.device)
    results: list = [None] * len(scenes)
    # members refused as a single run is before its first step, the distinct scenes checked together
    for k, exc in preflight_many(scenes, dev).items():
        results[k] = exc
    live = [k for k in range(len(scenes)) if results[k] is None]
    if not live:
        return results
    n_steps = int(s0.run.steps)
    depth = frames_ahead(len(live), scenes[live[0]].particle.vertex_count(), ahead)
    batch = BatchedBeadSimulation([scenes[k] for k in live], dev, frames=depth + 1)
    every = record_every or s0.output.every
    views, ctxs, opss, checkers = {}, {}, {}, {}
    for m, k in enumerate(live):
        sc, view = scenes[k], batch.members[m]
        traj = Trajectory(scene=sc.resolved() | {"device": dev}, device=dev, effects=sc.effects(),
                          units=dict(view.units))
        out = None if out_dirs is None or out_dirs[k] is None else Path(out_dirs[k])
        views[k], ctxs[k] = view, RunContext(sc, traj, n_steps, out)
        opss[k] = [Recorder(every)] + list(operations(k) if operations else [])
        checkers[k] = Checker(sc.check_every())
    member_of = {k: m for m, k in enumerate(live)}
    active = set(live)

    def visit(k, due_ops, check_now):
        try:
            if check_now:
                checkers[k](views[k], ctxs[k])
            for op in due_ops:
                op(views[k], ctxs[k])
        except SimulationDiverged as exc:
            for op in opss[k]:
                op.abort(views[k], ctxs[k], diverged=True)
            results[k] = exc
            active.discard(k)
            batch.deactivate(member_of[k])

    def next_target(step: int) -> int:
        events = [e for k in active for e in (op.next_event(step) for op in [checkers[k]] + opss[k])
                  if e is not None]
        return min(min(events, default=n_steps), n_steps)

    def fill() -> None:
        # capture the frames of the next events before the host reads this one: its records,
        # checks and writers then run while the device steps
        while batch.free_frames:
            last = (batch.queued_steps or [batch.step])[-1]
            if last >= n_steps:
                return
            batch.queue_frame(next_target(last) - last)

    def attach() -> None:
        for k in live:
            for op in opss[k]:
                op.attach(views[k], ctxs[k])

    overlap = wp.get_device(dev).is_cuda
    if not overlap:  # a CPU launch returns when its steps are done: nothing to overlap them with
        attach()
    # the loop's clock starts with the first steps queued; on CUDA the members' writers are created
    # while the device takes the first events' steps
    t0 = _time.perf_counter()
    fill()
    if overlap:
        attach()
    for k in live:
        visit(k, [op for op in opss[k] if op.due(0, n_steps)], True)
    next_report = 0.1
    while batch.step < n_steps and active:
        target = next_target(batch.step)
        batch.advance(target - batch.step)
        fill()
        for k in sorted(active):
            due = [op for op in opss[k] if op.due(batch.step, n_steps)]
            if due or checkers[k].due(batch.step, n_steps):
                visit(k, due, True)
        if progress and batch.step >= next_report * n_steps:
            print(f"batch of {len(live)}: step {batch.step}/{n_steps}, {len(active)} running, "
                  f"{_time.perf_counter() - t0:.1f} s", file=sys.stderr)
            next_report += 0.1
    share = (_time.perf_counter() - t0) / len(live)
    for k in live:
        if results[k] is None:
            ctxs[k].trajectory.wall_seconds = share
            for op in opss[k]:
                op.close(views[k], ctxs[k])
            results[k] = ctxs[k].trajectory
    return results
