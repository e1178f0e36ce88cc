"""Stokesian dynamics of B independent bead-model particles advanced together, one launch per
operation for the whole batch:

    dr_i^(b)/dt = u0^(b)(r_i^(b)) + sum_j M_ij F_j^(b),     member b = 0 ... B - 1

Every member is the same particle (mesh, terms, kind of mobility and its walls), with its own
moduli, external force, imposed flow (u0 or gammadot), time step and initial positions; the beads of
different members do not interact. One velocity evaluation is, as in
:class:`bead_model.solver.BeadSolver`: forces (:mod:`.terms`) -> mobility (the mobility's
:func:`bead_model.mobility.pair_kernel` over members) -> imposed flow; the integrators are Euler and
Heun with a per-member dt. Positions are float64, flat ``(B N,)`` arrays, member-major.

On the CPU each member's trajectory is bitwise its single run's (the same element functions, the
same order of every sum); on CUDA it agrees to round-off (atomic sums in another order). A member
can be switched off (:meth:`BatchedBeadSolver.deactivate`): its kernels return at once and its
positions stay as they were, so a member that diverged stops alone and the others run on.

Memory per member: about 8 N vec3d arrays (two states, forces, two integrator stages, two
constraint gradients, the mobility's output): 8 x 24 N bytes, 123 kB for N = 642. Cost per step:
the mobility, B N^2 pair terms (times 1 + walls), in one launch of B N (x split) threads.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..flows import ImposedFlow, PoiseuilleFlow, ShearFlow
from ..flows import poiseuille_velocity as _poiseuille
from ..flows import shear_velocity as _shear
from ..mobility import Mobility
from .terms import batched_terms

__all__ = ["BatchedBeadState", "BatchedBeadSolver"]


@wp.kernel
def _add_poiseuille_batch(x: wp.array(dtype=wp.vec3d), u0: wp.array(dtype=wp.float64),
                          inv_d2: wp.array(dtype=wp.float64), n: int, active: wp.array(dtype=wp.int32),
                          vel: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    if active[b] == 0:
        return
    k = b * n + i
    vel[k] = vel[k] + _poiseuille(x[k], u0[b], inv_d2[b])


@wp.kernel
def _add_shear_batch(x: wp.array(dtype=wp.vec3d), gammadot: wp.array(dtype=wp.float64), n: int,
                     active: wp.array(dtype=wp.int32), vel: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    if active[b] == 0:
        return
    k = b * n + i
    vel[k] = vel[k] + _shear(x[k], gammadot[b])


@wp.kernel
def _axpy_batch(x: wp.array(dtype=wp.vec3d), v: wp.array(dtype=wp.vec3d), dt: wp.array(dtype=wp.float64), n: int,
                active: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    k = b * n + i
    if active[b] == 0:
        out[k] = x[k]  # a stopped member keeps its positions
        return
    out[k] = x[k] + v[k] * dt[b]


@wp.kernel
def _trapezoid_batch(x: wp.array(dtype=wp.vec3d), k1: wp.array(dtype=wp.vec3d), k2: wp.array(dtype=wp.vec3d),
                     half_dt: wp.array(dtype=wp.float64), n: int, active: wp.array(dtype=wp.int32),
                     out: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    k = b * n + i
    if active[b] == 0:
        out[k] = x[k]
        return
    out[k] = x[k] + (k1[k] + k2[k]) * half_dt[b]







class BatchedBeadState:
    """Per-step data of a batch.

    Attributes:
        positions: ``wp.array(dtype=wp.vec3d)``, shape ``(B N,)``, member b's beads at ``b N ...``.
        time: ``(B,)`` float64 numpy, each member's simulated time; step: steps taken (int, shared).
    """

    def __init__(self, positions: wp.array, n_members: int, time=None, step: int = 0):
        if not isinstance(positions, wp.array) or positions.dtype != wp.vec3d or positions.ndim != 1:
            raise ValueError(f"positions must be a 1-d wp.array of wp.vec3d, got {positions!r}")
        self.positions = positions
        self.n_members = int(n_members)
        self.time = np.zeros(self.n_members) if time is None else np.array(time, dtype=np.float64)
        self.step = int(step)

    def member_positions(self, positions_np: np.ndarray | None = None) -> np.ndarray:
        """Host copy ``(B, N, 3)`` float64 (one device-to-host transfer, or a view of ``positions_np``)."""
        x = self.positions.numpy() if positions_np is None else positions_np
        return np.asarray(x, dtype=np.float64).reshape(self.n_members, -1, 3)


class BatchedBeadSolver:
    """Advance B bead-model particles through ``dr/dt = u0(r) + M F``, all in one set of launches.

    Args:
        particles: B :class:`bead_model.particles.ParticleModel` (float64) of one mesh and one term
            list; their term parameters may differ (:func:`.terms.check_same_particle`).
        mobility: one :class:`~bead_model.mobility.Mobility` for all (its kind, bead radius, viscosity
            and walls are shared).
        flows: None (no imposed flow for any member) or B flows of one kind (PoiseuilleFlow or
            ShearFlow) whose parameters may differ.
        integrator: ``"euler"`` or ``"heun"`` (alias ``"rk2"``).
        dts: B positive time steps (or one, for all).
        device: Warp device of the particles.
    """

    def __init__(self, particles: list, mobility: Mobility, flows: list | None, integrator: str, dts, device=None):
        if not isinstance(mobility, Mobility):
            raise ValueError(f"mobility must be a Mobility, got {mobility!r}")
        self.n_members = len(particles)
        self.device = wp.get_device(device if device is not None else particles[0].device)
        self.terms = batched_terms(particles, self.device)
        self.particles = list(particles)
        self.n = int(particles[0].n_vertices)
        self.mobility = mobility
        self.integrator = {"euler": "euler", "heun": "heun", "rk2": "heun"}.get(str(integrator).lower())
        if self.integrator is None:
            raise ValueError(f"integrator must be 'euler' or 'heun', got {integrator!r}")
        dts = np.broadcast_to(np.asarray(dts, dtype=np.float64), (self.n_members,)).copy()
        if not np.all(np.isfinite(dts)) or np.any(dts <= 0):
            raise ValueError(f"dts must be finite and > 0, got {dts.tolist()}")
        self.dts = dts
        dev = self.device
        self._dt = wp.array(dts, dtype=wp.float64, device=dev)
        self._half_dt = wp.array(np.array([0.5 * float(d) for d in dts]), dtype=wp.float64, device=dev)
        self.flow_kind, self._flow_args = self._flows(flows)
        self.active_np = np.ones(self.n_members, dtype=np.int32)
        self.active = wp.array(self.active_np, dtype=wp.int32, device=dev)
        total = self.n_members * self.n
        self.forces = wp.zeros(total, dtype=wp.vec3d, device=dev)
        self._k1 = wp.zeros(total, dtype=wp.vec3d, device=dev)
        self._k2 = wp.zeros(total, dtype=wp.vec3d, device=dev)
        self._graphs = {}

    def _flows(self, flows):
        if flows is None or all(f is None for f in flows):
            return None, []
        if len(flows) != self.n_members or any(not isinstance(f, ImposedFlow) for f in flows):
            raise ValueError("flows must be None or one ImposedFlow per member")
        kinds = {type(f) for f in flows}
        if len(kinds) != 1:
            raise ValueError(f"the members' flows must be of one kind, got {sorted(k.__name__ for k in kinds)}")
        arr = lambda v: wp.array(np.asarray(v, dtype=np.float64), dtype=wp.float64, device=self.device)  # noqa: E731
        if isinstance(flows[0], PoiseuilleFlow):
            return "poiseuille", [arr([f.u0 for f in flows]), arr([1.0 / f.d**2 for f in flows])]
        if isinstance(flows[0], ShearFlow):
            return "shear", [arr([f.gammadot for f in flows])]
        raise ValueError(f"flow {flows[0]!r} has no batched form")

    # ------------------------------------------------------------------------------------------
    def new_state(self, positions: np.ndarray) -> BatchedBeadState:
        """A state at ``positions``, ``(B, N, 3)`` float64 (e.g. each member's reference shape
        shifted to its x_c). Raises ValueError if a bead is outside the fluid."""
        x = np.asarray(positions, dtype=np.float64)
        if x.shape != (self.n_members, self.n, 3):
            raise ValueError(f"positions must have shape ({self.n_members}, {self.n}, 3), got {x.shape}")
        for k in range(self.n_members):
            try:
                self.mobility.check_positions(x[k])
            except ValueError as exc:
                raise ValueError(f"member {k}: {exc}") from None
        return BatchedBeadState(wp.array(x.reshape(-1, 3), dtype=wp.vec3d, device=self.device), self.n_members)

    def deactivate(self, members) -> None:
        """Stop the given members (indices): from the next step on none of their kernels runs and
        their positions stay. Safe between graph replays (the flags are read on the device)."""
        for k in np.atleast_1d(members):
            self.active_np[int(k)] = 0
        self.active.assign(self.active_np)

    def velocity(self, positions: wp.array, out: wp.array) -> None:
        """Every active member's bead velocities at ``positions`` into ``out`` (``(B N,)`` vec3d):
        forces -> mobility (overwrites ``out``) -> imposed flow (adds). No host reads."""
        self.forces.zero_()
        for t in self.terms:
            t.eval_forces(positions, self.forces, self.active)
        self.mobility.velocities(positions, self.forces, out, members=self.n_members, active=self.active)
        if self.flow_kind is None:
            return
        dim, dev = (self.n_members, self.n), self.device
        if self.flow_kind == "poiseuille":
            wp.launch(_add_poiseuille_batch, dim=dim, inputs=[positions, *self._flow_args, self.n, self.active],
                      outputs=[out], device=dev)
        else:
            wp.launch(_add_shear_batch, dim=dim, inputs=[positions, self._flow_args[0], self.n, self.active],
                      outputs=[out], device=dev)

    def step(self, state_in: BatchedBeadState, state_out: BatchedBeadState) -> None:
        """One step of every member (its own dt) from ``state_in`` into ``state_out`` (distinct
        arrays; the caller swaps). Euler: ``r1 = r0 + dt v(r0)``; Heun: ``r* = r0 + dt v(r0)``,
        ``r1 = r0 + dt/2 (v(r0) + v(r*))``. No host reads."""
        if state_in.positions is state_out.positions:
            raise ValueError("state_in and state_out must hold distinct position arrays")
        dim, dev, n = (self.n_members, self.n), self.device, self.n
        x0, x1 = state_in.positions, state_out.positions
        self.velocity(x0, self._k1)
        wp.launch(_axpy_batch, dim=dim, inputs=[x0, self._k1, self._dt, n, self.active], outputs=[x1], device=dev)
        if self.integrator == "heun":
            self.velocity(x1, self._k2)
            wp.launch(_trapezoid_batch, dim=dim, inputs=[x0, self._k1, self._k2, self._half_dt, n, self.active],
                      outputs=[x1], device=dev)
        state_out.step = state_in.step + 1
        state_out.time = state_in.time + self.dts * self.active_np

    def advance(self, state_a: BatchedBeadState, state_b: BatchedBeadState, n_steps: int,
                use_graph: bool = True) -> BatchedBeadState:
        """Take ``n_steps`` steps ping-ponging between ``state_a`` (the start) and ``state_b``;
        returns the state holding the result. On CUDA a pair of steps is captured once per state
        pair into a graph and replayed (the active flags are read on the device, so stopping a
        member needs no new capture). No host reads."""
        n_steps = int(n_steps)
        if n_steps < 0:
            raise ValueError(f"n_steps must be >= 0, got {n_steps}")
        cur, nxt = state_a, state_b
        t0, k0 = state_a.time.copy(), state_a.step
        pairs, odd = divmod(n_steps, 2)
        if self.device.is_cuda and use_graph and pairs > 0:
            key = (cur.positions.ptr, nxt.positions.ptr)
            graph = self._graphs.get(key)
            if graph is None:
                self.step(cur, nxt)  # first pair outside the capture: module loads
                self.step(nxt, cur)
                pairs -= 1
                with wp.ScopedCapture(device=self.device) as cap:
                    self.step(cur, nxt)
                    self.step(nxt, cur)
                graph = self._graphs[key] = cap.graph
            for _ in range(pairs):
                wp.capture_launch(graph)
        else:
            for _ in range(pairs):
                self.step(cur, nxt)
                self.step(nxt, cur)
        if odd:
            self.step(cur, nxt)
            cur, nxt = nxt, cur
        cur.time = t0 + n_steps * self.dts * self.active_np
        cur.step = k0 + n_steps
        return cur
