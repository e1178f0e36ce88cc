"""The lattice Boltzmann side of a scene: :class:`lbib.fluid.FluidSolver`, and with a particle the
immersed-boundary :class:`lbib.coupled.IBMSolver`, built from the scene's effects only.

Lattice units throughout (dx = dt = 1). Mapping of the scene onto the solvers:

- ``flow:poiseuille`` + ``drive:body_force``: uniform force density g_y = 2 rho nu u0 / d^2 (exact
  steady profile u0 (1 - x^2/d^2) with halfway bounce-back walls at x = +-d);
- ``flow:shear`` + ``drive:walls``: walls at x = -d and x = +d moving at -gammadot d and +gammadot d;
- ``fluid_force_field``: the per-node Guo force field, only with a particle;
- ``external_force:surface``: the particle's UniformForce term; ``external_force:interior``: F_g on
  the enclosed fluid nodes (the particle is then built without the surface term);
- ``solver.init = "equilibrium"``: populations at equilibrium with the analytic profile;
- ``solver.precision``: the fluid's dtype and population storage (:func:`lbib.fluid.precision_options`;
  "float16" stores the populations in float16 and computes in float32);
- ``[[particles]]``: one :class:`bead_model.particles.ParticleGroup` (as the bead adapter builds
  it: :func:`validation.running.sims.particle.stepped_particle`) as the immersed boundary of one
  IBMSolver, one IBM box per particle (the solver's default size, 3 R + 4 for the largest radius
  R); each particle a part of its own (observables, watchdog, outputs), F_g on each.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from bead_model.particles.watchdog import PARTICLE_COLUMNS, ParticleWatchModel
from lbib.collision import get_collision
from lbib.coupled import IBMSolver
from lbib.flows import poiseuille_body_force, poiseuille_profile, shear_profile, shear_wall_velocities
from lbib.fluid import PRECISIONS, FluidModel, FluidSolver, kinematic_viscosity, max_nodes, precision_options
from lbib.watchdog import FLUID_COLUMNS, eval_lbm_watch

from ..effects import effect
from ..scene import Scene, SceneError
from .frame import FrameView, HostCopies
from .particle import (build_particles, initial_positions, particle_effects, particle_parts, parts_observables,
                       reference_volume, stepped_particle)
from .state import StateMixin
from .watchdog import WatchBuffer, WatchdogLimits, format_failures, particle_failures

_DELTA = {"2pt": "trilinear", "3pt": "roma", "4pt": "peskin"}


def preflight(scene: Scene) -> None:
    """What an LBM run checks before its first step that the scene's validation does not: the
    lattice fits Warp's int32 array strides (:func:`lbib.fluid.max_nodes`); SceneError on
    ``domain`` otherwise."""
    nx, ny, nz = scene.lattice_shape()
    dtype = PRECISIONS[scene.solver.precision][0]
    limit = max_nodes(dtype)
    if nx * ny * nz > limit:
        raise SceneError([("domain", [nx, ny, nz],
                           f"nx*ny*nz = {nx * ny * nz:,} lattice nodes: a node field of 3 x {dtype.__name__} "
                           f"would exceed Warp's int32 array strides (at most {limit:,} nodes with "
                           f"solver.precision = {scene.solver.precision!r}); use fewer nodes (domain.d or "
                           f"domain.length_x, length_y, length_z)")], scene.meta.name)


class LBMSimulation(StateMixin):
    """An LBM run of one scene (fluid-only, or capsules coupled by the IBM). Implements
    :class:`validation.running.sims.Simulation`; ``dt`` = 1 (lattice time). The whole state: the
    populations, the force field, the vertex positions and interpolated velocities (the AB2
    history), the fused IBM's bounding box and box buffers (:meth:`state_arrays`).

    ``models``: one :class:`bead_model.particles.ParticleModel` per particle; ``particle``: the
    immersed boundary (the one model, or their group); ``parts``: the
    :class:`validation.running.sims.particle.ParticlePart` of each."""

    particle_name = "particle"
    has_fields = True
    dt = 1.0
    units = {"system": "lattice (dx = dt = 1, rho0 = reference density)", "length": "dx", "time": "dt",
             "velocity": "dx/dt", "force": "rho0 dx^4/dt^2"}

    def __init__(self, scene: Scene, device: str):
        self.scene = scene
        self.device = device
        self.limits = WatchdogLimits()
        self.last_watch: dict = {}
        dom, flow, sol = scene.domain, scene.flow, scene.solver
        self.has_particle = bool(scene.particle_entries())
        nx, ny, nz = scene.lattice_shape()
        nu = kinematic_viscosity(sol.tau)
        body = (0.0, 0.0, 0.0)
        walls_u = (0.0, 0.0)
        profile = None
        x = -nx / 2.0 + 0.5 + np.arange(nx)
        if flow.kind == "poiseuille":
            body = (0.0, poiseuille_body_force(flow.u0, dom.d, nu, rho=sol.rho0), 0.0)
            profile = poiseuille_profile(x, flow.u0, dom.d)
        elif flow.kind == "shear":
            walls_u = shear_wall_velocities(flow.gammadot, dom.d)
            profile = shear_profile(x, flow.gammadot)
        self.fluid_model = FluidModel(nx, ny, nz, tau=sol.tau, collision=sol.collision,
                                      magic=sol.magic if get_collision(sol.collision).uses_magic else None,
                                      walls=dom.walls,
                                      wall_velocity=walls_u, body_force=body, force_field=self.has_particle,
                                      device=device, **precision_options(sol.precision))
        self.fluid = FluidSolver(self.fluid_model)
        fa, fb = self.fluid.state_pair()
        u_init = None
        if sol.init == "equilibrium" and profile is not None:
            u_init = np.zeros((nx, 3))
            u_init[:, 1] = profile
        self.fluid.init_equilibrium(fa, rho=sol.rho0, u=u_init)
        self.particle = None
        self.models, self.parts = [], []
        self.ibm = None
        self._step = 0
        if not self.has_particle:
            self.fa, self.fb = fa, fb
            self._watch = WatchBuffer(device, [("fluid", FLUID_COLUMNS)])
            return
        ef = scene.external_force
        interior = (0.0, ef.F_g, 0.0) if ef is not None and ef.apply == "interior" else None
        self.models = build_particles(scene, device)
        self.parts = particle_parts(self.models)
        self.particle = stepped_particle(scene, self.models)
        self._v0 = [reference_volume(m) for m in self.models]
        self.ibm = IBMSolver(self.fluid, self.particle, delta=_DELTA[sol.delta], interior_force=interior)
        x0 = initial_positions(scene, self.particle)
        self.a = self.ibm.new_state(fa, x0)
        self.b = self.ibm.new_state(fb, x0)
        self._pwatches = [ParticleWatchModel(m) for m in self.models]
        self._watch = WatchBuffer(device, [("fluid", FLUID_COLUMNS)] + [(part.name, PARTICLE_COLUMNS)
                                                                         for part in self.parts])

    # --- what the runner uses ---------------------------------------------------------------------
    @property
    def step(self) -> int:
        return self._step

    @property
    def time(self) -> float:
        return float(self._step)

    def advance(self, n: int) -> None:
        """``n`` lattice steps; no host reads (CUDA graphs on the GPU)."""
        if self.ibm is None:
            cur = self.fluid.run(self.fa, self.fb, n)
            if cur is self.fb:
                self.fa, self.fb = self.fb, self.fa
        else:
            cur = self.ibm.run(self.a, self.b, n)
            if cur is self.b:
                self.a, self.b = self.b, self.a
        self._step += n

    def _fluid_state(self):
        return self.fa if self.ibm is None else self.a.fluid

    def positions(self) -> np.ndarray:
        if self.ibm is None:
            return np.zeros((0, 3))
        return self.ibm.positions(self.a)

    def connectivity(self) -> np.ndarray:
        """The one membrane's triangles; a scene of several has them per part (:meth:`particle_parts`)."""
        if self.particle is None:
            return np.zeros((0, 3), dtype=np.int32)
        if len(self.parts) > 1:
            raise ValueError("a scene of several particles has cells per particle: particle_parts()")
        return self.parts[0].cells

    def particle_parts(self) -> list:
        """The :class:`validation.running.sims.particle.ParticlePart` of each membrane (none without one)."""
        return self.parts

    def box(self):
        m = self.fluid_model
        walls = self.scene.domain.walls
        edges = [m.nx if walls == "none" else 2 * self.scene.domain.d, m.ny, m.nz]
        return edges, ["periodic" if walls == "none" else "none", "periodic", "periodic"]

    def box_lower(self) -> np.ndarray:
        """(3,) lower corner of the box [dx]: node (0, 0, 0) minus half a spacing (x = -nx/2 or
        -d, y = z = 0), the faces of the ``.vti`` cells; with :meth:`box`'s edges the periodic box
        the VTK writers wrap the membrane into (:func:`validation.running.io.vtk.wrap_into_box`)."""
        return np.asarray(self.fluid_model.origin, dtype=np.float64) - 0.5

    def observables(self) -> dict:
        return self._observables(self.fluid.total_mass(self._fluid_state()), self.positions)

    def _observables(self, mass: float, positions) -> dict:
        # positions: a callable giving the (N, 3) host positions (not called without a particle)
        out = {"mass": (mass, "rho0 dx^3")}
        if self.ibm is None:
            return out
        out.update(parts_observables(positions(), self.particle, self.models, self.parts, self._v0, self.units))
        return out

    def point_data(self) -> dict:
        """Per-vertex ``velocity`` (fluid velocity interpolated in the last step) and ``force`` (the
        particle's terms at the current positions: membrane + surface external force), (N, 3)
        float64 — the same names as the bead model's."""
        forces = self.particle.zeros_forces()
        self.particle.compute_forces(self.a.positions, forces)
        return {"velocity": self.a.velocities.numpy().astype(np.float64),
                "force": forces.numpy().astype(np.float64)}

    def fields(self):
        state = self._fluid_state()
        other = self.fb if self.ibm is None else self.b.fluid
        if state.rho is None and other.rho is not None:  # one set of rho, u buffers: refilled by every call
            state.rho, state.u = other.rho, other.u
        f = self.fluid.fields(state)
        arrays = {k: f[k] for k in ("rho", "u", "force") if k in f}
        return {"arrays": arrays, "origin": f["origin"], "spacing": f["spacing"],
                "units": {"rho": "rho0", "u": "dx/dt", "force": "rho0 dx/dt^2"}}

    def check(self) -> tuple[bool, str]:
        """The watchdog (:mod:`validation.running.sims.watchdog`): one reduction over the lattice
        (finiteness, max |u|, the IBM box), one over each membrane (finiteness, triangles, volume;
        of several, each named by its part), one small copy. Returns (ok, cause); the reduced values
        are kept in ``last_watch`` (``fluid`` and each part's columns by its name)."""
        self._reduce_watch()
        return self._judge(self._watch.read())

    def _reduce_watch(self) -> None:
        # the check's device reductions of the live state into the watch buffer (no host read)
        w = self._watch
        w.reset()
        if self.ibm is None:
            eval_lbm_watch(self.fluid_model, self._fluid_state(), w.values, w.col("fluid"))
        else:
            one = len(self.parts) == 1
            eval_lbm_watch(self.fluid_model, self._fluid_state(), w.values, w.col("fluid"), self.ibm, self.a,
                           parts=[(pw, None if one else part.vertices, w.col(part.name))
                                  for pw, part in zip(self._pwatches, self.parts)])

    def capture_frame(self) -> FrameView:
        """The frame of this step (:mod:`validation.running.sims.frame`): the watchdog's reductions
        into the watch buffer (no live check reads it before the frame's), the vertex positions and the whole state (the candidate last
        good state, :meth:`stage_good`) copied on the device, the small host copies queued behind an
        event; no host read. Steps taken after it leave the returned view's step as it was: its
        positions, observables (the mass from the watch's own lattice sum, the sum
        :meth:`lbib.fluid.FluidSolver.total_mass` takes) and check are those of this step, and its
        ``mark_good`` makes this step's state the last good one."""
        if getattr(self, "_frame", None) is None:
            self._frame_pos = wp.empty_like(self.a.positions) if self.ibm is not None else None
            self._frame = HostCopies([self._watch.values]
                                     + ([self._frame_pos] if self._frame_pos is not None else []))
        self._reduce_watch()
        if self._frame_pos is not None:
            wp.copy(self._frame_pos, self.a.positions)
        self.stage_good()
        self._frame.queue()
        return FrameView(self, self.step, self.time, _LBMFrameReader(self, self.step, self.time))

    def _judge(self, v: dict) -> tuple[bool, str]:
        # the verdict on reduced watch values v ({part: {column: value}}), kept in last_watch
        self.last_watch = v
        fl, fails = v["fluid"], []
        if fl["nonfinite_cells"] > 0:
            fails.append(("populations_finite", f"non-finite lattice populations ({int(fl['nonfinite_cells'])} cells)"))
        else:
            speed = float(np.sqrt(fl["speed2_max"]))
            if speed > self.limits.max_speed:
                fails.append(("lattice_speed", f"max |u| = {speed:.4g} above the limit {self.limits.max_speed:.4g}"))
        if self.ibm is not None:
            fused = self.ibm._fused
            size = fused.box if fused is not None else self.ibm.marker.box if self.ibm.marker is not None else None
            if fl["box_overflow"] > 0:
                fails.append(("ibm_box", f"a particle's bounding box exceeded its force box {size}; "
                                         "increase max_extent"))
            elif fl["box_excess"] > 0:
                fails.append(("ibm_box", f"a particle's bounding box exceeds its force box {size} by "
                                         f"{int(fl['box_excess'])} nodes"))
            for pw, part in zip(self._pwatches, self.parts):
                own = particle_failures(v[part.name], "membrane vertex", "vertices", pw.volume0, self.limits)
                fails += own if len(self.parts) == 1 else [(c, f"{part.name}: {msg}") for c, msg in own]
        return (not fails), format_failures(fails)

    # --- the whole state (validation.running.sims.state) ---------------------------------------------------
    def state_arrays(self) -> dict:
        """The current state's device arrays by checkpoint name (:mod:`validation.running.checkpoint`)."""
        if self.ibm is None:
            return {"fluid/f": self.fa.f}
        a = self.a
        out = {"fluid/f": a.fluid.f, "fluid/force": a.fluid.force, "ibm/positions": a.positions,
               "ibm/velocities": a.velocities}
        fused = self.ibm._fused
        if fused is not None:
            out["ibm/bbox"] = fused.bbox(a)
            out.update({f"ibm/fused/{k}": arr for k, arr in fused.scratch_arrays().items()})
        elif self.ibm.marker is not None:
            out["ibm/marker/overflow"] = self.ibm.marker.overflow
        return out

    def _set_counters(self, step: int, time: float) -> None:
        self._step = step
        states = [self.fa, self.fb] if self.ibm is None else [self.a, self.b, self.a.fluid, self.b.fluid]
        for s in states:
            s.step = step

    def built_effects(self) -> list[str]:
        """Effects read back off the constructed objects (see :func:`validation.running.sims.built_effects`),
        named by the effects table (:mod:`validation.running.effects`)."""
        m = self.fluid_model
        eff = [effect("solver", "lbm"), effect("fluid", m.collision)]
        if m.walls != "none":
            eff.append(effect("walls", m.walls))
        if m.body_force[1] != 0.0:
            eff += [effect("flow", "poiseuille"), effect("drive", "body_force")]
        elif any(v != 0.0 for v in m.wall_velocity):
            eff += [effect("flow", "shear"), effect("drive", "walls")]
        if self.ibm is None:
            return eff
        eff += particle_effects(self.particle)
        if self.ibm.interior_force is not None:
            eff.append(effect("external_force", "interior"))
        eff.append(effect("ibm", {v: k for k, v in _DELTA.items()}[self.ibm.delta]))
        if m.force_field:
            eff.append(effect("fluid_force_field"))
        return eff


class _LBMFrameReader:
    """What a :class:`validation.running.sims.frame.FrameView` of an LBM run reads: the host copies
    of :meth:`LBMSimulation.capture_frame` (watch values, then positions), reduced and judged by the
    simulation's own code, read once per frame however many operations ask."""

    def __init__(self, sim: LBMSimulation, step: int, time: float):
        self.sim, self.step, self.time = sim, step, time
        self._watch = self._pos = None

    def watch(self) -> dict:
        if self._watch is None:
            self._watch = self.sim._watch.read_members(self.sim._frame.get(0))[0]
        return self._watch

    def positions(self) -> np.ndarray:
        if self.sim.ibm is None:
            return np.zeros((0, 3))
        if self._pos is None:
            self._pos = self.sim._frame.get(1).astype(np.float64)
        return self._pos

    def observables(self) -> dict:
        mass = float(self.sim.fluid_model.ncell + self.watch()["fluid"]["density_shift_sum"])
        return self.sim._observables(mass, self.positions)

    def check(self) -> tuple[bool, str]:
        return self.sim._judge(self.watch())

    def mark_good(self) -> None:
        self.sim.promote_good(self.step, self.time)
