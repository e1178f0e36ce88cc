"""What both simulation adapters share about their state: the whole per-step state as named device
arrays, host copies of it (checkpoints), and the device copy kept as the last good state.

An adapter implements ``state_arrays()`` (name -> the live ``wp.array`` of the current state, every
array a step reads that an earlier step wrote; the names of :mod:`validation.running.checkpoint`) and
``_set_counters(step, time)``; this mixin gives it :meth:`state_dict`, :meth:`load_state`,
:meth:`save_checkpoint`, :meth:`mark_good` and :meth:`save_last_good`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from ..checkpoint import write_checkpoint


class StateMixin:
    """Checkpoint / last-good-state plumbing over ``state_arrays()`` (see the module docstring)."""

    def state_arrays(self) -> dict:  # pragma: no cover - implemented by the adapters
        raise NotImplementedError

    def _set_counters(self, step: int, time: float) -> None:  # pragma: no cover
        raise NotImplementedError

    def state_dict(self) -> dict:
        """Host copies of the whole state: name -> numpy array (vec3 arrays as ``(n, 3)``)."""
        return {k: a.numpy() for k, a in self.state_arrays().items()}

    def load_state(self, arrays: dict, step: int, time: float) -> None:
        """Overwrite the current state with ``arrays`` (name -> numpy, as :meth:`state_dict` gives)
        at ``step`` / ``time``. Raises ValueError naming a missing, extra or mis-shaped array."""
        live = self.state_arrays()
        missing, extra = sorted(set(live) - set(arrays)), sorted(set(arrays) - set(live))
        if missing or extra:
            raise ValueError(f"checkpoint state does not fit this simulation: missing {missing}, unexpected {extra}")
        for name, dst in live.items():
            src = np.asarray(arrays[name])
            want = dst.numpy().shape
            if src.shape != want:
                raise ValueError(f"checkpoint array {name!r} has shape {src.shape}, this simulation's {want}")
            dst.assign(src.astype(dst.numpy().dtype, copy=False))
        self._set_counters(int(step), float(time))

    def save_checkpoint(self, path) -> Path:
        """Write the current state as an HDF5 checkpoint (atomically). Returns the path."""
        return write_checkpoint(path, self.scene, self.step, self.time, self.state_dict(), self.device)

    def mark_good(self) -> None:
        """Keep a device copy of the whole current state as the last good one (device copies only,
        no host synchronisation)."""
        self._copy_state("_good")
        self._good_counters = (self.step, self.time)

    def _copy_state(self, attr: str) -> None:
        # device copies of the whole live state into the dict of buffers self.<attr> (made on first use)
        live = self.state_arrays()
        buf = getattr(self, attr, None)
        if buf is None or set(buf) != set(live):
            buf = {k: wp.empty_like(a) for k, a in live.items()}
            setattr(self, attr, buf)
        for k, a in live.items():
            wp.copy(buf[k], a)

    def stage_good(self) -> None:
        """Copy the whole current state (device copies, in stream order) into a second set of
        buffers, the candidate for the last good state: the frame's (:mod:`.frame`) state, which
        :meth:`promote_good` makes the last good one once the frame's check has passed. Until then
        the last good state is the previous one, whatever the steps queued after this do."""
        self._copy_state("_staged")

    def promote_good(self, step: int, time: float) -> None:
        """The staged state (:meth:`stage_good`, of ``step`` / ``time``) becomes the last good one;
        the buffers of the previous last good state are the next candidate's (no copy)."""
        self._good, self._staged = self._staged, getattr(self, "_good", None)
        self._good_counters = (int(step), float(time))

    def save_last_good(self, path) -> Path:
        """Write the last good state (:meth:`mark_good`) as an HDF5 checkpoint. Returns the path."""
        step, time = self._good_counters
        return write_checkpoint(path, self.scene, step, time, {k: a.numpy() for k, a in self._good.items()},
                                self.device)
