"""The registry of solver kinds: ``solver.kind`` -> what a run of that kind is built from and what
the rest of the code asks of it, so that no code outside a solver's own modules branches on its
name.

A :class:`SolverKind` names the simulation adapter (:class:`validation.running.sims.Simulation`), its
batched form, the checks made before the first step, the memory estimate's items, the cost model
of a step, its units and the lattice it allocates. The scene schema's section of the kind (its keys,
its consistency checks, its viscosity: :class:`validation.running.scene.LBMSolver`,
:class:`validation.running.scene.BeadSolver`) is the other half; a new kind is its section, its adapter
module and one :class:`SolverKind` row here.

:func:`assemble`, :func:`preflight` and :func:`estimate_memory` are what the runner, the CLI and the
campaigns call.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from .memory import MemoryEstimate, Parts, bead_items, lbm_items, run_items
from .scene import Scene
from .sims import Simulation
from .sims.bead import BeadSimulation, preflight as bead_preflight
from .sims.bead_batch import BatchedBeadSimulation
from .sims.lbm import LBMSimulation, preflight as lbm_preflight


def _vertex_count(scene: Scene) -> int:
    """The beads of all the scene's particles."""
    return sum(p.n_beads if p.kind == "ring" else p.vertex_count() for _, p in scene.particle_entries())


@dataclass(frozen=True)
class SolverKind:
    """One solver kind.

    Attributes:
        name: the scene's ``solver.kind``.
        simulation: the adapter class, ``(scene, device) -> Simulation``.
        batch: the adapter of a batch of scenes of this kind run as one solver, or None.
        preflight: ``scene -> None``: the checks before the first step that the scene's own
            validation does not make (SceneError naming the key).
        memory_items: ``(scene, cuda, steps, parts) -> None``: the allocations of the solver
            (:mod:`validation.running.memory`).
        fluid_observables: the observables a run reports besides the particle's (the LBM's mass).
        lattice: whether its scenes have a lattice (what :func:`validation.running.scaling.scale_scene`
            refines).
        lattice_nodes: ``scene -> int``: lattice nodes allocated (0 without a lattice).
        cpu_work: ``(scene, steps) -> (work, what)``: the work that makes a scene GPU-sized.
        cpu_sized_limit: the work above which it counts as GPU-sized on the CPU (about ten minutes on
            one core, docs/performance.md).
        step_cost: ``(scene, cost) -> seconds`` of one step from a table of unit costs
            (:data:`validation.analysis.vm.COST`).
    """

    name: str
    simulation: type
    batch: type | None
    preflight: Callable[[Scene], None]
    memory_items: Callable
    fluid_observables: tuple[str, ...]
    lattice: bool
    lattice_nodes: Callable[[Scene], int]
    cpu_work: Callable[[Scene, int], tuple[float, str]]
    cpu_sized_limit: float
    step_cost: Callable[[Scene, dict], float]

    @property
    def units(self) -> dict:
        """The unit table of its runs (the adapter's ``units``)."""
        return self.simulation.units


def _lbm_work(scene: Scene, steps: int) -> tuple[float, str]:
    return float(math.prod(scene.lattice_shape())) * steps, "lattice updates"


def _bead_work(scene: Scene, steps: int) -> tuple[float, str]:
    return float(_vertex_count(scene)) ** 2 * steps, "bead pair evaluations"


def _lbm_step_cost(scene: Scene, c: dict) -> float:
    nx, ny, nz = scene.lattice_shape()
    return nx * ny * nz * c["lbm_cell"] + _vertex_count(scene) * c["ibm_vertex"] + c["launch"]


def _bead_step_cost(scene: Scene, c: dict) -> float:
    n = _vertex_count(scene)
    evals = 2 if scene.solver.integrator == "heun" else 1
    pair = c["oseen_pair"] if scene.resolved_mobility() == "oseen" else c["blake_pair"]
    return evals * (n * n * pair + c["launch"])


SOLVERS: dict[str, SolverKind] = {k.name: k for k in (
    SolverKind("lbm", LBMSimulation, None, lbm_preflight, lbm_items, ("mass",), True,
               lambda s: math.prod(s.lattice_shape()), _lbm_work, 5e9, _lbm_step_cost),
    SolverKind("bead", BeadSimulation, BatchedBeadSimulation, bead_preflight, bead_items, (), False,
               lambda s: 0, _bead_work, 2e11, _bead_step_cost),
)}
"""Every solver kind, by ``solver.kind``."""


def solver_kind(scene: Scene) -> SolverKind:
    """The :class:`SolverKind` of ``scene`` (``scene.solver.kind``)."""
    return SOLVERS[scene.solver.kind]


def assemble(scene: Scene, device: str) -> Simulation:
    """The simulation object for ``scene`` on ``device`` ("cpu" or "cuda:N"); refuses bad
    parameters (:class:`validation.running.scene.SceneError`) before anything is stepped."""
    return solver_kind(scene).simulation(scene, device)


def preflight(scene: Scene) -> None:
    """Every check a run makes before its first step, without stepping (``lbib check``): raises
    :class:`validation.running.scene.SceneError` naming the key. The scene's own validation covers the LBM
    (lattice speeds, tau, the particle and its IBM support inside the box) and the kind's preflight
    adds the rest: the lattice size Warp can address (LBM), the positivity of the mobility matrix
    and the time-step limit (bead model)."""
    solver_kind(scene).preflight(scene)


def estimate_memory(scene: Scene, device: str = "cpu", steps: int | None = None) -> MemoryEstimate:
    """The bytes a run of ``scene`` (``lbib run``: :func:`validation.running.runner.run_scene`) allocates on
    ``device`` ("cpu" or "cuda:N"), itemised, from the scene alone (nothing is allocated): the
    solver kind's items, then every run's (:func:`validation.running.memory.run_items`); ``steps``
    overrides ``run.steps`` (it sets the number of records buffered). See :mod:`validation.running.memory`
    for what is counted; :meth:`MemoryEstimate.peak` is the largest moment."""
    kind = solver_kind(scene)
    steps = int(steps or scene.run.steps)
    out = Parts()
    kind.memory_items(scene, device.startswith("cuda"), steps, out)
    run_items(scene, steps, out, len(kind.fluid_observables))
    return MemoryEstimate(scene.meta.name, device, tuple(out.items), kind.lattice_nodes(scene))
