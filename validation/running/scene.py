"""Declarative scenes: one TOML file describes one simulation.

A scene is validated completely before anything runs. Validation has two passes, and each reports
*all* of its problems at once, every one naming its dotted key and the offending value:

1. structure (pydantic): unknown keys, wrong types, out-of-range values of single keys;
2. consistency (:func:`_consistency_errors`): relations between keys (a capsule that does not fit
   between the walls, a lattice speed over :data:`MAX_LATTICE_SPEED`, Blake mobility without walls,
   particles of a ``[[particles]]`` list that start intersecting...).

A validated :class:`Scene` resolves to the list of **effects** it needs (:meth:`Scene.effects`).
Solvers are assembled from that list only (:func:`validation.running.solvers.assemble`; the rows
of the effects table :mod:`validation.running.effects`), and the list is recorded with every run.

Units. Everything is in the paper frame (flow along y, walls normal to x at x = -d and x = +d, the
third axis z). For ``solver.kind = "lbm"`` lengths, times and forces are lattice units (dx = dt = 1,
rho = 1 by default); for ``solver.kind = "bead"`` they are the bead model's units (the paper's:
eta = 1, d = 60, ...). See ``docs/user_guide.md`` for every key, its unit and its default.
"""
from __future__ import annotations

import functools
import math
import os
import tomllib
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_serializer

from bead_model.integrators import DEFAULT_INTEGRATOR
from bead_model.mobility import MOBILITIES  # the registry of bead mobilities (solver.mobility)
from bead_model.particles.evans_fung import EVANS_FUNG_R0, evans_fung_reference
from bead_model.particles.mesh_check import MeshError, edge_lengths, long_edges
from bead_model.particles.mesh_file import membrane_from_file, place_mesh
from bead_model.particles.skalak import SKALAK_C_MIN
from bead_model.particles.terms import MEMBRANE_LAWS
from lbib.collision import COLLISIONS, DEFAULT_COLLISION, DEFAULT_MAGIC  # the registry of collision operators (solver.collision)
from lbib.fluid import DEFAULT_PRECISION, MAX_LATTICE_SPEED, kinematic_viscosity  # the fluid model's own limit on |u|; nu(tau); its default precision
from lbib.ibm.delta import max_membrane_edge  # the IBM's longest membrane edge (lattice units)

from .effects import declared_effects
from .problems import ProblemsError

#: smallest accepted LBM relaxation time: below it nu < 1.7e-3 and BGK/TRT blow up at any flow
MIN_TAU = 0.505
#: least distance [nodes] between an LBM membrane (rest shape) and a wall
WALL_GAP = 1.0



class SceneError(ProblemsError):
    """A scene failed validation (``problems``: ``(dotted key, offending value, reason)``)."""

    default_source = "scene"


class _Strict(BaseModel):
    """Base of every scene section: unknown keys are errors, no silent type coercion of strings,
    no NaN or infinity in any number."""

    model_config = ConfigDict(extra="forbid", strict=False, frozen=True, allow_inf_nan=False)


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]  # (x, y, z), paper frame


