"""The lattice Boltzmann side of a scene: :class:`lbib.fluid.FluidSolver`, and with a particle the
immersed-boundary :class:`lbib.coupled.IBMSolver`, built from the scene's effects only.

Lattice units throughout (dx = dt = 1). Mapping of the scene onto the solvers:

- ``flow:poiseuille`` + ``drive:body_force``: uniform force density g_y = 2 rho nu u0 / d^2 (exact
  steady profile u0 (1 - x^2/d^2) with halfway bounce-back walls at x = +-d);
- ``flow:shear`` + ``drive:walls``: walls at x = -d and x = +d moving at -gammadot d and +gammadot d;
- ``fluid_force_field``: the per-node Guo force field, only with a particle;
- ``external_force:surface``: the particle's UniformForce term; ``external_force:interior``: F_g on
  the enclosed fluid nodes (the particle is then built without the surface term);
- ``solver.init = "equilibrium"``: populations at equilibrium with the analytic profile.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..scene import Scene
from .particle import TERM_EFFECTS, build_particle, particle_observables, reference_volume, with_units

_DELTA = {"2pt": "trilinear", "3pt": "roma", "4pt": "peskin"}


class LBMSimulation:
    """An LBM run of one scene (fluid-only, or a capsule coupled by the IBM). Implements
    :class:`validation.sims.Simulation`; ``dt`` = 1 (lattice time)."""

    particle_name = "particle"
    has_fields = True
    dt = 1.0
    units = {"system": "lattice (dx = dt = 1, rho0 = reference density)", "length": "dx", "time": "dt",
             "velocity": "dx/dt", "force": "rho0 dx^4/dt^2"}

    def __init__(self, scene: Scene, device: str):
        from lbib.coupled import IBMSolver
        from lbib.fluid import FluidModel, FluidSolver
        from lbib.flows import poiseuille_body_force, poiseuille_profile, shear_profile, shear_wall_velocities

        self.scene = scene
        dom, flow, sol, p = scene.domain, scene.flow, scene.solver, scene.particle
        self.has_particle = p is not None
        nx, ny, nz = scene.lattice_shape()
        dtype = wp.float32 if sol.precision == "float32" else wp.float64
        nu = (sol.tau - 0.5) / 3.0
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
                                      magic=sol.magic if sol.collision == "trt" else None, walls=dom.walls,
                                      wall_velocity=walls_u, body_force=body, force_field=p is not None,
                                      dtype=dtype, device=device)
        self.fluid = FluidSolver(self.fluid_model)
        fa, fb = self.fluid.state_pair()
        u_init = None
        if sol.init == "equilibrium" and profile is not None:
            u_init = np.zeros((nx, 3))
            u_init[:, 1] = profile
        self.fluid.init_equilibrium(fa, rho=sol.rho0, u=u_init)
        self.particle = None
        self.ibm = None
        self._step = 0
        if p is None:
            self.fa, self.fb = fa, fb
            return
        ef = scene.external_force
        interior = (0.0, ef.F_g, 0.0) if ef is not None and ef.apply == "interior" else None
        self.particle = build_particle(scene, device)
        self._v0 = reference_volume(self.particle)
        self.ibm = IBMSolver(self.fluid, self.particle, delta=_DELTA[sol.delta], interior_force=interior)
        x0 = self.particle.reference_positions + np.asarray(p.center, dtype=np.float64)
        self.a = self.ibm.new_state(fa, x0)
        self.b = self.ibm.new_state(fb, x0)

    # --- what the runner uses ---------------------------------------------------------------------
    @property
    def step(self) -> int:
        return self._step

    @property
    def time(self) -> float:
        return float(self._step)

    def advance(self, n: int) -> None:
        """``n`` lattice steps; no host reads (a CUDA graph on the GPU for the coupled step)."""
        if self.ibm is None:
            for _ in range(n):
                self.fluid.step(self.fa, self.fb)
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
        if self.particle is None:
            return np.zeros((0, 3), dtype=np.int32)
        return self.particle.triangles_np

    def box(self):
        m = self.fluid_model
        walls = self.scene.domain.walls
        edges = [m.nx if walls == "none" else 2 * self.scene.domain.d, m.ny, m.nz]
        return edges, ["periodic" if walls == "none" else "none", "periodic", "periodic"]

    def observables(self) -> dict:
        out = {"mass": (self.fluid.total_mass(self._fluid_state()), "rho0 dx^3")}
        if self.ibm is None:
            return out
        out.update(with_units(particle_observables(self.positions(), self.particle, self._v0), self.units))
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
        f = self.fluid.fields(self._fluid_state())
        arrays = {k: f[k] for k in ("rho", "u", "force") if k in f}
        return {"arrays": arrays, "origin": f["origin"], "spacing": f["spacing"],
                "units": {"rho": "rho0", "u": "dx/dt", "force": "rho0 dx/dt^2"}}

    def check(self) -> tuple[bool, str]:
        total = wp.utils.array_sum(self._fluid_state().f.flatten())
        if not np.isfinite(float(total.numpy()[0] if hasattr(total, "numpy") else total)):
            return False, "non-finite lattice populations"
        x = self.positions()
        if not np.all(np.isfinite(x)):
            return False, "non-finite membrane vertex positions"
        if self.ibm is not None:
            try:  # the IBM's own checks: the interior-marking / force box has not overflowed
                self.ibm.check(self.a)
            except RuntimeError as exc:
                return False, str(exc)
        return True, ""

    def mark_good(self) -> None:
        """Keep a device copy of the current state (populations, positions) as the last good one."""
        st = self._fluid_state()
        if not hasattr(self, "_good_f"):
            self._good_f = wp.empty_like(st.f)
            self._good_x = None if self.ibm is None else wp.empty_like(self.a.positions)
        wp.copy(self._good_f, st.f)
        if self._good_x is not None:
            wp.copy(self._good_x, self.a.positions)
        self._good_step = self._step

    def save_last_good(self, path):
        """Write the last good state (``.npz``: step, populations f - w (19, ncell), positions)."""
        data = {"step": np.int64(self._good_step), "populations_minus_weights": self._good_f.numpy()}
        if self._good_x is not None:
            data["positions"] = self._good_x.numpy()
        np.savez(path, **data)
        return path

    def built_effects(self) -> list[str]:
        """Effects read back off the constructed objects (see :func:`validation.assemble.built_effects`)."""
        m, sc = self.fluid_model, self.scene
        eff = ["solver:lbm", f"fluid:{m.collision}"]
        if m.walls != "none":
            eff.append(f"walls:{m.walls}")
        if m.body_force[1] != 0.0:
            eff += ["flow:poiseuille", "drive:body_force"]
        elif any(v != 0.0 for v in m.wall_velocity):
            eff += ["flow:shear", "drive:walls"]
        if self.ibm is None:
            return eff
        eff.append(f"particle:{self.particle.kind}")
        eff += [TERM_EFFECTS[n] for n in self.particle.term_names]
        if self.ibm.interior_force is not None:
            eff.append("external_force:interior")
        eff.append(f"ibm:{ {v: k for k, v in _DELTA.items()}[self.ibm.delta] }")
        if m.force_field:
            eff.append("fluid_force_field")
        return eff
