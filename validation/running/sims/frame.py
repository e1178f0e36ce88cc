"""The frame of a run: what its operations read at one step while the device takes the next steps.

A run records, checks and writes at its event steps. Reading the live state there makes the device
wait for the host: on an H100 the steps of a 60,000-step LBM run then cost 12-18 % more than its
kernels. A simulation that offers :meth:`capture_frame` instead copies, on the device and in stream
order, what the operations read at step k (the particles' positions, the watchdog's reductions, the
state that becomes the last good one when the check passes) and queues the host copies of the small
parts behind an event; the run loop then queues the steps to the next event and the operations read
the :class:`FrameView`, which waits for that event only. The same kernels run on the same states in
the same order, only the host reads move: the same bits on the CPU, and on CUDA the same results to
the round-off its atomic sums vary by from run to run.

:class:`HostCopies` is the host half (page-locked buffers on CUDA, plain copies on the CPU), shared
with the batched bead model's frame (:mod:`validation.running.sims.bead_batch`).
"""
from __future__ import annotations

import numpy as np
import warp as wp


class HostCopies:
    """Host copies of device arrays, queued behind the work that wrote them.

    ``arrays``: the device arrays to mirror (all on one device; frame-owned copies, not live state,
    since on the CPU :meth:`get` reads them when called). On CUDA each has a page-locked host twin:
    :meth:`queue` enqueues the device -> host copies and an event on the device's stream, and
    :meth:`get` waits for that event only (the steps queued after it run on). On the CPU
    :meth:`queue` does nothing and :meth:`get` copies the array."""

    def __init__(self, arrays: list):
        self._src = list(arrays)
        self.device = self._src[0].device
        self._event = None
        if self.device.is_cuda:
            # page-locked host buffers: the device-to-host copies are then asynchronous
            self._host = [wp.empty(a.shape, dtype=a.dtype, device="cpu", pinned=True) for a in self._src]
            self._event = wp.Event(self.device)

    def queue(self) -> None:
        """Enqueue the host copies (CUDA), after everything already on the device's stream."""
        if self._event is None:
            return
        for h, a in zip(self._host, self._src):
            wp.copy(h, a)
        # on the stream the copies ran on (the arrays' device's), not the default device's
        self.device.stream.record_event(self._event)

    def get(self, i: int) -> np.ndarray:
        """A fresh numpy array of mirrored array ``i`` as of the last :meth:`queue` (its shape and
        dtype as ``.numpy()`` gives: ``(n, 3)`` for vec3 arrays)."""
        if self._event is None:
            return np.array(self._src[i].numpy())
        wp.synchronize_event(self._event)
        return np.array(self._host[i].numpy())


class FrameView:
    """The read side of a :class:`validation.running.sims.Simulation` at the step of its last
    :meth:`capture_frame`, while the simulation itself may be steps ahead.

    ``step``, ``time``, :meth:`positions`, :meth:`observables`, :meth:`check` and :meth:`mark_good`
    are the frame's (``reader`` computes them: an object with ``positions()``, ``observables()``,
    ``check()`` and ``mark_good()`` for the frame); what does not change with the step (the scene,
    units, particle parts, box, connectivity) is the simulation's. The whole state, point data and
    lattice fields belong to the live state only: asking for them raises RuntimeError, and the run
    loop takes no frame at a step where an operation needs them
    (:meth:`validation.running.runner.Operation.reads_frame`)."""

    def __init__(self, sim, step: int, time: float, reader):
        self._sim, self._reader = sim, reader
        self.step, self.time = int(step), float(time)

    def __getattr__(self, name):
        return getattr(self._sim, name)

    def positions(self) -> np.ndarray:
        return self._reader.positions()

    def observables(self) -> dict:
        return self._reader.observables()

    def check(self) -> tuple[bool, str]:
        return self._reader.check()

    def mark_good(self) -> None:
        self._reader.mark_good()

    def _live_only(self, *_, **__):
        raise RuntimeError("the whole state, point data and fields are the live state's, not a frame's: "
                           "an operation that reads them must not return True from reads_frame")

    state_arrays = state_dict = point_data = fields = save_checkpoint = advance = _live_only