class Meta(_Strict):
    """``[meta]``: a name (used for the output directory) and a free description."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")] = "scene"
    description: str = ""


class Domain(_Strict):
    """``[domain]``: walls and extents.

    ``walls``: "none" (unbounded; for the LBM x is periodic), "one" (no-slip wall at x = -d; the LBM
    closes the box with a free-slip plane at x = +d) or "two" (no-slip walls at x = -d and x = +d).
    ``d``: half-width of the channel [length]; also the length scale of the Poiseuille profile when
    the flow is unbounded. ``length_x`` (LBM only, walls = "none"): periodic extent along x.
    ``length_y``, ``length_z`` (LBM only): periodic extents along y and z [lattice units].
    ``periodic``: the periodic axes; y and z always, x exactly when there are no walls.
    """

    walls: Literal["none", "one", "two"] = "two"
    d: Annotated[float, Field(gt=0)] = 60.0
    length_x: Annotated[int, Field(gt=0)] | None = None
    length_y: Annotated[int, Field(gt=0)] = 100
    length_z: Annotated[int, Field(gt=0)] = 100
    periodic: list[Literal["x", "y", "z"]] | None = None

    def periodic_axes(self) -> list[str]:
        """The periodic axes, resolved from ``walls`` when not given."""
        if self.periodic is not None:
            return sorted(set(self.periodic))
        return ["x", "y", "z"] if self.walls == "none" else ["y", "z"]


class Flow(_Strict):
    """``[flow]``: the imposed (undisturbed) flow, paper frame.

    ``kind``: "none", "poiseuille" (u0 (1 - x^2/d^2) e_y, ``u0`` signed centreline speed) or "shear"
    (gammadot x e_y, ``gammadot`` signed shear rate). ``drive`` (LBM only): how the fluid is driven,
    "body_force" (Poiseuille: uniform force density 2 eta u0 / d^2) or "walls" (shear: walls moving at
    +-gammadot d along y). The bead model imposes the profile directly and ignores ``drive``.
    """

    kind: Literal["none", "poiseuille", "shear"] = "none"
    u0: float | None = None
    gammadot: float | None = None
    drive: Literal["body_force", "walls"] | None = None

    def resolved_drive(self) -> str | None:
        """The LBM drive: the given one, else "body_force" for Poiseuille and "walls" for shear."""
        if self.drive is not None or self.kind == "none":
            return self.drive
        return "body_force" if self.kind == "poiseuille" else "walls"


class Ring(_Strict):
    """``[particle]`` with ``kind = "ring"``: bead-spring ring polymer (paper §2).

    ``n_beads`` N, ``bond_length`` b, ``spring_k`` k of V = k/2 sum (b - r)^2, ``bending`` kappa of
    V = -kappa/2 sum ln(1 + cos beta) (``None``/absent: no bending term), ``bead_radius`` a (bead
    model's Stokes radius), ``center`` initial centre of mass [length].
    """

    kind: Literal["ring"]
    n_beads: Annotated[int, Field(ge=3)] = 16
    bond_length: Annotated[float, Field(gt=0)] = 2.5
    spring_k: Annotated[float, Field(gt=0)] = 0.175
    bending: Annotated[float, Field(gt=0)] | None = 6.0
    bead_radius: Annotated[float, Field(gt=0)] = 0.5
    center: Vec3 = [0.0, 0.0, 0.0]

    def radius(self) -> float:
        """Circumradius of the regular N-gon of chord b [length]."""
        return self.bond_length / (2.0 * math.sin(math.pi / self.n_beads))


#: the cell keys of ``[particle]`` (a shape other than the icosphere, the Skalak law), left out of the
#: dumped scene while at their defaults, so that an icosphere capsule's scene dumps as before
_CELL_KEYS = {"shape": "sphere", "mesh": None, "equivalent_radius": None, "volume": None, "rotation_axis": None,
              "rotation_angle": 0.0, "membrane_law": "neo_hookean", "skalak_C": None}


@functools.lru_cache(maxsize=64)
def _cell_mesh(shape: str, mesh: str | None, stamp: tuple, n_vertices: int, equivalent_radius, volume, axis,
               angle: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference mesh of a capsule that is not an icosphere (read-only arrays), once per
    distinct key (``stamp``: the file's modification time and size, so an edited file is re-read)."""
    if mesh is not None:
        x, t = membrane_from_file(mesh, equivalent_radius, volume, axis, angle)
    else:
        x0, t = evans_fung_reference(n_vertices, EVANS_FUNG_R0)
        x = place_mesh(x0, t, equivalent_radius, volume, axis, angle)
    x.flags.writeable = False
    t.flags.writeable = False
    return x, t


class Capsule(_Strict):
    """``[particle]`` with ``kind = "capsule"``: triangulated elastic capsule (paper §2), or a cell of
    another shape.

    ``n_vertices``: an icosphere size (42, 162, 642, 2562, 10242); ``edge_length`` b: mean edge of
    the reference mesh, the radius follows from R = b sqrt((N - 2) sqrt(3) / (8 pi)) (R = 6.64 for
    N = 642, b = 1). ``shear_modulus`` G (the membrane law's surface shear modulus [force/length]),
    ``bending`` kappa (dihedral, [energy]), ``volume_modulus`` k_v, ``area_modulus`` k_a: each
    absent/None means the term is not built. ``bead_radius`` a: Stokes radius of a vertex in the bead
    model. ``center``: initial centre of mass (mean vertex position) [length].

    Shape: ``shape`` "sphere" (the icosphere) or "evans_fung" (the Evans-Fung red blood cell of
    :mod:`bead_model.particles.evans_fung`, meshed from the icosphere of ``n_vertices``, axis along
    z), or ``mesh`` = the path of a closed triangle mesh file (any format meshio or trimesh reads;
    relative paths: to the scene file's directory in :func:`load_scene`, else to the working
    directory), checked before any step (every defect named with its ids). Both are the stress-free
    reference, centred on their vertex mean, scaled to ``equivalent_radius`` (of the sphere of the
    same volume) or to ``volume`` (neither: the file's size; the Evans-Fung cell's R0 = 3.91), and
    turned by ``rotation_angle`` degrees about ``rotation_axis`` (right-handed, about the centre).
    ``membrane_law``: "neo_hookean" or "skalak" (:class:`bead_model.particles.SkalakMembrane`,
    with ``skalak_C`` the area-dilation parameter C > -1/2: area modulus G (1 + 2 C)).
    """

    kind: Literal["capsule"]
    n_vertices: Literal[42, 162, 642, 2562, 10242] = 642
    edge_length: Annotated[float, Field(gt=0)] = 1.0
    shear_modulus: Annotated[float, Field(gt=0)] | None = 0.1
    bending: Annotated[float, Field(gt=0)] | None = 0.1
    volume_modulus: Annotated[float, Field(gt=0)] | None = 3.0
    area_modulus: Annotated[float, Field(gt=0)] | None = None
    bead_radius: Annotated[float, Field(gt=0)] = 0.4
    center: Vec3 = [0.0, 0.0, 0.0]
    shape: Literal["sphere", "evans_fung"] = "sphere"
    mesh: Annotated[str, Field(min_length=1)] | None = None
    equivalent_radius: Annotated[float, Field(gt=0)] | None = None
    volume: Annotated[float, Field(gt=0)] | None = None
    rotation_axis: Vec3 | None = None
    rotation_angle: float = 0.0
    membrane_law: str = "neo_hookean"  # a law of bead_model.particles.terms.TERMS (checked below)
    skalak_C: Annotated[float, Field(gt=SKALAK_C_MIN)] | None = None

    @field_validator("membrane_law")
    @classmethod
    def _registered_law(cls, name: str) -> str:
        if name not in MEMBRANE_LAWS:
            raise ValueError(f"unknown membrane law (registered: {', '.join(MEMBRANE_LAWS)})")
        return name

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # what a scene of this shape may give: the dump validates again to the same scene
        out = handler(self)
        for key, default in _CELL_KEYS.items():
            if key in out and out[key] == default:
                del out[key]
        if not self.is_icosphere():
            out.pop("edge_length", None)
        if self.mesh is not None:
            out.pop("n_vertices", None)
        return out

    def is_icosphere(self) -> bool:
        """True for the icosphere (no mesh file, shape "sphere")."""
        return self.mesh is None and self.shape == "sphere"

    def reference_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (N, 3) float64 (centred at the origin) and triangles (F, 3) int32 of a capsule
        that is not an icosphere (read-only; read once per distinct key in a process). Raises
        :class:`bead_model.particles.MeshError` for a bad mesh file."""
        if self.is_icosphere():
            raise ValueError("the icosphere's mesh is built by bead_model.particles.build_capsule")
        stamp = ()
        if self.mesh is not None:
            try:
                st = os.stat(self.mesh)
                stamp = (st.st_mtime_ns, st.st_size)
            except OSError:
                stamp = ("missing",)
        axis = tuple(self.rotation_axis) if self.rotation_axis is not None else None
        return _cell_mesh(self.shape, self.mesh, stamp, self.n_vertices, self.equivalent_radius, self.volume,
                          axis, float(self.rotation_angle))

    def vertex_count(self) -> int:
        """The number of mesh vertices N (``n_vertices``, or the mesh file's)."""
        return self.n_vertices if self.mesh is None else len(self.reference_mesh()[0])

    def mesh_counts(self) -> tuple[int, int, int]:
        """(vertices, triangles, edges) of the reference mesh (icosphere: V, 2 (V - 2), 3 (V - 2))."""
        if self.mesh is None:
            v = self.n_vertices
            return v, 2 * (v - 2), 3 * (v - 2)
        x, t = self.reference_mesh()
        return len(x), len(t), len(edge_lengths(x, t)[0])

    def radius(self) -> float:
        """Reference radius [length]: R = b sqrt((N - 2) sqrt(3) / (8 pi)) for the icosphere, else the
        largest distance of a vertex from the centre (the reach of the shape in any orientation)."""
        if self.is_icosphere():
            return self.edge_length * math.sqrt((self.n_vertices - 2) * math.sqrt(3.0) / (8.0 * math.pi))
        x = self.reference_mesh()[0]
        return float(np.max(np.linalg.norm(x, axis=1)))

    def mean_edge(self) -> float:
        """Mean edge of the reference mesh [length] (the icosphere: ``edge_length``)."""
        if self.is_icosphere():
            return self.edge_length
        return float(np.mean(edge_lengths(*self.reference_mesh())[1]))


Particle = Annotated[Union[Ring, Capsule], Field(discriminator="kind")]


class ExternalForce(_Strict):
    """``[external_force]``: the buoyancy/gravity force F_g e_y on the particle.

    ``F_g``: the **total** force [force], signed (F_g < 0 points down). ``apply``: "surface" (F_g/N
    on each vertex/bead) or "interior" (LBM only: F_g spread evenly over the fluid nodes enclosed by
    the membrane, i.e. F_g/V per unit volume).
    """

    F_g: float
    apply: Literal["surface", "interior"] = "surface"


class Repulsion(_Strict):
    """``[repulsion]``: the short-range repulsion between the vertices of different particles of a
    ``[[particles]]`` scene (either solver: in the LBM its forces are spread onto the fluid with
    the membranes'), U = strength/2 sum (range - r)^2 over the pairs closer than ``range``
    (:mod:`bead_model.particles.repulsion`).

    ``strength`` eps [force/length]: the stiffness of one contact; ``range`` r_c [length]: the
    cutoff (no force at or beyond it). The explicit step limit 6 pi eta a / (z eps) (z the contact
    partners of a vertex) bounds the bead model's ``solver.dt`` like the membranes' own limit (the
    LBM's time step is 1; no such check there).
    """

    strength: Annotated[float, Field(gt=0)]
    range: Annotated[float, Field(gt=0)]


class BeadSolver(_Strict):
    """``[solver]`` with ``kind = "bead"``: Stokesian dynamics of the beads.

    ``mobility``: "oseen" (unbounded, point beads), "blake" (no-slip walls, two walls by
    superposition), "rpy" (unbounded Rotne-Prager-Yamakawa: beads of radius a, positive definite
    for any bead radius) or "rpy_wall" (RPY near the walls, Swan & Brady 2007; superposed like
    Blake), or a diagnostic one of the registry :data:`bead_model.mobility.MOBILITIES`
    ("blake_printed": the paper's printed Blake tensor, for comparison only);
    ``eta`` viscosity; ``integrator`` "euler" or "heun" (2nd order); ``dt`` time step [time];
    ``stability_check``: what to do when ``dt`` exceeds the explicit limit 2 / lambda_max(M K)
    predicted at the initial shape (:func:`bead_model.stability.explicit_step_limit`): "refuse"
    (default, before any step), "warn" (print it and run), "off"; ``pair_precision``: the
    arithmetic of each bead pair's mobility tensor, "float64" (default) or "float32" (separations
    formed and pair results summed in float64: about 1e-7 of the velocities, cheaper on a GPU;
    :mod:`bead_model.mobility`, "Pair precision").
    """

    kind: Literal["bead"]
    mobility: str | None = None  # a name of bead_model.mobility.MOBILITIES (checked below)
    eta: Annotated[float, Field(gt=0)] = 1.0
    integrator: Literal["euler", "heun"] = DEFAULT_INTEGRATOR
    dt: Annotated[float, Field(gt=0)] = 0.1
    stability_check: Literal["refuse", "warn", "off"] = "refuse"
    # bead_model.mobility.PAIR_PRECISIONS; left out of a dump at its default, so that the keys
    # hashed from dumps with defaults filled (the separate study's populations) stay as they were
    pair_precision: Literal["float64", "float32"] = Field("float64", exclude_if=lambda v: v == "float64")

    #: a bead model moves a particle: a scene without one is refused
    needs_particle: ClassVar[bool] = True
    #: the external force acts on the beads only (no enclosed fluid)
    interior_force: ClassVar[bool] = False

    def viscosity(self) -> float:
        """Dynamic viscosity eta [F T/L^2]: ``eta``."""
        return self.eta

    def describe_step(self) -> str:
        """The time step in a scene's one-line description."""
        return f"dt = {self.dt:g}"

    def resolved_mobility(self, walls: str) -> str:
        """The mobility: the given one, else "blake" with walls and "oseen" without."""
        if self.mobility is not None:
            return self.mobility
        return "oseen" if walls == "none" else "blake"

    def resolve(self, scene: "Scene", out: dict) -> None:
        """Fill this kind's resolved values into ``out`` (:meth:`Scene.resolved`)."""
        out["flow"]["drive"] = None
        out["solver"]["mobility"] = self.resolved_mobility(scene.domain.walls)
        out["solver"]["pair_precision"] = self.pair_precision

    def scene_errors(self, s: "Scene", particle_known: bool) -> list[tuple[str, Any, str]]:
        """The consistency checks of a bead scene (:func:`_bead_errors`) once its particles' sizes
        are known."""
        return _bead_errors(s) if s.particle_entries() and particle_known else []


class LBMSolver(_Strict):
    """``[solver]`` with ``kind = "lbm"``: D3Q19 lattice Boltzmann + immersed boundary.

    ``tau`` relaxation time (> 1/2; nu = (tau - 1/2)/3), ``collision`` a name of the registry
    :data:`lbib.collision.COLLISIONS` ("bgk", "trt"; default
    :data:`lbib.collision.DEFAULT_COLLISION`), ``magic`` TRT's Lambda (read by the operators whose
    ``uses_magic`` is set), ``delta`` IBM kernel "2pt" (trilinear), "3pt" (Roma), "4pt" (Peskin),
    ``precision`` of the populations ("float32", "float64", or "float16": float16 storage of the
    populations with float32 arithmetic, :mod:`lbib.storage`), ``init`` "rest" or "equilibrium"
    (with the analytic profile), ``rho0`` reference density.
    """

    kind: Literal["lbm"]
    tau: Annotated[float, Field(gt=0.5)] = 1.0  # nu = (tau - 1/2)/3 > 0
    collision: str = DEFAULT_COLLISION  # a name of lbib.collision.COLLISIONS (checked below)
    magic: Annotated[float, Field(gt=0)] = DEFAULT_MAGIC
    delta: Literal["2pt", "3pt", "4pt"] = "4pt"
    precision: Literal["float32", "float64", "float16"] = DEFAULT_PRECISION
    init: Literal["rest", "equilibrium"] = "equilibrium"
    rho0: Annotated[float, Field(gt=0)] = 1.0

    @field_validator("collision")
    @classmethod
    def _registered_collision(cls, name: str) -> str:
        # read at validation time, so that an operator registered after import is accepted
        if name not in COLLISIONS:
            raise ValueError(f"unknown collision operator (registered: {', '.join(sorted(COLLISIONS))})")
        return name

    #: a fluid-only LBM run is a scene of its own
    needs_particle: ClassVar[bool] = False
    #: F_g may act on the fluid the membrane encloses (external_force.apply = "interior")
    interior_force: ClassVar[bool] = True

    def viscosity(self) -> float:
        """Dynamic viscosity eta = rho0 (tau - 1/2)/3 [lattice units]."""
        return self.rho0 * kinematic_viscosity(self.tau)

    def describe_step(self) -> str:
        """The relaxation time in a scene's one-line description (the time step is 1)."""
        return f"tau = {self.tau:g}"

    def resolved_mobility(self, walls: str) -> None:
        """None: the fluid carries the particle, no mobility tensor does."""
        return None

    def resolve(self, scene: "Scene", out: dict) -> None:
        """Fill this kind's resolved and derived values into ``out`` (:meth:`Scene.resolved`)."""
        out["flow"]["drive"] = scene.flow.resolved_drive()
        out["derived"]["eta"] = self.viscosity()
        out["derived"]["lattice_shape"] = list(scene.lattice_shape())

    def scene_errors(self, s: "Scene", particle_known: bool) -> list[tuple[str, Any, str]]:
        """The consistency checks of an LBM scene (:func:`_lbm_errors`)."""
        return _lbm_errors(s, particle_known=particle_known)


Solver = Annotated[Union[BeadSolver, LBMSolver], Field(discriminator="kind")]


class Run(_Strict):
    """``[run]``: ``steps`` number of time steps; ``check_every`` cadence of the finiteness check
    (a diverging run stops there with the last good state saved; defaults to the output cadence)."""

    steps: Annotated[int, Field(gt=0)]
    check_every: Annotated[int, Field(gt=0)] | None = None


class Output(_Strict):
    """``[output]``: ``every`` cadence of particle output [steps]; ``fields_every`` cadence of LBM
    field output (absent: fields only at the end of an LBM run); ``formats`` any of "hdf5", "vtk",
    "xdmf" (the particle's mesh as an XDMF + HDF5 time series, :mod:`validation.running.io.xdmf`; needs a
    particle; one series per particle of ``[[particles]]``);
    ``directory`` where outputs go ("{name}" is replaced by ``meta.name``); ``checkpoint_every``
    cadence of the HDF5 checkpoint ``checkpoint.h5`` of the whole state (and at the end; absent: none;
    ``lbib run --restart``)."""

    every: Annotated[int, Field(gt=0)] = 100
    fields_every: Annotated[int, Field(gt=0)] | None = None
    formats: list[Literal["hdf5", "vtk", "xdmf"]] = ["hdf5", "vtk"]
    directory: str = "out/{name}"
    checkpoint_every: Annotated[int, Field(gt=0)] | None = None


class Scene(_Strict):
    """A whole validated scene. Build it with :func:`load_scene` or :func:`scene_from_dict`.

    Its particle is ``particle`` (one ``[particle]``) or ``particles`` (``[[particles]]``: two or
    more, either solver, with an optional ``repulsion`` between them); :meth:`particle_entries`
    lists either with their dotted keys."""

    meta: Meta = Meta()
    domain: Domain = Domain()
    flow: Flow = Flow()
    particle: Particle | None = None  # absent: a fluid-only LBM run, or [[particles]]
    particles: list[Particle] | None = None  # several particles, instead of [particle]
    repulsion: Repulsion | None = None  # between the particles of [[particles]]
    external_force: ExternalForce | None = None
    solver: Solver
    run: Run
    output: Output = Output()
    device: Annotated[str, Field(pattern=r"^(auto|cpu|cuda(:\d+)?)$")] = "auto"

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # a scene of one [particle] dumps as before the [[particles]] keys existed
        out = handler(self)
        for key in ("particles", "repulsion"):
            if key in out and out[key] is None:
                del out[key]
        return out

    # ----------------------------------------------------------------------------------------------
    def particle_entries(self) -> list[tuple[str, Ring | Capsule]]:
        """The scene's particles with the dotted key of each: ``[("particle", p)]`` for one
        ``[particle]``, ``[("particles.0", p0), ("particles.1", p1), ...]`` for ``[[particles]]``,
        ``[]`` for a fluid-only scene (both given, which validation refuses: the ``[particle]``)."""
        if self.particle is not None:
            return [("particle", self.particle)]
        return [(f"particles.{k}", p) for k, p in enumerate(self.particles or [])]

    def effects(self) -> list[str]:
        """The effects this scene declares, in a fixed order. Nothing else is built or launched.

        Returns a list of strings ``"<family>:<variant>"``, e.g. ``["solver:lbm", "fluid:bgk",
        "walls:two", "flow:poiseuille", "drive:body_force", "particle:capsule",
        "membrane:neo_hookean", "bending:dihedral", "volume", "external_force:surface",
        "ibm:4pt", "fluid_force_field"]``: the rows of the effects table
        :data:`validation.running.effects.EFFECTS` this scene declares.
        """
        return declared_effects(self)

    def resolved_mobility(self) -> str | None:
        """Bead mobility: the given one, else "blake" with walls and "oseen" without (None for the
        LBM)."""
        return self.solver.resolved_mobility(self.domain.walls)

    def resolved(self) -> dict:
        """The scene with every default and derived value filled in (JSON-serialisable dict)."""
        out = self.model_dump(mode="json")
        out["domain"]["periodic"] = self.domain.periodic_axes()
        out["output"]["directory"] = self.output_directory()
        out["run"]["check_every"] = self.check_every()
        out["derived"] = {"particle_radius": self.particle.radius() if self.particle else None,
                          "effects": self.effects()}
        if self.particles is not None:
            out["derived"]["particle_radii"] = [p.radius() for p in self.particles]
        self.solver.resolve(self, out)
        return out

    def output_directory(self) -> str:
        """``output.directory`` with ``{name}`` replaced by ``meta.name``."""
        return self.output.directory.replace("{name}", self.meta.name)

    def check_every(self) -> int:
        """Cadence of the finiteness check [steps]."""
        return self.run.check_every or self.output.every

    def lattice_shape(self) -> tuple[int, int, int]:
        """(nx, ny, nz) of the LBM lattice: nx = 2 d with walls, ``length_x`` without."""
        nx = int(round(2 * self.domain.d)) if self.domain.walls != "none" else int(self.domain.length_x)
        return nx, self.domain.length_y, self.domain.length_z


# --------------------------------------------------------------------------------------------------
def _consistency_errors(s: Scene) -> list[tuple[str, Any, str]]:
    """Relations between keys that single-key validation cannot see. Returns all problems found."""
    errs: list[tuple[str, Any, str]] = []
    dom, flow, p, sol = s.domain, s.flow, s.particle, s.solver

    # periodic axes
    per = dom.periodic_axes()
    if "y" not in per or "z" not in per:
        errs.append(("domain.periodic", dom.periodic, "y and z must be periodic (the only closure built)"))
    if ("x" in per) != (dom.walls == "none"):
        errs.append(("domain.periodic", dom.periodic,
                     f"x is periodic exactly when walls = 'none' (walls = {dom.walls!r})"))

    # flow parameters
    if flow.kind == "poiseuille":
        if flow.u0 is None:
            errs.append(("flow.u0", None, "required for flow.kind = 'poiseuille'"))
        if flow.gammadot is not None:
            errs.append(("flow.gammadot", flow.gammadot, "only for flow.kind = 'shear'"))
    elif flow.kind == "shear":
        if flow.gammadot is None:
            errs.append(("flow.gammadot", None, "required for flow.kind = 'shear'"))
        if flow.u0 is not None:
            errs.append(("flow.u0", flow.u0, "only for flow.kind = 'poiseuille'"))
    else:
        for key in ("u0", "gammadot", "drive"):
            if getattr(flow, key) is not None:
                errs.append((f"flow.{key}", getattr(flow, key), "given but flow.kind = 'none'"))

    cell: list[tuple[str, Any, str]] = []  # problems of a cell's shape or law: its size is then unknown
    entries = s.particle_entries()
    if s.particles is not None:
        several = _several_errors(s)
        if several:
            return errs + several + sol.scene_errors(s, particle_known=False)
    if s.repulsion is not None and len(entries) < 2:
        errs.append(("repulsion", s.repulsion.model_dump(),
                     f"acts between particles: this scene has {len(entries)} (list them as [[particles]])"))
    if not entries:
        if sol.needs_particle:
            errs.append(("particle", None, f"the {sol.kind} model needs a particle"))
        if s.external_force is not None:
            errs.append(("external_force", s.external_force.model_dump(), "an external force needs a particle"))
        if "xdmf" in s.output.formats:
            errs.append(("output.formats", list(s.output.formats),
                         "'xdmf' writes the particle's mesh; this scene has no particle"))
    else:
        fits: list[tuple[str, Any, str]] = []
        for key, p in entries:
            own = _cell_errors(key, p) if p.kind == "capsule" else []
            cell += own
            fits += [] if own else _particle_errors(s, key, p)
        errs += cell if cell else fits + _interior_force_errors(s) + _separation_errors(s)
    return errs + sol.scene_errors(s, particle_known=not cell)


_BOTH = "given together with [particle]: a scene has one [particle] or a list [[particles]] of two or more, not both"


def _several_errors(s: Scene) -> list[tuple[str, Any, str]]:
    """What makes a ``[[particles]]`` list unusable as such: given with ``[particle]``, or one entry
    only."""
    n = len(s.particles)
    if s.particle is not None:
        return [("particles", n, _BOTH)]
    if n < 2:
        return [("particles", n, "[[particles]] lists two or more particles; give one particle as [particle]")]
    return []


def _separation_errors(s: Scene) -> list[tuple[str, Any, str]]:
    """Particles must start apart: the bounding spheres (centre, reach R = ``radius()``) of every
    pair at least ``repulsion.range`` apart (0 without a repulsion: not intersecting), so that no
    membrane starts inside another or within the repulsion's reach. Exact for spheres, cautious for
    flat cells (their bounding sphere is larger than the cell)."""
    entries = s.particle_entries()
    gap_min = s.repulsion.range if s.repulsion is not None else 0.0
    errs: list[tuple[str, Any, str]] = []
    for j, (key, q) in enumerate(entries):
        for i in range(j):
            p = entries[i][1]
            dist = float(np.linalg.norm(np.subtract(q.center, p.center)))
            gap = dist - p.radius() - q.radius()
            if gap < gap_min or gap <= 0.0:
                what = ("intersect (or one encloses the other)" if gap <= 0.0 else
                        f"are {gap:.4g} apart, closer than repulsion.range = {gap_min:.4g}")
                errs.append((f"{key}.center", list(q.center),
                             f"the bounding spheres of {entries[i][0]} (radius {p.radius():.4g} at "
                             f"{list(p.center)}) and {key} (radius {q.radius():.4g}) {what}; move them apart"))
    return errs


def _cell_errors(key: str, p: Capsule) -> list[tuple[str, Any, str]]:
    """A capsule's shape keys (icosphere, ``shape``, ``mesh``, their size and rotation) and law
    (``membrane_law``, ``skalak_C``) must fit together, and a mesh file must pass every check of
    :func:`bead_model.particles.mesh_defects` (read here, before any step). ``key``: the capsule's
    dotted key ("particle", "particles.1")."""
    errs: list[tuple[str, Any, str]] = []
    given = p.model_fields_set
    if p.mesh is not None and p.shape != "sphere":
        errs.append((f"{key}.shape", p.shape, f"a mesh file or a built-in shape, not both ({key}.mesh is given)"))
    if p.mesh is not None and "n_vertices" in given:
        errs.append((f"{key}.n_vertices", p.n_vertices, f"the mesh file fixes the vertices ({key}.mesh is given)"))
    if not p.is_icosphere() and "edge_length" in given:
        errs.append((f"{key}.edge_length", p.edge_length, "only for the icosphere: the mesh fixes its edges "
                                                             f"(scale it by {key}.equivalent_radius or {key}.volume)"))
    if p.is_icosphere():
        for name in ("equivalent_radius", "volume", "rotation_axis"):
            if getattr(p, name) is not None:
                errs.append((f"{key}.{name}", getattr(p, name), f"only for {key}.mesh or shape = 'evans_fung' "
                                                                f"(the icosphere's size is {key}.edge_length)"))
        if p.rotation_angle != 0.0:
            errs.append((f"{key}.rotation_angle", p.rotation_angle, f"only for {key}.mesh or shape = 'evans_fung'"))
    else:
        if p.equivalent_radius is not None and p.volume is not None:
            errs.append((f"{key}.volume", p.volume, f"give {key}.equivalent_radius or {key}.volume, not both"))
        if p.rotation_axis is None and p.rotation_angle != 0.0:
            errs.append((f"{key}.rotation_axis", None, f"required with {key}.rotation_angle"))
        if p.rotation_axis is not None and not any(p.rotation_axis):
            errs.append((f"{key}.rotation_axis", list(p.rotation_axis), "the zero vector has no direction"))
    if p.membrane_law == "skalak":
        if p.skalak_C is None:
            errs.append((f"{key}.skalak_C", None, "required for membrane_law = 'skalak' (the area-dilation "
                                                     "parameter C > -1/2; area modulus G (1 + 2 C))"))
        if p.shear_modulus is None:
            errs.append((f"{key}.shear_modulus", None, "membrane_law = 'skalak' needs its shear modulus G_s"))
    elif p.skalak_C is not None:
        errs.append((f"{key}.skalak_C", p.skalak_C, "only for membrane_law = 'skalak'"))
    if errs or p.is_icosphere():
        return errs
    try:
        p.reference_mesh()
    except MeshError as exc:
        errs.append((f"{key}.mesh", p.mesh, "; ".join(f"{name}: {where}" for name, where in exc.defects)))
    return errs


def _ibm_edge_errors(s: Scene) -> list[tuple[str, Any, str]]:
    """Every membrane edge of a mesh-file or Evans-Fung cell within the IBM kernel's reach
    (:func:`lbib.ibm.delta.max_membrane_edge`). The icosphere is not checked, so that the scenes it
    accepted stay accepted (its longest edge is 1.03-1.10 b; :mod:`validation.running.scaling` keeps b
    near one lattice unit)."""
    delta = s.solver.delta
    limit = max_membrane_edge(int(delta[0]))
    why = (f"the {delta} IBM kernel couples membrane edges up to {limit:g} lattice units (its support width: "
           "vertices farther apart have disjoint stencils and the fluid leaks between them)")
    errs: list[tuple[str, Any, str]] = []
    for key, p in s.particle_entries():
        if p.kind != "capsule" or p.is_icosphere():
            continue
        msg = long_edges(*p.reference_mesh(), limit)
        if msg is not None:
            name, value = ("mesh", p.mesh) if p.mesh is not None else ("n_vertices", p.n_vertices)
            errs.append((f"{key}.{name}", value, f"{msg}: {why}; refine the mesh or scale it down"))
    return errs


def _particle_errors(s: Scene, key: str, p: Ring | Capsule) -> list[tuple[str, Any, str]]:
    """The particle ``p`` (dotted key ``key``) must fit in the domain."""
    dom = s.domain
    errs: list[tuple[str, Any, str]] = []
    R, cx = p.radius(), p.center[0]
    if dom.walls == "two" and abs(cx) + R >= dom.d:
        errs.append((f"{key}.center", list(p.center),
                     f"particle of radius {R:.4g} at x = {cx:.4g} does not fit between the walls at x = +-{dom.d:.4g}"))
    if dom.walls == "one" and cx - R <= -dom.d:
        errs.append((f"{key}.center", list(p.center),
                     f"particle of radius {R:.4g} at x = {cx:.4g} crosses the wall at x = {-dom.d:.4g}"))
    return errs


def _interior_force_errors(s: Scene) -> list[tuple[str, Any, str]]:
    """The interior force needs the LBM and closed capsules."""
    errs: list[tuple[str, Any, str]] = []
    if s.external_force is not None and s.external_force.apply == "interior":
        if not s.solver.interior_force:
            errs.append(("external_force.apply", "interior", "the interior force exists only for solver.kind = 'lbm'"))
        if any(p.kind != "capsule" for _, p in s.particle_entries()):
            errs.append(("external_force.apply", "interior", "the interior force needs a closed capsule"))
    return errs


def _lbm_errors(s: Scene, particle_known: bool = True) -> list[tuple[str, Any, str]]:
    dom, flow, sol = s.domain, s.flow, s.solver
    entries = s.particle_entries()
    errs: list[tuple[str, Any, str]] = []
    for key, p in entries:
        if p.kind != "capsule":
            errs.append((f"{key}.kind", p.kind, "the IBM coupling of solver.kind = 'lbm' takes a capsule"))
    if dom.walls != "none":
        if abs(2 * dom.d - round(2 * dom.d)) > 1e-12:
            errs.append(("domain.d", dom.d, "2 d must be an integer number of lattice nodes"))
        if dom.length_x is not None:
            errs.append(("domain.length_x", dom.length_x, "only for walls = 'none' (nx = 2 d otherwise)"))
    elif dom.length_x is None:
        errs.append(("domain.length_x", None, "required for an LBM box without walls"))
    if flow.kind == "poiseuille":
        if dom.walls != "two":
            errs.append(("domain.walls", dom.walls, "an LBM Poiseuille flow needs walls = 'two'"))
        if flow.resolved_drive() != "body_force":
            errs.append(("flow.drive", flow.drive, "an LBM Poiseuille flow is driven by 'body_force'"))
        if flow.u0 is not None and abs(flow.u0) > MAX_LATTICE_SPEED:
            errs.append(("flow.u0", flow.u0, f"lattice speed over {MAX_LATTICE_SPEED}"))
    if flow.kind == "shear":
        if dom.walls != "two":
            errs.append(("domain.walls", dom.walls, "an LBM shear flow needs walls = 'two'"))
        if flow.resolved_drive() != "walls":
            errs.append(("flow.drive", flow.drive, "an LBM shear flow is driven by moving 'walls'"))
        if flow.gammadot is not None and abs(flow.gammadot) * dom.d > MAX_LATTICE_SPEED:
            errs.append(("flow.gammadot", flow.gammadot,
                         f"wall speed |gammadot| d = {abs(flow.gammadot) * dom.d:.4g} over {MAX_LATTICE_SPEED}"))
    if sol.tau < MIN_TAU:
        errs.append(("solver.tau", sol.tau,
                     f"below {MIN_TAU}: nu = (tau - 1/2)/3 = {kinematic_viscosity(sol.tau):.2g}, the collision is "
                     "unstable at any finite lattice speed"))
    if not entries or not particle_known:
        return errs
    errs += _ibm_edge_errors(s)
    support = {"2pt": 1.0, "3pt": 1.5, "4pt": 2.0}[sol.delta]
    for key, p in entries:
        errs += _ibm_support_errors(s, key, p, support)
    # each particle (plus the delta kernel's support) must fit in the periodic extents; several
    # need nothing more: the IBM keeps one box per particle, each of the size the largest needs
    R = max(p.radius() for _, p in entries)
    lengths = [("y", dom.length_y), ("z", dom.length_z)]
    if dom.walls == "none" and dom.length_x is not None:
        lengths.append(("x", dom.length_x))
    for axis, length in lengths:
        if 2 * (R + support) >= length:
            errs.append((f"domain.length_{axis}", length,
                         f"shorter than the particle diameter plus the IBM support ({2 * (R + support):.4g})"))
    return errs


def _ibm_support_errors(s: Scene, key: str, p: Capsule, support: float) -> list[tuple[str, Any, str]]:
    """The capsule ``p`` (dotted key ``key``) of an LBM scene: its IBM support away from the walls
    and its centre inside the periodic box."""
    dom, sol = s.domain, s.solver
    errs: list[tuple[str, Any, str]] = []
    R = p.radius()
    # near a wall the kernel's nodes beyond it are dropped and the weights renormalised; closer
    # than one node spacing the dropped part grows past ~10 % of the 4-point kernel's weight and
    # the membrane meets the bounce-back links: refused
    cx = p.center[0]
    gap = dom.d - abs(cx) - R if dom.walls == "two" else (cx - R + dom.d if dom.walls == "one" else math.inf)
    if gap < WALL_GAP:
        errs.append((f"{key}.center", list(p.center),
                     f"the membrane (radius {R:.4g}) at x = {cx:.4g} comes within {gap:.3g} < {WALL_GAP:g} node "
                     f"of a wall (x = +-{dom.d:.4g}): its {sol.delta} IBM support reaches past the wall"))
    for i, (axis, length) in enumerate((("y", dom.length_y), ("z", dom.length_z)), start=1):
        if not 0.0 <= p.center[i] < length:
            errs.append((f"{key}.center", list(p.center),
                         f"{axis} = {p.center[i]:.4g} outside the periodic box [0, {length}) along {axis}"))
    if dom.walls == "none" and dom.length_x is not None and not -dom.length_x / 2 <= cx < dom.length_x / 2:
        errs.append((f"{key}.center", list(p.center),
                     f"x = {cx:.4g} outside the periodic box [-{dom.length_x / 2:g}, {dom.length_x / 2:g})"))
    return errs


def _bead_errors(s: Scene) -> list[tuple[str, Any, str]]:
    dom = s.domain
    errs: list[tuple[str, Any, str]] = []
    mob = s.resolved_mobility()
    if mob not in MOBILITIES:
        errs.append(("solver.mobility", mob, f"unknown mobility (registered: {', '.join(sorted(MOBILITIES))})"))
        return errs
    if MOBILITIES[mob].needs_walls and dom.walls == "none":
        errs.append(("solver.mobility", mob, f"{mob!r} mobility needs walls ('one' or 'two')"))
    if not MOBILITIES[mob].needs_walls and dom.walls != "none":
        errs.append(("solver.mobility", mob,
                     f"walls = {dom.walls!r} are declared but {mob!r} mobility ignores them; use "
                     f"{MOBILITIES[mob].wall_form or 'a wall-bounded mobility'!r} or walls = 'none'"))
    for key in ("length_x", "periodic"):
        if getattr(dom, key) is not None:
            errs.append((f"domain.{key}", getattr(dom, key), "only for solver.kind = 'lbm'"))
    if s.flow.drive is not None:
        errs.append(("flow.drive", s.flow.drive, "only for solver.kind = 'lbm' (the bead model imposes the profile)"))
    entries = s.particle_entries()
    for key, p in entries:
        a = p.bead_radius
        spacing = p.bond_length if p.kind == "ring" else p.mean_edge()
        if 2 * a > spacing and not MOBILITIES[mob].overlap_safe:
            errs.append((f"{key}.bead_radius", a,
                         f"beads overlap (2 a > bead spacing {spacing:.4g}); the Oseen tensor is not positive there"))
    key0, a0 = entries[0][0], entries[0][1].bead_radius
    for key, p in entries[1:]:
        if p.bead_radius != a0:
            errs.append((f"{key}.bead_radius", p.bead_radius,
                         f"differs from {key0}.bead_radius = {a0!r}: the particles share one mobility (one bead radius)"))
    rep = s.repulsion
    if rep is not None and rep.range < 2 * a0 and not MOBILITIES[mob].overlap_safe:
        errs.append(("repulsion.range", rep.range,
                     f"below 2 a = {2 * a0:.4g}: contacts closer than the bead diameter make the {mob!r} mobility "
                     "indefinite (its relative mobility turns negative below 1.5 a); use a larger range or an "
                     "overlap-safe mobility (rpy)"))
    return errs


# --------------------------------------------------------------------------------------------------
#: the discriminator tags pydantic puts into the location of an error inside a union member
_UNION_TAGS = {c.model_fields["kind"].annotation.__args__[0] for c in (Ring, Capsule, BeadSolver, LBMSolver)}


def _loc(err: dict) -> str:
    """Dotted key of a pydantic error, without the discriminator tags of the unions."""
    parts = [str(x) for x in err["loc"] if x not in _UNION_TAGS]
    return ".".join(parts) if parts else "(scene)"


def scene_from_dict(data: dict, source: str = "scene") -> Scene:
    """Validate a scene given as a nested dict (the TOML's content).

    Raises :class:`SceneError` listing every problem, each with its dotted key and value.
    """
    try:
        scene = Scene.model_validate(data)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            value = e.get("input")
            if e["type"] == "missing":
                value = None
            problems.append((_loc(e), value, e["msg"]))
        if isinstance(data, dict) and "particle" in data and "particles" in data:  # said even when a table is broken
            several = data["particles"]
            problems.append(("particles", len(several) if isinstance(several, list) else several, _BOTH))
        raise SceneError(problems, source) from None
    problems = _consistency_errors(scene)
    if problems:
        raise SceneError(problems, source)
    return scene


def resolve_paths(data: dict, directory: str | Path) -> dict:
    """``data`` (a scene's nested dict, changed in place and returned) with a relative
    ``particle.mesh`` (and ``particles.<i>.mesh``) made absolute against ``directory`` (the scene
    file's)."""
    if not isinstance(data, dict):
        return data
    several = data.get("particles")
    for p in [data.get("particle")] + (several if isinstance(several, list) else []):
        mesh = p.get("mesh") if isinstance(p, dict) else None
        if isinstance(mesh, str) and mesh and not os.path.isabs(mesh):
            p["mesh"] = os.path.normpath(os.path.join(os.path.abspath(directory), mesh))
    return data


def load_scene(path: str | Path) -> Scene:
    """Read and validate a TOML scene file (a relative ``particle.mesh`` is taken relative to the
    file's directory, :func:`resolve_paths`). Raises :class:`SceneError` (every problem at once)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError([("(file)", str(path), f"cannot read the scene file: {exc}")], str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError([("(file)", str(path), f"not valid TOML: {exc}")], str(path)) from None
    return scene_from_dict(resolve_paths(data, path.parent), source=str(path))
