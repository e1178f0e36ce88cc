"""The capsule (or ring) in the lattice Boltzmann fluid: immersed boundary coupling, written out once.

One coupled step, dt = 1 lattice time unit (:meth:`IBMSolver.step`)::

    1. forces      F_v = particle.compute_forces(X^n)        membrane terms (+ surface F_g / N)
    2. spread      f(x) = sum_v F_v delta_h(x - X_v^n)        into the fluid's force field, zeroed first
                   [+ interior:  F_g / n_inside on the nodes enclosed by the membrane at X^n]
                   [+ periodic box: -F_total / n_cell on every node (Hasimoto's counter force)]
    3. fluid       f_q^{n+1} = collide-stream(f_q^n) with Guo forcing by f(x)
    4. velocity    u^{n+1} = (sum_q c_q f_q^{n+1} + f / 2) / rho  (half-force corrected, the velocity
                   consistent with the forcing; FluidSolver.macroscopic)
    5. interpolate U_v = sum_x u^{n+1}(x) delta_h(x - X_v^n)
    6. move        X_v^{n+1} = X_v^n + dt U_v                 (or Adams-Bashforth 2 with U of step n-1)

No step reads anything back to the host: launch sizes and kernel arguments are fixed at
construction, the number of enclosed nodes stays on the device, so on CUDA pairs of steps
(A -> B -> A, which restores the buffer roles) are captured once into CUDA graphs and replayed
(:meth:`IBMSolver.run`). Host reads happen only in :meth:`IBMSolver.check` and the output helpers.

By default (``LaunchConfig.fused``) the steps above run as four launches with the force field and u only in a
box around the particle, one per particle of a group (:mod:`lbib.ibm.fused`); the fluid state's
``force`` still holds the force of the last step everywhere, but its ``rho``/``u`` arrays are not
written by the step (use ``FluidSolver.macroscopic``/``fields`` or :meth:`IBMSolver.snapshot`, which
evaluate them).
``LaunchConfig(fused=False)`` runs the steps one launch each as written (the reference formulation).

Delta kernels and the wall treatment: see :mod:`lbib.ibm.delta` (nodes beyond a wall are dropped
and the weights renormalised). Units: lattice units (dx = dt = 1, eta = rho (tau - 1/2) / 3).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from bead_model.particles.group import ParticleGroup

from .box import MARGIN, default_extent
from .graph_priority import launch_function, prioritise, programmatic_chain, replay_pairs
from .ibm.delta import KERNEL_IDS, kernel_id
from .ibm.fused import OVERFLOW_MOTION, FusedStep
from .ibm.geometry import LatticeGeometry, copy_positions
from .ibm.inside import InteriorMarker
from .ibm.interpolate import advect_vertices, interpolate_velocity
from .ibm.spread import add_uniform_force, spread_forces
from .launch import STREAM_COLLIDE_KNOBS, LaunchConfig

_FORCE_MODES = ("surface", "interior")
_ADVECTION = ("euler", "ab2")


@dataclass
class IBMState:
    """Per-step data of the coupled system.

    Attributes:
        fluid: the :class:`lbib.fluid.FluidState` (populations, force field, rho/u buffers).
        positions: ``(N,)`` ``wp.vec3d`` vertex positions, unwrapped paper frame, lattice units.
        velocities: ``(N,)`` ``wp.vec3d`` interpolated vertex velocities U^{n-1} of the last step
            (lattice units); also the Adams-Bashforth history: an ``advection="ab2"`` step from this
            state uses them as U^{n-1}, so the state holds all the particle's solver history.
        step: number of coupled steps done (host int; time = step in lattice units).
        bbox: ``(6 P,)`` int32 integer bounding boxes of ``positions`` in node-index units, one per
            particle (P = 1, or the members of a group; fused step: per particle the ``ceil`` of the
            minima, then the ``floor`` of the maxima; see :mod:`lbib.ibm.fused`), written by the step
            that produced this state; None until a fused solver first uses the state.
    """

    fluid: Any
    positions: wp.array
    velocities: wp.array
    step: int = 0
    bbox: wp.array | None = None

    @property
    def time(self) -> float:
        """Lattice time (dt = 1)."""
        return float(self.step)


class IBMSolver:
    """Couples one particle of :mod:`bead_model.particles` to a :class:`lbib.fluid.FluidSolver`.

    Args:
        fluid: the fluid solver; its model must have a force field (``FluidModel`` built with the
            per-node Guo force; every state's ``force`` is ``(ncell,)`` vec3 of the fluid dtype).
        particle: a ``ParticleModel`` (ring or capsule) on the same device, or several as one
            :class:`bead_model.particles.ParticleGroup` (their vertices end to end: the forces of all
            are spread onto the one fluid and its velocity interpolated at all). A surface external
            force is a ``UniformForce`` term (name ``"external_force"``), F_g / N per vertex of each
            particle that has one; :attr:`total_external_force` is their sum.
        delta: ``"trilinear"`` (2-point), ``"roma"`` (3-point) or ``"peskin"`` (4-point).
        interior_force: total force F_g (3 floats, lattice units) applied to the fluid nodes enclosed
            by the membrane (capsules only), or None; for a group, F_g on the nodes enclosed by each
            member (P F_g in all, spread evenly over every enclosed node: the parity of the ray
            crossings marks the inside of each member, in its own box in the fused step, over all
            the members' triangles in the reference formulation, their surfaces being closed and
            disjoint). A particle that also has an ``external_force``
            term would get F_g twice: rejected.
        counter_force: subtract the total external force uniformly from the fluid,
            ``-F_total / n_cell`` per node, so that the total momentum of a fully periodic box stays
            bounded (Hasimoto's periodic array); with walls it stands for the hydrostatic
            pressure gradient of a closed container (no net flux driven by F_g). Default: True
            when ``walls == "none"`` and the total external force is non-zero, else False.
        advection: ``"euler"`` (X += U) or ``"ab2"`` (X += 3/2 U^n - 1/2 U^{n-1}).
        max_extent: largest extent (lattice units) the capsule may reach, sizing the interior
            marking box and the fused step's force box (default 3 R + 4). For a group, the extent
            any one member may reach: the fused step keeps one box per member, all of this size
            (default 3 R + 4 with the largest member radius R), each following its member; the
            reference formulation's interior marking keeps one box over the whole lattice.
        launch: the launch configuration of the coupled step (:class:`lbib.launch.LaunchConfig`:
            CUDA graphs, the fused and overlapped step, programmatic edges, the region launch's block
            and grid, the bounding boxes' reduction; see its docstring for what each trades); None: the
            fluid solver's (``fluid.launch``). Knobs left None are decided for the device
            (:meth:`LaunchConfig.resolved`); the knobs of the stream-collide launch
            (:data:`lbib.launch.STREAM_COLLIDE_KNOBS`) must equal the fluid solver's, whose step the
            reference formulation launches. The result is :attr:`launch`.

    Raises:
        ValueError: a parameter is out of range; the message names it and its value.
    """

    def __init__(self, fluid, particle, delta="peskin", interior_force=None, counter_force=None,
                 advection="euler", max_extent=None, launch=None):
        self.fluid = fluid
        self.particle = particle
        self.geometry = LatticeGeometry.from_fluid_model(fluid.model)
        self.device = wp.get_device(particle.device)
        if str(wp.get_device(fluid.model.device)) != str(self.device):
            raise ValueError(f"IBMSolver: particle device {self.device} differs from the fluid's "
                             f"{fluid.model.device}")
        self.kernel = kernel_id(delta)
        #: canonical kernel name ("trilinear" | "roma" | "peskin")
        self.delta = {v: k for k, v in KERNEL_IDS.items()}[self.kernel]
        if advection not in _ADVECTION:
            raise ValueError(f"IBMSolver: advection must be one of {_ADVECTION}, got {advection!r}")
        self.advection = advection
        self.launch = self._launch_config(launch)
        members = particle.members if isinstance(particle, ParticleGroup) else [particle]
        #: the particles of the immersed boundary: ``particle``, or the members of a group
        self.members = members
        ext = float(max_extent) if max_extent is not None else self._default_extent(particle)
        if not (np.isfinite(ext) and ext > 0):
            raise ValueError(f"IBMSolver: max_extent must be > 0, got {max_extent!r}")

        surface = None
        for m in members:  # F_g on each particle: the total is their sum
            if "external_force" in m.term_names:
                f = np.asarray(m.term("external_force").total_force, dtype=np.float64)
                surface = f if surface is None else surface + f
        self.surface_force = surface
        self.interior_force = None
        self.interior_total = None
        self.marker = None
        if interior_force is not None:
            f = np.asarray(interior_force, dtype=np.float64)
            if f.shape != (3,) or not np.all(np.isfinite(f)):
                raise ValueError(f"IBMSolver: interior_force must be 3 finite numbers, got {interior_force!r}")
            kinds = sorted({m.kind for m in members} - {"capsule"})
            if kinds:
                raise ValueError(f"IBMSolver: interior_force needs closed membranes (capsules), "
                                 f"got particle kind {kinds[0]!r}")
            if surface is not None:
                raise ValueError("IBMSolver: interior_force given and the particle has an "
                                 "'external_force' term: F_g would be applied twice")
            self.interior_force = f
            #: the force on all the enclosed nodes: F_g of each member (exact: times 1 for one)
            self.interior_total = f * len(members)
            # fused: the marker holds the particle boxes (room for the delta kernels' support), one
            # per member; the reference marks all the triangles in one box, over the lattice for a group
            g = self.geometry
            if self.launch.fused:
                self.marker = InteriorMarker(g, particle.triangles_np, ext + 2 * MARGIN, self.device,
                                             boxes=len(members))
            else:
                self.marker = InteriorMarker(g, particle.triangles_np, ext if len(members) == 1 else
                                             float(max(g.nx, g.ny, g.nz)), self.device)
        total = np.zeros(3)
        for f in (surface, self.interior_total):
            if f is not None:
                total = total + f
        self.total_external_force = total
        if counter_force is None:
            counter_force = self.geometry.walls == "none" and bool(np.any(total != 0))
        self.counter_force = bool(counter_force)
        self._counter = -total / self.geometry.ncell

        self._forces = particle.zeros_forces()
        self._pos_model = None
        if particle.vec_type is not wp.vec3d:
            self._pos_model = particle.zeros_forces()  # float32 copy of the positions
        self._ab2 = advection == "ab2"  # U^{n-1} is state_in.velocities (the state holds the history)
        self._graphs = {}
        self._plans = {}
        self._fused = FusedStep(self, ext) if self.launch.fused else None

    def _default_extent(self, particle) -> float:
        """The box extent when ``max_extent`` is not given: 3 R + 4 (room to stretch), R the
        particle's radius or, for a group (one box per member), the largest member's."""
        return default_extent(max(float(m.radius) for m in self.members))

    def _launch_config(self, launch) -> LaunchConfig:
        """``launch`` resolved for the device, or the fluid solver's; ValueError where a knob of the
        stream-collide launch differs from the fluid solver's."""
        own = self.fluid.launch
        if launch is None:
            return own
        if not isinstance(launch, LaunchConfig):
            raise ValueError(f"IBMSolver: launch must be a lbib.launch.LaunchConfig or None, got launch={launch!r}")
        launch = launch.resolved(self.device)
        for name in STREAM_COLLIDE_KNOBS:
            if getattr(launch, name) != getattr(own, name):
                raise ValueError(f"IBMSolver: launch.{name}={getattr(launch, name)!r} differs from the fluid solver's "
                                 f"launch.{name}={getattr(own, name)!r} (pass one LaunchConfig to both, or "
                                 f"launch=None)")
        return launch

    # ---- states ------------------------------------------------------------------------------
    def state_pair(self, positions) -> tuple[IBMState, IBMState]:
        """Two coupled states for ping-pong stepping, fluid at rest (``FluidSolver.state_pair``: the
        two fluid states share one force field), both with vertex positions ``positions``.

        Args:
            positions: numpy ``(N, 3)`` unwrapped paper-frame positions (lattice units).
        Initialise the fluid afterwards if needed (``solver.fluid.init_equilibrium(a.fluid, u=...)``).
        """
        fa, fb = self.fluid.state_pair()
        return self.new_state(fa, positions), self.new_state(fb, positions)

    def new_state(self, fluid_state, positions) -> IBMState:
        """A state from a fluid state and vertex positions (numpy ``(N, 3)``, paper frame)."""
        x = np.asarray(positions, dtype=np.float64)
        if x.shape != (self.particle.n_vertices, 3) or not np.all(np.isfinite(x)):
            raise ValueError(f"IBMSolver.new_state: positions must be finite with shape "
                             f"({self.particle.n_vertices}, 3), got shape {x.shape}")
        if fluid_state.force is None:
            raise ValueError("IBMSolver.new_state: the fluid state has no force field "
                             "(build the FluidModel with force_field=True)")
        return IBMState(fluid=fluid_state,
                        positions=wp.array(x, dtype=wp.vec3d, device=self.device),
                        velocities=wp.zeros(len(x), dtype=wp.vec3d, device=self.device))

    # ---- the coupled step, in order ------------------------------------------------------------
    def step(self, state_in: IBMState, state_out: IBMState, dt: float = 1.0) -> None:
        """Advance one lattice time step (see the module docstring for the order). ``dt`` must be 1."""
        if dt != 1.0:
            raise ValueError(f"IBMSolver.step: the lattice time step is 1, got dt={dt!r}")
        if self._fused is not None:
            self._fused.refresh(state_in)
        self._step_kernels(state_in, state_out, first=state_in.step == 0)
        state_out.step = state_in.step + 1

    @staticmethod
    def _key(s_in: IBMState, s_out: IBMState, *extra) -> tuple:
        # recorded launches and graphs are bound to device pointers
        return (s_in.positions.ptr, s_out.positions.ptr, s_in.velocities.ptr, s_out.velocities.ptr,
                s_in.fluid.f.ptr, s_out.fluid.f.ptr, s_in.fluid.force.ptr) + extra

    def _pre_fluid(self, s_in: IBMState) -> list:
        # recorded launches of step 2 (spread, interior force, counter force) for this state
        g, pos, force = self.geometry, s_in.positions, s_in.fluid.force
        plan = [spread_forces(g, self.kernel, pos, self._forces, force, record_cmd=True)]
        if self.marker is not None:
            plan += self.marker.mark(pos, record_cmd=True)
            plan.append(self.marker.add_interior_force(self.interior_total, force, record_cmd=True))
        if self.counter_force:
            plan.append(add_uniform_force(self._counter, force, record_cmd=True))
        return [p for p in plan if p is not None]

    def _post_fluid(self, s_in: IBMState, s_out: IBMState, first: bool) -> list:
        # recorded launches of steps 5-6 (interpolate, move)
        g, pos = self.geometry, s_in.positions
        plan = [interpolate_velocity(g, self.kernel, pos, s_out.fluid.u, s_out.velocities,
                                     record_cmd=True)]
        prev = s_in.velocities if (self._ab2 and not first) else None
        plan.append(advect_vertices(pos, s_out.velocities, s_out.positions, 1.0, vel_prev=prev,
                                    record_cmd=True))
        return [p for p in plan if p is not None]

    def _step_kernels(self, s_in: IBMState, s_out: IBMState, first: bool = False) -> None:
        # launches are recorded once per state pair and replayed (a wp.launch with generic
        # overload resolution costs ~100 us on a CPU, more than a small lattice step)
        if self._fused is not None:
            self._fused_step(s_in, s_out, first)
            return
        key = self._key(s_in, s_out, bool(first))
        entry = self._plans.get(key)
        # 1. vertex forces at X^n (membrane terms + surface F_g / N)
        pos = s_in.positions
        if self._pos_model is not None:
            copy_positions(pos, self._pos_model)
            self.particle.compute_forces(self._pos_model, self._forces)
        else:
            self.particle.compute_forces(pos, self._forces)
        # 2. force field of the fluid: zero, spread, [interior force], [counter force]
        s_in.fluid.force.zero_()
        if entry is None:
            if len(self._plans) >= 8:  # states were replaced: forget stale recordings
                self._plans.clear()
            entry = [self._pre_fluid(s_in), None, s_in, s_out]  # keeps the arrays alive
            self._plans[key] = entry
        for launch in entry[0]:
            launch.launch()
        # 3. fluid step with Guo forcing; 4. its half-force corrected velocity (written by the step)
        self.fluid.step(s_in.fluid, s_out.fluid, macroscopic=True)
        # 5. interpolate u^{n+1} at X^n; 6. move X^{n+1} = X^n + U (Euler) or AB2
        if entry[1] is None:
            entry[1] = self._post_fluid(s_in, s_out, first)
        for launch in entry[1]:
            launch.launch()

    def _fused_step(self, s_in: IBMState, s_out: IBMState, first: bool) -> None:
        # K1 prep, K2 finish + spread, K3 fluid, K4 interpolate + move (lbib.ibm.fused)
        key = self._key(s_in, s_out, bool(first) and self._ab2)
        entry = self._plans.get(key)
        if entry is None:
            if len(self._plans) >= 8:
                self._plans.clear()
            entry = [self._fused.plan(s_in, s_out, first), s_in, s_out]  # keeps the arrays alive
            self._plans[key] = entry
        self._fused.issue(entry[0], s_in)
        s_out.fluid.step = s_in.fluid.step + 1

    def _capture(self, cur: IBMState, nxt: IBMState, pairs: int):
        with wp.ScopedCapture(device=self.device) as cap:
            for _ in range(pairs):
                self._step_kernels(cur, nxt)
                self._step_kernels(nxt, cur)
        lc = self.launch
        if lc.coupled_pdl or lc.chain_pdl:  # edges into the kernels that wait for their predecessors themselves
            programmatic_chain(cap.graph, self.device, into=self._pdl_functions(), instantiate=not lc.overlap)
        if lc.overlap:  # the side stream's kernel nodes first (Warp's graphs ignore stream priorities)
            prioritise(cap.graph, self.device, max_grid=self._fused.bulk_blocks() - 1)
        return cap.graph

    def _recorded_launches(self) -> list:
        """Every recorded launch of this solver: the fluid's, and those of each plan (a fused plan
        holds one list of launches, a reference plan two)."""
        launches = [c for c in self.fluid._launches.values() if c is not None]
        for entry in self._plans.values():
            launches += [c for part in entry if isinstance(part, list) for c in part]
        return launches

    def _pdl_functions(self) -> set[int]:
        """CUfunction handles of the recorded launches built with :func:`grid_dependency_wait`
        (kernel keys ending in ``_pdl``: the fluid's lattice-wide launch, fused or not, with
        ``launch.coupled_pdl``; the particle's kernels and the region launch with ``launch.chain_pdl``)."""
        return {launch_function(c) for c in self._recorded_launches() if c.kernel.key.endswith("_pdl")}

    def run(self, state_a: IBMState, state_b: IBMState, n_steps: int) -> IBMState:
        """Advance ``n_steps`` steps, ping-ponging between two states; returns the state holding the
        result. On CUDA with ``launch.use_graph``, pairs of steps are replayed from CUDA graphs captured
        on first use (``launch.graph_pairs`` pairs per replay, one pair for the rest; no host synchronisation
        inside the loop; steps are counted on the host)."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"IBMSolver.run: n_steps must be an int >= 0, got {n_steps!r}")
        cur, nxt = state_a, state_b
        remaining = int(n_steps)
        if remaining > 0 and self._fused is not None:
            self._fused.refresh(cur)
        if remaining > 0 and self._ab2 and cur.step == 0:
            # AB2 starts with one Euler step (no previous velocity yet)
            self._step_kernels(cur, nxt, first=True)
            nxt.step = cur.step + 1
            cur, nxt = nxt, cur
            remaining -= 1
        pairs, odd = divmod(remaining, 2)
        step0 = cur.step
        if self.device.is_cuda and self.launch.use_graph and pairs > 0:
            def warm_up():  # outside the capture (module loading, recorded launches of the fluid)
                self._step_kernels(cur, nxt)
                self._step_kernels(nxt, cur)

            replay_pairs(self._graphs, self._key(cur, nxt) + self._key(nxt, cur), pairs, self.launch.graph_pairs, warm_up,
                         lambda k: self._capture(cur, nxt, k), keep=(cur, nxt))  # the states outlive the graphs
        else:
            for _ in range(pairs):
                self._step_kernels(cur, nxt)
                self._step_kernels(nxt, cur)
        cur.step = nxt.step = step0 + 2 * (remaining // 2)
        if odd:
            self._step_kernels(cur, nxt, first=cur.step == 0)
            nxt.step = cur.step + 1
            return nxt
        return cur

    # ---- host-side checks and output (cadence only) ---------------------------------------------
    def check(self, state: IBMState) -> None:
        """Raise RuntimeError on non-finite positions or an overflowed interior box (host read)."""
        x = state.positions.numpy()
        if not np.all(np.isfinite(x)):
            raise RuntimeError(f"IBMSolver: non-finite vertex positions at step {state.step}")
        if self._fused is not None and int(self._fused.overflow.numpy()[0]) == OVERFLOW_MOTION:
            raise RuntimeError(
                f"IBMSolver: a particle's bounding box moved more than one node in a step (overlap=True needs "
                f"|U| < 1 per step); last state at step {state.step}")
        if self.marker is not None:
            self.marker.check()
        elif self._fused is not None and int(self._fused.overflow.numpy()[0]) != 0:
            raise RuntimeError(
                f"IBMSolver: a particle's bounding box exceeded its force box {self._fused.box}; "
                "increase max_extent")

    def positions(self, state: IBMState) -> np.ndarray:
        """Vertex positions, numpy ``(N, 3)`` float64 (host read)."""
        return state.positions.numpy().astype(np.float64)

    def center(self, state: IBMState) -> np.ndarray:
        """Centre of mass of the vertices (mean position, unwrapped), numpy ``(3,)`` float64."""
        return self.positions(state).mean(axis=0)

    def snapshot(self, state: IBMState) -> dict:
        """Host copies for output, all float64 numpy, lattice units, paper frame:
        ``positions``, ``velocities`` (interpolated, last step), ``forces`` (vertex forces of the
        last step) ``(N, 3)``; ``rho`` ``(nx, ny, nz)``, ``u`` and ``force`` ``(nx, ny, nz, 3)`` (the
        fluid of the last step, half-force corrected); ``inside`` ``(nx, ny, nz)`` (interior force
        only); ``origin`` ``(3,)``."""
        g = self.geometry
        fl = state.fluid
        if fl.u is None or self._fused is not None:
            # the fused step writes u only near the particle: evaluate from the populations and
            # the force field of the last step (which the field holds)
            self.fluid.macroscopic(fl)
        out = {
            "positions": self.positions(state),
            "velocities": state.velocities.numpy().astype(np.float64),
            "forces": self._forces.numpy().astype(np.float64),
            "rho": fl.rho.numpy().astype(np.float64).reshape(g.nx, g.ny, g.nz),
            "u": fl.u.numpy().astype(np.float64).reshape(g.nx, g.ny, g.nz, 3),
            "force": fl.force.numpy().astype(np.float64).reshape(g.nx, g.ny, g.nz, 3),
            "origin": np.asarray(g.origin, dtype=np.float64),
        }
        if self.marker is not None:
            out["inside"] = self.marker.inside_mask().reshape(g.nx, g.ny, g.nz).astype(np.float64)
        return out
