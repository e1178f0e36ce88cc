"""The units that the tables state: of a scene key and of a run's measured fields, written in the
scene's own units L (length), T (time) and F (force), which are what every number of a scene and of
its run is in:

- LBM scenes: lattice units, L = dx, T = dt, F = rho0 dx^4 / dt^2 (rho0 the reference density);
- bead-model scenes: the scene's own units (the paper's: eta = 1, d = 60, ...);
- "s": seconds of wall time; "B": bytes; "rad": radians; "1": dimensionless, a count, a flag or
  text; "unknown": a field whose measure declares no unit.

A campaign table whose rows mix LBM and bead runs has each row in its own scene's units (the
comparison campaign runs both in the same units: same eta, dt = 1).
"""
from __future__ import annotations

#: a dimensionless quantity, a count, a flag or a text entry
DIMENSIONLESS = "1"
#: a column whose unit nobody declared
UNKNOWN = "unknown"
#: one line that says what the unit names mean (stored beside the tables)
UNIT_SYSTEM = ("scene units: L length, T time, F force (LBM: lattice units, L = dx, T = dt, F = rho0 dx^4/dt^2; "
               "bead model: the scene's own units); s seconds of wall time, B bytes, rad radians, "
               "1 dimensionless, a count or text; unknown: not declared")

#: dotted scene key (list indices dropped) -> unit (docs/user_guide.md lists the same); keys whose
#: value is text or a choice are "1"
SCENE_KEY_UNITS: dict[str, str] = {
    "device": "1",
    "meta.name": "1", "meta.description": "1",
    "domain.walls": "1", "domain.d": "L", "domain.length_x": "L", "domain.length_y": "L", "domain.length_z": "L",
    "domain.periodic": "1",
    "flow.kind": "1", "flow.u0": "L/T", "flow.gammadot": "1/T", "flow.drive": "1",
    "particle.kind": "1", "particle.n_vertices": "1", "particle.edge_length": "L",
    "particle.shear_modulus": "F/L", "particle.bending": "F L", "particle.volume_modulus": "F/L^2",
    "particle.area_modulus": "F/L", "particle.bead_radius": "L", "particle.center": "L",
    "particle.n_beads": "1", "particle.bond_length": "L", "particle.spring_k": "F/L",
    "particle.shape": "1", "particle.mesh": "1", "particle.equivalent_radius": "L", "particle.volume": "L^3",
    "particle.rotation_axis": "1", "particle.rotation_angle": "deg", "particle.membrane_law": "1",
    "particle.skalak_C": "1",
    "external_force.F_g": "F", "external_force.apply": "1",
    "solver.kind": "1", "solver.mobility": "1", "solver.eta": "F T/L^2", "solver.integrator": "1",
    "solver.dt": "T", "solver.stability_check": "1", "solver.pair_precision": "1",
    "solver.tau": "T", "solver.collision": "1",
    "solver.magic": "1", "solver.delta": "1", "solver.precision": "1", "solver.init": "1",
    "solver.rho0": "F T^2/L^4",
    "run.steps": "1", "run.check_every": "1",
    "output.every": "1", "output.fields_every": "1", "output.formats": "1", "output.directory": "1",
    "output.checkpoint_every": "1",
    "repulsion.strength": "F/L", "repulsion.range": "L",
}
# [[particles]]: each entry is a [particle] table ("particles.0.center" -> "particles.center")
SCENE_KEY_UNITS |= {"particles." + k.removeprefix("particle."): u for k, u in SCENE_KEY_UNITS.items()
                    if k.startswith("particle.")}

#: the fields of :func:`validation.analysis.vm.summarize` (a run's migration measurement) -> unit
SUMMARY_UNITS: dict[str, str] = {
    "vm": "L/T", "vm_se": "L/T", "vm_window": "1", "t_start": "T", "t_end": "T", "n_fit": "1",
    "vm_tau_int": "1", "vm_se_ok": "1", "vy": "L/T", "vy_se": "L/T", "vy_rel": "L/T",
    "x_mean": "L", "x_mean_over_d": "1", "x_start": "L", "D_mean": "1", "D_vertices_mean": "1",
    "theta_mean": "rad", "Ca_local": "1", "R": "L", "eta": "F T/L^2", "volume_drift": "1",
    "sim_seconds": "s", "steps": "1", "F_g": "F",
    "vm_leading": "L/T", "vm_spheroid": "L/T", "vm_triaxial": "L/T", "vm_leading_triaxial": "L/T",
}


def scene_key_unit(key: str) -> str:
    """The unit of a dotted scene key (``"flow.u0"`` -> ``"L/T"``; a list index such as
    ``"particle.center.0"`` or ``"particles.1.center"`` has its list's unit), :data:`UNKNOWN` for a key not in
    :data:`SCENE_KEY_UNITS`."""
    parts = [p for p in key.split(".") if not p.isdigit()]
    return SCENE_KEY_UNITS.get(".".join(parts), UNKNOWN)
