"""Assemble a solver from a validated scene's **effects**, and nothing else.

Each effect string of :meth:`validation.scene.Scene.effects` maps to one constructed part (a force
term, the walls of a mobility, an imposed flow, a fluid drive, the IBM, ...). A part whose effect is
absent is never constructed, so none of its kernels can be launched. :func:`built_effects` reads
the effects back off the constructed objects, and the tests check that it equals the scene's list.

The returned simulation object is what :func:`validation.runner.run_scene` drives: ``advance(n)``
(no host reads), ``positions()``, ``observables()``, ``fields()``, ``check()``, ``mark_good()``,
``save_last_good(path)``.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .scene import Scene, SceneError


#: particle force-term name -> effect string
TERM_EFFECTS = {
    "ring_spring": "springs",
    "ring_bending": "bending:ring",
    "neo_hookean": "membrane:neo_hookean",
    "dihedral_bending": "bending:dihedral",
    "volume": "volume",
    "area": "area",
    "external_force": "external_force:surface",
}


def build_particle(scene: Scene, device: str, dtype=wp.float64, with_external_force: bool = True):
    """The :class:`bead_model.particles.ParticleModel` of ``scene.particle`` with exactly the declared
    terms. The surface external force F_g e_y (total) is a term when declared with
    ``apply = "surface"`` (and ``with_external_force``); the interior variant is the fluid's."""
    from bead_model.particles import build_capsule, build_ring

    p, ef = scene.particle, scene.external_force
    fext = None
    if with_external_force and ef is not None and ef.apply == "surface":
        fext = (0.0, float(ef.F_g), 0.0)
    if p.kind == "ring":
        return build_ring(n_beads=p.n_beads, bond_length=p.bond_length, spring_k=p.spring_k,
                          bending=p.bending, external_force=fext, dtype=dtype, device=device)
    return build_capsule(n_vertices=p.n_vertices, edge_length=p.edge_length, shear_modulus=p.shear_modulus,
                         bending=p.bending, volume_modulus=p.volume_modulus, area_modulus=p.area_modulus,
                         external_force=fext, dtype=dtype, device=device)


class BeadSimulation:
    """A bead-model run of one scene: :class:`bead_model.solver.BeadSolver` + two states."""

    particle_name = "particle"
    has_particle = True
    has_fields = False
    units = {"system": "bead model (paper units: eta, d as given)", "length": "bead length unit",
             "time": "bead time unit", "velocity": "bead length unit / bead time unit",
             "force": "bead force unit"}

    def __init__(self, scene: Scene, device: str):
        from bead_model.flows import PoiseuilleFlow, ShearFlow
        from bead_model.mobility import Blake, Oseen, channel_walls, lower_wall
        from bead_model.solver import BeadSolver

        self.scene = scene
        dom, sol, flow = scene.domain, scene.solver, scene.flow
        self.particle = build_particle(scene, device)
        a = scene.particle.bead_radius
        mob = scene.resolved_mobility()
        if mob == "oseen":
            mobility = Oseen(a=a, eta=sol.eta)
        else:
            walls = channel_walls(dom.d) if dom.walls == "two" else [lower_wall(dom.d)]
            mobility = Blake(a=a, eta=sol.eta, walls=walls)
        imposed = None
        if flow.kind == "poiseuille":
            imposed = PoiseuilleFlow(u0=flow.u0, d=dom.d)
        elif flow.kind == "shear":
            imposed = ShearFlow(gammadot=flow.gammadot)
        self.solver = BeadSolver(self.particle, mobility, imposed, integrator=sol.integrator, device=device)
        self.dt = sol.dt
        check_positive_mobility(scene, mobility, self.particle)
        self.a = self.solver.new_state(offset=scene.particle.center)
        self.b = self.solver.new_state(offset=scene.particle.center)

    # --- what the runner uses ---------------------------------------------------------------------
    @property
    def step(self) -> int:
        return self.a.step

    @property
    def time(self) -> float:
        return self.a.time

    def advance(self, n: int) -> None:
        """``n`` steps of ``solver.dt``; no host reads (pairs of steps replayed from a CUDA graph on
        the GPU)."""
        cur = self.solver.advance(self.a, self.b, n, self.dt)
        if cur is self.b:
            self.a, self.b = self.b, self.a

    def positions(self) -> np.ndarray:
        """(N, 3) float64 bead positions, paper frame."""
        return self.a.positions_numpy()

    def connectivity(self) -> np.ndarray:
        p = self.particle
        return p.triangles_np if p.triangles_np is not None else p.bonds_np

    def box(self):
        return [np.nan] * 3, ["none"] * 3

    def observables(self) -> dict:
        obs = self.solver.observables(self.a)
        return {"center_of_mass": (obs["center_of_mass"], self.units["length"]),
                "taylor_deformation": (obs["taylor_deformation"], ""),
                "inclination_angle": (obs["inclination_angle"], "rad")}

    def point_data(self) -> dict:
        self.particle.compute_forces(self.a.positions, self.solver.forces)
        return {"force": self.solver.forces.numpy()}

    def fields(self):
        return None

    def check(self) -> tuple[bool, str]:
        x = self.positions()
        if not np.all(np.isfinite(x)):
            return False, f"non-finite bead positions ({int((~np.isfinite(x)).any(axis=1).sum())} beads)"
        try:
            self.solver.mobility.check_positions(x)
        except ValueError as exc:
            return False, str(exc)
        return True, ""

    def mark_good(self) -> None:
        """Remember the current state as the last good one (host copy: N x 3 floats)."""
        self._good = {"step": np.int64(self.step), "time": np.float64(self.time), "positions": self.positions()}

    def save_last_good(self, path):
        """Write the last good state to ``path`` (``.npz``: step, time, positions). Returns the path."""
        np.savez(path, **self._good)
        return path


