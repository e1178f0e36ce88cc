"""Only the effects a scene declares are simulated: every Warp kernel launched while a simulation
advances is recorded, and each kernel is attributed to the effect it belongs to. An effect that the
scene does not declare launches nothing; a declared one launches its kernels (scenes of several
particles too: a term one of them declares, the repulsion only with [repulsion])."""
import pytest
import warp as wp

from validation.running.solvers import assemble
from validation.running.scene import scene_from_dict

# effect -> substrings of the kernel keys that implement it (Warp kernel key = Python function name)
KERNELS = {
    "mobility:blake": ["blake"],
    "mobility:oseen": ["oseen"],
    "flow:poiseuille": ["poiseuille"],
    "flow:shear": ["shear"],
    "springs": ["spring"],
    "bending:ring": ["ring_bending"],
    "membrane:neo_hookean": ["neo_hookean", "nh_"],
    "membrane:skalak": ["skalak"],
    "bending:dihedral": ["dihedral"],
    "volume": ["volume"],
    "area": ["area"],
    "external_force:surface": ["uniform_force"],
    "external_force:interior": ["interior", "mark"],
    "repulsion": ["repulsion"],
}


@pytest.fixture
def launched(monkeypatch):
    names = []
    real = wp.launch

    def spy(kernel, *args, **kwargs):
        names.append(kernel.key)
        return real(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", spy)
    return names


def _attributed(names, effect):
    keys = KERNELS[effect]
    return [n for n in names if any(k in n.lower() for k in keys)]


BEAD = {"domain": {"walls": "none", "d": 60.0}, "particle": {"kind": "ring", "center": [20.0, 0.0, 0.0]},
        "solver": {"kind": "bead", "dt": 0.1}, "run": {"steps": 2}, "device": "cpu"}
CAPSULE = {"kind": "capsule", "n_vertices": 42, "edge_length": 1.0, "bead_radius": 0.2, "center": [5.0, 6.0, 6.0]}
SEVERAL = {"domain": {"walls": "none"}, "solver": {"kind": "bead", "mobility": "rpy", "dt": 0.1}, "run": {"steps": 2},
           "particles": [{"kind": "ring", "bead_radius": 0.2, "bending": None, "center": [-10.0, 0.0, 0.0]},
                         {**CAPSULE, "shear_modulus": None, "center": [5.0, 0.0, 0.0]}]}


@pytest.mark.parametrize("data", [
    BEAD,
    {**BEAD, "flow": {"kind": "poiseuille", "u0": 0.1}, "external_force": {"F_g": -0.01}},
    {**BEAD, "domain": {"walls": "two", "d": 30.0}, "flow": {"kind": "shear", "gammadot": 0.01},
     "particle": {"kind": "ring", "bending": None, "center": [5.0, 0.0, 0.0]}},
    {**BEAD, "particle": {**CAPSULE, "bending": None, "area_modulus": 0.5}, "domain": {"walls": "one", "d": 30.0}},
    {**BEAD, "particle": {**CAPSULE, "shear_modulus": None, "volume_modulus": None}, "external_force": {"F_g": -0.01}},
    SEVERAL,
    {**SEVERAL, "repulsion": {"strength": 0.1, "range": 0.5}, "external_force": {"F_g": -0.01}},
    {"domain": {"walls": "two", "d": 8, "length_y": 12, "length_z": 12}, "particle": CAPSULE,
     "external_force": {"F_g": -1e-5, "apply": "interior"}, "solver": {"kind": "lbm"}, "run": {"steps": 2}},
    {"domain": {"walls": "two", "d": 8, "length_y": 12, "length_z": 12},
     "particle": {**CAPSULE, "volume_modulus": None}, "flow": {"kind": "poiseuille", "u0": 0.01},
     "solver": {"kind": "lbm"}, "run": {"steps": 2}},
    {"domain": {"walls": "two", "d": 8, "length_y": 12, "length_z": 12},
     "particle": {**CAPSULE, "membrane_law": "skalak", "skalak_C": 5.0, "area_modulus": 0.5},
     "external_force": {"F_g": -1e-5}, "solver": {"kind": "lbm"}, "run": {"steps": 2}},
])
def test_undeclared_effects_launch_no_kernel(data, launched):
    scene = scene_from_dict(data)
    sim = assemble(scene, "cpu")
    launched.clear()
    sim.advance(2)
    assert launched, "nothing was launched"
    declared = set(scene.effects())
    for effect in KERNELS:
        got = _attributed(launched, effect)
        if effect in declared:
            if effect.startswith("flow:") and scene.solver.kind == "lbm":
                continue  # the LBM drive is compiled into the stream-collide kernel (body force, wall speed)
            assert got, f"declared effect {effect} launched no kernel: {sorted(set(launched))}"
        else:
            assert not got, f"undeclared effect {effect} launched {got}"
