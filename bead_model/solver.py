"""Stokesian dynamics of one bead-model particle (ring or capsule), paper eq. (beaddynamics):

    dr_i/dt = u0(r_i) + sum_j M_ij F_j,     F_j = -grad_j V + F_g / N

with ``M`` an :class:`~bead_model.mobility.Oseen` or :class:`~bead_model.mobility.Blake`
mobility, ``u0`` an optional imposed flow (:mod:`bead_model.flows`) and the forces (elastic terms
and the external force F_g split over the beads, :class:`bead_model.particles.UniformForce`)
from a :class:`bead_model.particles.ParticleModel`. Overdamped, non-Brownian; fixed time step.

One velocity evaluation is, in order: forces -> mobility -> imposed flow. The integrator
(:mod:`bead_model.integrators`) combines one or more evaluations into a step. Units are the bead
model's own (eta = 1, d = 60, ...); positions are float64 always (docs/conventions.md §4), in the paper
frame.

The solver steps (:meth:`BeadSolver.step`, :meth:`BeadSolver.advance`, as warp.sim's
``step(state_in, state_out, dt)``); recording, checks and outputs are the one run loop of
:mod:`validation.running.runner`, which a bead scene runs through.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .flows import ImposedFlow
from .integrators import DEFAULT_INTEGRATOR, Integrator, make_integrator
from .mobility import Mobility

__all__ = ["BeadState", "BeadSolver"]


class BeadState:
    """Per-step data of the bead solver.

    Attributes:
        positions: ``wp.array(dtype=wp.vec3d)``, shape ``(N,)``, bead positions (paper frame).
        time: simulated time (bead-model units), float.
        step: number of steps taken, int.
    """

    def __init__(self, positions: wp.array, time: float = 0.0, step: int = 0):
        if not isinstance(positions, wp.array) or positions.dtype != wp.vec3d or positions.ndim != 1:
            raise ValueError(f"positions must be a 1-d wp.array of wp.vec3d, got {positions!r}")
        self.positions = positions
        self.time = float(time)
        self.step = int(step)

    def positions_numpy(self) -> np.ndarray:
        """Host copy of the positions, ``(N, 3)`` float64 (a device-to-host transfer)."""
        return self.positions.numpy().astype(np.float64)


class BeadSolver:
    """Advance a bead-model particle through ``dr/dt = u0(r) + M F``.

    Args:
        particle: a :class:`bead_model.particles.ParticleModel` built with ``dtype=wp.float64``
            (its terms give the forces, the external force included when declared), or a
            :class:`bead_model.particles.ParticleGroup` of several (one mobility product over all
            their beads; :meth:`new_state` then needs the positions, ``ParticleGroup.placed``).
        mobility: :class:`~bead_model.mobility.Oseen` (no walls) or
            :class:`~bead_model.mobility.Blake` (one or two walls).
        flow: an :class:`~bead_model.flows.ImposedFlow` or None (quiescent fluid: nothing launched).
        integrator: an :class:`~bead_model.integrators.Integrator` or its name (``"euler"``,
            ``"heun"``); default :data:`bead_model.integrators.DEFAULT_INTEGRATOR` (Euler).
        device: Warp device; default the particle's. Must equal the particle's device.
    """

    def __init__(self, particle, mobility: Mobility, flow: ImposedFlow | None = None,
                 integrator: Integrator | str = DEFAULT_INTEGRATOR, device=None):
        if getattr(particle, "dtype", None) != wp.float64:
            raise ValueError(
                f"particle must be built with dtype=wp.float64 (positions are float64), got "
                f"{getattr(particle, 'dtype', None)!r}"
            )
        if not isinstance(mobility, Mobility):
            raise ValueError(f"mobility must be an Oseen or Blake object, got {mobility!r}")
        if flow is not None and not isinstance(flow, ImposedFlow):
            raise ValueError(f"flow must be an ImposedFlow or None, got {flow!r}")
        self.device = wp.get_device(device if device is not None else particle.device)
        if self.device != wp.get_device(particle.device):
            raise ValueError(f"device {self.device} differs from the particle's device {particle.device}")
        self.particle = particle
        self.mobility = mobility
        self.flow = flow
        self.integrator = make_integrator(integrator) if isinstance(integrator, str) else integrator
        if not isinstance(self.integrator, Integrator):
            raise ValueError(f"integrator must be an Integrator or a name, got {integrator!r}")
        self.n = int(particle.n_vertices)
        self.forces = wp.zeros(self.n, dtype=wp.vec3d, device=self.device)
        self._graphs = {}

    # ------------------------------------------------------------------------------------------
    def new_state(self, positions: np.ndarray | None = None, offset=(0.0, 0.0, 0.0)) -> BeadState:
        """A state at ``positions`` (numpy ``(N, 3)``, default the particle's reference shape)
        shifted by ``offset`` (3,), e.g. ``(x_c, 0, 0)`` to place the particle at lateral x_c.
        Raises ValueError if a bead is outside the fluid."""
        if positions is None and not hasattr(self.particle, "reference_positions"):
            raise ValueError("a particle group has no one reference shape: give the positions (ParticleGroup.placed)")
        x = self.particle.reference_positions if positions is None else np.asarray(positions, dtype=np.float64)
        if x.shape != (self.n, 3):
            raise ValueError(f"positions must have shape ({self.n}, 3), got {x.shape}")
        x = x + np.asarray(offset, dtype=np.float64).reshape(1, 3)
        self.mobility.check_positions(x)
        return BeadState(wp.array(x, dtype=wp.vec3d, device=self.device))

    def velocity(self, positions: wp.array, out: wp.array) -> None:
        """Bead velocities at ``positions`` into ``out`` (both ``(N,)`` vec3d on the device):
        forces (all particle terms) -> mobility (overwrites ``out``) -> imposed flow (adds)."""
        self.particle.compute_forces(positions, self.forces)
        self.mobility.velocities(positions, self.forces, out)
        if self.flow is not None:
            self.flow.add_velocities(positions, out)

    def step(self, state_in: BeadState, state_out: BeadState, dt: float) -> None:
        """Advance ``state_in`` by ``dt`` into ``state_out`` (distinct states; the caller swaps).
        No host reads."""
        if state_in.positions is state_out.positions:
            raise ValueError("state_in and state_out must hold distinct position arrays")
        self.integrator.step(self.velocity, state_in.positions, state_out.positions, dt)
        state_out.time = state_in.time + float(dt)
        state_out.step = state_in.step + 1

    def advance(self, state_a: BeadState, state_b: BeadState, n_steps: int, dt: float,
                use_graph: bool = True) -> BeadState:
        """Take ``n_steps`` steps of ``dt``, ping-ponging between ``state_a`` (the start) and
        ``state_b``; returns the state holding the result (``state_a`` for an even count).

        On CUDA with ``use_graph``, a pair of steps (a -> b -> a) is captured once per
        (state pair, dt) into a CUDA graph and replayed, removing the per-launch overhead that
        dominates small particles; elsewhere the steps are launched one by one. No host reads.
        """
        n_steps = _nonneg_int("n_steps", n_steps)
        if state_a.positions is state_b.positions:
            raise ValueError("state_a and state_b must hold distinct position arrays")
        cur, nxt = state_a, state_b
        t0, k0 = state_a.time, state_a.step
        pairs, odd = divmod(n_steps, 2)
        if self.device.is_cuda and use_graph and pairs > 0:
            # keyed by device addresses: a graph replays raw pointers
            key = (cur.positions.ptr, nxt.positions.ptr, float(dt))
            graph = self._graphs.get(key)
            if graph is None:
                if len(self._graphs) >= 8:
                    self._graphs.clear()
                # first pair outside the capture: loads modules, allocates integrator scratch
                self.step(cur, nxt, dt)
                self.step(nxt, cur, dt)
                pairs -= 1
                with wp.ScopedCapture(device=self.device) as cap:
                    self.step(cur, nxt, dt)
                    self.step(nxt, cur, dt)
                graph = cap.graph
                self._graphs[key] = graph
            for _ in range(pairs):
                wp.capture_launch(graph)
        else:
            for _ in range(pairs):
                self.step(cur, nxt, dt)
                self.step(nxt, cur, dt)
        if odd:
            self.step(cur, nxt, dt)
            cur, nxt = nxt, cur
        # host-side counters (the capture advanced them without running kernels)
        cur.time, cur.step = t0 + n_steps * float(dt), k0 + n_steps
        return cur


def _nonneg_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
    return int(v)
