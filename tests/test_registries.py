"""One registry per extension point: the effects table names every effect a scene declares or a
simulation reads back, the particle-term registry is what the builders build and the fused IBM
step evaluates, and the scene schema reads the registries at validation time."""
import pytest

from bead_model.particles import build_capsule, build_ring
from bead_model.particles.terms import MEMBRANE_LAWS, TERMS, declared_terms, term_effects
from lbib.ibm.fused import _SUPPORTED
from validation.running.devices import resolve_device
from validation.running.effects import EFFECTS, effect
from validation.running.scene import BeadSolver, LBMSolver
from validation.running.solvers import SOLVERS, assemble, estimate_memory, solver_kind
from validation.running.runner import Trajectory
from validation.running.sims.observables import OBSERVABLES, observables_of
from validation.running.scene import scene_from_dict


def _families(effects):
    return {e if e in {r.family for r in EFFECTS} else e.split(":")[0] for e in effects}


def test_every_declared_effect_is_a_row_of_the_table():
    rows = {r.family for r in EFFECTS}
    capsule = {"kind": "capsule", "n_vertices": 42, "area_modulus": 1.0, "center": [0, 12, 12]}
    ring = {"kind": "ring", "center": [0, 12, 12]}
    for solver, part in (({"kind": "lbm", "collision": "trt"}, capsule), ({"kind": "bead"}, capsule),
                         ({"kind": "bead"}, ring)):
        sc = scene_from_dict({"domain": {"d": 8.0, "length_y": 24, "length_z": 24},
                              "flow": {"kind": "poiseuille", "u0": 0.01}, "particle": part,
                              "external_force": {"F_g": -0.01}, "solver": solver, "run": {"steps": 1}})
        assert _families(sc.effects()) <= rows
    with pytest.raises(ValueError, match="'magnetism' is not in the effects table"):
        effect("magnetism", "on")


def test_the_term_registry_is_what_the_builders_build_in_its_order():
    cap = build_capsule(42, shear_modulus=0.1, bending=0.1, volume_modulus=1.0, area_modulus=1.0,
                        external_force=(0.0, -1.0, 0.0))
    assert cap.term_names == ["neo_hookean", "dihedral_bending", "volume", "area", "external_force"]
    assert term_effects(cap.term_names) == ["membrane:neo_hookean", "bending:dihedral", "volume", "area",
                                            "external_force:surface"]
    assert [t.name for t in declared_terms("capsule", dict(shear_modulus=0.1, bending=0.1, volume_modulus=1.0,
                                                           area_modulus=1.0, external_force=(0, -1, 0)).get,
                                           "neo_hookean")] == cap.term_names
    ring = build_ring(16, spring_k=0.1, bending=6.0)
    assert term_effects(ring.term_names) == ["springs", "bending:ring"]
    assert MEMBRANE_LAWS == ("neo_hookean", "skalak")
    # the fused step's own kernels: both in-plane laws, not the ring's terms
    assert set(_SUPPORTED) < set(TERMS) and {"neo_hookean", "skalak"} <= set(_SUPPORTED)
    assert not {"ring_spring", "ring_bending"} & set(_SUPPORTED)
    assert all(name == t.cls.name for name, t in TERMS.items())


def test_a_run_reports_the_registered_observables_of_its_particle_with_their_units():
    for part, names in (({"kind": "ring"}, ["center_of_mass", "taylor_deformation_vertices", "taylor_deformation",
                                            "inclination_angle"]),
                        ({"kind": "capsule", "n_vertices": 42, "bead_radius": 0.2}, None)):
        sc = scene_from_dict({"domain": {"walls": "none"}, "particle": part, "solver": {"kind": "bead"},
                              "run": {"steps": 1}})
        sim = assemble(sc, "cpu")
        obs = sim.observables()
        assert list(obs) == [o.name for o in observables_of(part["kind"])]
        assert names is None or list(obs) == names
        assert obs["center_of_mass"][1] == sim.units["length"] and obs["inclination_angle"][1] == "rad"
    assert [o.name for o in observables_of("capsule")][-1] == "volume_ratio"
    # the in-memory trajectory records every registered observable (a scalar one as a column)
    assert set(Trajectory._FIELDS[2:]) == {o.name for o in OBSERVABLES}


def test_the_solver_registry_names_every_solver_kind_of_the_schema():
    assert set(SOLVERS) == {c.model_fields["kind"].annotation.__args__[0] for c in (BeadSolver, LBMSolver)}
    lbm = scene_from_dict({"domain": {"d": 4.0, "length_y": 2, "length_z": 2}, "solver": {"kind": "lbm"},
                           "run": {"steps": 1}})
    kind = solver_kind(lbm)
    assert isinstance(assemble(lbm, "cpu"), kind.simulation) and kind.lattice and kind.batch is None
    assert kind.lattice_nodes(lbm) == 8 * 2 * 2 == estimate_memory(lbm, "cpu").nodes
    assert kind.units["velocity"] == "dx/dt" and SOLVERS["bead"].units["velocity"] == "L/T"
    assert SOLVERS["bead"].batch is not None and not SOLVERS["bead"].lattice


def test_one_resolve_device():
    assert resolve_device("auto") in ("cpu", "cuda:0") and resolve_device("cpu") == "cpu"
    assert resolve_device("cuda", check_available=False) == "cuda:0"
    assert resolve_device("cuda:3", check_available=False) == "cuda:3"
    with pytest.raises(ValueError, match="device = 'gpu': expected auto, cpu, cuda or cuda:N"):
        resolve_device("gpu", check_available=False)