def smallest_mobility_eigenvalue(mobility, positions: np.ndarray, iterations: int = 80) -> float:
    """Smallest eigenvalue of the 3N x 3N mobility matrix at ``positions`` (N, 3) float64
    [1/(viscosity length)], by Lanczos iteration (full re-orthogonalisation) on the matrix-free
    Warp product ``mobility.velocities``: ``iterations`` products of O(N^2), no dense matrix.

    The extreme Ritz value converges from above, so a negative result proves the matrix indefinite.
    Overdamped bead dynamics is dissipative, dE/dt = -F.M.F <= 0, only when it is positive.
    """
    x = np.asarray(positions, dtype=np.float64)
    n = 3 * len(x)
    k = min(int(iterations), n)
    dev = "cpu"
    xw = wp.array(x, dtype=wp.vec3d, device=dev)
    fw = wp.zeros(len(x), dtype=wp.vec3d, device=dev)
    vw = wp.zeros(len(x), dtype=wp.vec3d, device=dev)

    def matvec(v):
        fw.assign(v.reshape(-1, 3))
        mobility.velocities(xw, fw, vw)
        return vw.numpy().reshape(-1)

    rng = np.random.default_rng(12345)
    basis = np.zeros((k, n))
    alpha, beta = np.zeros(k), np.zeros(k)
    q = rng.standard_normal(n)
    q /= np.linalg.norm(q)
    lam_old = np.inf
    for j in range(k):
        basis[j] = q
        w = matvec(q)
        alpha[j] = q @ w
        for _ in range(2):  # full re-orthogonalisation, twice ("twice is enough")
            w = w - basis[: j + 1].T @ (basis[: j + 1] @ w)
        beta[j] = np.linalg.norm(w)
        t = np.diag(alpha[: j + 1]) + np.diag(beta[:j], 1) + np.diag(beta[:j], -1)
        lam = float(np.linalg.eigvalsh(t)[0])
        # converged Ritz value, or an invariant subspace: stop before round-off pollutes the basis
        if abs(lam - lam_old) <= 1e-10 * abs(alpha[0]) or beta[j] <= 1e-10 * abs(alpha[0]):
            break
        lam_old = lam
        q = w / beta[j]
    return lam


def check_positive_mobility(scene: Scene, mobility, particle) -> None:
    """Refuse (SceneError on ``particle.bead_radius``) a bead model whose mobility matrix at the
    initial shape is not positive definite: beads too large for their spacing make the Oseen
    tensor indefinite, and the inflation mode then grows without bound (seen with the paper's
    capsule, N = 642, b = 1, a = 0.4: smallest eigenvalue -0.034)."""
    p = scene.particle
    x = particle.reference_positions + np.asarray(p.center, dtype=np.float64)
    lam = smallest_mobility_eigenvalue(mobility, x)
    if lam <= 0.0:
        raise SceneError([("particle.bead_radius", p.bead_radius,
                           f"the {scene.resolved_mobility()} mobility of the initial shape is not positive "
                           f"definite (smallest eigenvalue {lam:.3g}): beads too large for their spacing; "
                           f"the run would blow up. Use a smaller bead_radius")], scene.meta.name)


def built_effects(sim) -> list[str]:
    """The effects read back off a constructed simulation (for the "only declared effects" test)."""
    eff = [f"solver:{sim.scene.solver.kind}"]
    if isinstance(sim, BeadSimulation):
        walls = sim.solver.mobility.walls
        if walls:
            eff.append("walls:two" if len(walls) == 2 else "walls:one")
        if sim.solver.flow is not None:
            eff.append(f"flow:{sim.solver.flow.name}")
        eff.append(f"particle:{sim.particle.kind}")
        eff += [TERM_EFFECTS[n] for n in sim.particle.term_names]
        eff.append("mobility:blake" if walls else "mobility:oseen")
        return eff
    return sim.built_effects()


def assemble(scene: Scene, device: str):
    """The simulation object for ``scene`` on ``device`` ("cpu" or "cuda:0")."""
    if scene.solver.kind == "bead":
        return BeadSimulation(scene, device)
    from .lbm_simulation import LBMSimulation

    return LBMSimulation(scene, device)
