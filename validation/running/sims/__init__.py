"""One interface for both solvers: a :class:`Simulation` is what a validated scene assembles to.

The bead-model adapter (:mod:`.bead`) and the lattice Boltzmann adapter (:mod:`.lbm`) are siblings;
each builds its solver from the scene's **effects** only (a part whose effect is absent is never
constructed, so none of its kernels can launch). The run loop, the campaigns, the studies and the
figures drive a simulation through this interface alone (:func:`validation.running.runner.run`), never a
solver assembled by hand.

The solver registry (:mod:`validation.running.solvers`) names the adapter of each ``solver.kind`` and
assembles it (:func:`validation.running.solvers.assemble`).

Layering: ``scene`` <- ``sims.observables``, ``sims.particle`` <- ``sims.bead`` / ``sims.lbm`` <-
``solvers`` <- ``runner`` <- ``vm`` / ``campaigns`` / ``cli``; imports go downward only.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..scene import Scene


@runtime_checkable
class Simulation(Protocol):
    """What a run needs from a solver.

    Attributes:
        scene: the validated :class:`validation.running.scene.Scene` it was built from.
        step: steps taken (int); time: simulated time (float, scene units).
        dt: time per step (scene units; 1 for the LBM).
        has_particle, has_fields: whether :meth:`positions` / :meth:`fields` return data.
        particle_name: H5MD particle group name (of the one particle; several: their parts' names).
        units: unit names, keys "system", "length", "time", "velocity", "force".
    """

    scene: Scene
    has_particle: bool
    has_fields: bool
    particle_name: str
    units: dict

    @property
    def step(self) -> int: ...

    @property
    def time(self) -> float: ...

    def advance(self, n: int) -> None:
        """Take ``n`` steps without host reads (CUDA graphs where the solver has them)."""

    def positions(self) -> np.ndarray:
        """``(N, 3)`` float64 particle positions, paper frame (host copy): every particle's, laid
        out as :meth:`particle_parts` says."""

    def observables(self) -> dict:
        """name -> (value, unit string); see :func:`validation.running.sims.particle.particle_observables`."""

    def connectivity(self) -> np.ndarray:
        """``(F, 3)`` triangles or ``(B, 2)`` bonds, int (of the one particle)."""

    def particle_parts(self) -> list:
        """One :class:`validation.running.sims.particle.ParticlePart` per particle (its output name,
        its vertex range of :meth:`positions`, its cells); the writers store each on its own."""

    def box(self) -> tuple[list, list]:
        """(edges (3,) [length], boundary 3 x "periodic"/"none") of the domain. A simulation with
        a periodic axis also has ``box_lower()``: the (3,) lower corner of that box [length]."""

    def point_data(self) -> dict:
        """Per-vertex arrays for VTK, name -> ``(N, 3)`` float64 (the same names for both solvers)."""

    def fields(self) -> dict | None:
        """Fluid fields for VTK/HDF5 (LBM), else None."""

    def check(self) -> tuple[bool, str]:
        """(ok, cause): the device watchdog (:mod:`validation.running.sims.watchdog`: one reduction per
        layer, one small device -> host copy); ``cause`` names every failed check and its values."""

    def state_arrays(self) -> dict:
        """The whole per-step state: checkpoint name -> live device array (:mod:`validation.running.checkpoint`)."""

    def load_state(self, arrays: dict, step: int, time: float) -> None:
        """Overwrite the current state with host arrays (a checkpoint's) at ``step`` / ``time``."""

    def save_checkpoint(self, path) -> object:
        """Write the current state as an HDF5 checkpoint (atomically); returns the path."""

    def mark_good(self) -> None:
        """Remember the current state as the last good one (device copies, no host read)."""

    def save_last_good(self, path) -> object:
        """Write the last good state to ``path`` as an HDF5 checkpoint; returns the path.

        Optional: ``capture_frame()`` (the LBM), a :class:`validation.running.sims.frame.FrameView`
        of this step that the run loop's operations read while the next steps are queued
        (:func:`validation.running.runner.run`, ``ahead``)."""


def built_effects(sim: Simulation) -> list[str]:
    """The effects read back off a constructed simulation (for the "only declared effects" test)."""
    return sim.built_effects()
