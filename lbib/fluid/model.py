"""The D3Q19 fluid's static description and per-step data: :class:`FluidModel`, :class:`FluidState`.

Lattice units throughout (dx = dt = 1, c_s^2 = 1/3, nu = (tau - 1/2)/3 (:func:`kinematic_viscosity`),
reference density rho0, default 1).

Geometry (see docs/architecture.md): ``nx * ny * nz`` nodes, node (i, j, k) at the paper-frame
position ``origin + (i, j, k)``; flat cell index ``c = (i * ny + j) * nz + k`` (z fastest).

- ``walls="two"``: no-slip halfway bounce-back walls at x = -d and x = +d, ``nx = 2 d``,
  ``origin_x = -d + 1/2``. Each wall may move along y (``wall_velocity = (u_lo, u_hi)``): Ladd's
  moving bounce-back f_q(x_b, t+1) = f*_{opp q}(x_b, t) + 6 w_q rho_w c_q . u_w (rho_w = rho0).
- ``walls="one"``: the no-slip wall at x = -d as above; a free-slip (specular) wall at x = +d, where
  a population leaving through the wall comes back with its x-velocity reversed.
- ``walls="none"``: x periodic, ``origin_x = -nx/2 + 1/2``.
- y and z are always periodic, ``origin_y = origin_z = 1/2``; sizes down to 1 work.

Storage: ``f`` is a ``wp.array2d`` of shape (19, ncell) (structure of arrays) holding the
*post-collision* populations of the last step, shifted by their weights (f_q - w_q, see
:mod:`lbib.lattice`), in the model's storage format (:mod:`lbib.storage`): the arithmetic dtype
itself (``storage="native"``, float32 or float64), or binary16 of (f_q - w_q) 2^15 loaded into
float32 registers, collided in float32 and rounded back to nearest (``storage="float16"``, 76 B
moved per cell and step instead of 152 B). rho, u and the force fields always have the arithmetic
dtype.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field
from typing import Any

import numpy as np
import warp as wp

from ..collision import DEFAULT_COLLISION, DEFAULT_MAGIC, check_tau, get_collision
from ..lattice import Q
from ..storage import BYTES_PER_POPULATION, get_storage, index32

MAX_LATTICE_SPEED = 0.1
"""Largest fluid speed (lattice units, Mach ~ 0.17) that a model accepts: wall speeds and the
steady speed implied by the body force must stay below it (the scene validator imports it)."""

WALLS = ("two", "one", "none")
"""Wall configurations along x."""

_DTYPES = {"float32": wp.float32, "float64": wp.float64}
_VEC3 = {wp.float32: wp.vec3f, wp.float64: wp.vec3d}
_NP = {wp.float32: np.float32, wp.float64: np.float64}

PRECISIONS = {"float32": (wp.float32, "native"), "float64": (wp.float64, "native"),
              "float16": (wp.float32, "float16")}
"""Precision labels (scene ``solver.precision``, ``lbib.bench --precisions``) -> (arithmetic dtype,
population storage) of :class:`FluidModel`: "float16" is float16 storage with float32 arithmetic."""

DEFAULT_PRECISION = "float32"
"""The one default precision of the fluid: :class:`FluidModel`'s ``dtype`` and ``storage`` and the
scene's ``solver.precision``. float32 holds the campaigns' drifts (docs/accuracy.md) at half the bytes
of float64; the analytic unit tests ask for float64 by name."""


def precision_options(precision: str) -> dict:
    """The ``dtype`` and ``storage`` keyword arguments of :class:`FluidModel` for a precision label
    of :data:`PRECISIONS`; ValueError naming the label otherwise."""
    try:
        dtype, storage = PRECISIONS[precision]
    except (KeyError, TypeError):
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)}, got precision={precision!r}") from None
    return {"dtype": dtype, "storage": storage}


def max_nodes(dtype) -> int:
    """The most lattice nodes a model of arithmetic ``dtype`` (wp.float32 or wp.float64) holds:
    Warp's array strides are int32 bytes, so a (ncell,) vec3 field needs ncell x 3 x itemsize < 2^31
    (178,956,970 nodes in float32, also with float16 storage; 89,478,485 in float64)."""
    itemsize = 4 if _resolve_dtype(dtype) == wp.float32 else 8
    return (2**31 - 1) // (3 * itemsize)


def _resolve_dtype(dtype) -> Any:
    if isinstance(dtype, str) and dtype in _DTYPES:
        return _DTYPES[dtype]
    if dtype in (wp.float32, wp.float64):
        return dtype
    if dtype in (np.float32, np.float64):
        return _DTYPES[np.dtype(dtype).name]
    raise ValueError(f"dtype must be float32 or float64 (wp.float32, wp.float64 or a string), got dtype={dtype!r}")


def _finite_vector(name: str, value, length: int) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {length} finite numbers, got {name}={value!r}") from None
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {length} finite numbers, got {name}={value!r}")
    return tuple(float(a) for a in arr)



def kinematic_viscosity(tau: float) -> float:
    """Kinematic viscosity nu = (tau - 1/2) / 3 of relaxation time ``tau`` (lattice units, float;
    tau+ for TRT): the one place lbib turns tau into a viscosity. ValueError naming ``tau`` unless it
    is a finite number > 1/2."""
    return (check_tau(tau) - 0.5) / 3.0


class FluidModel:
    """Static description of a D3Q19 fluid; validates every parameter on construction and is
    immutable afterwards (AttributeError on assignment).

    Args:
        nx, ny, nz: number of nodes along x (wall-normal), y (flow), z; ints >= 1; with walls nx must
            be even (nx = 2 d) and >= 2.
        tau: relaxation time (tau+ for TRT), > 1/2; nu = (tau - 1/2)/3 (:func:`kinematic_viscosity`).
        collision: a name of :data:`lbib.collision.COLLISIONS` ("bgk", "trt"); default
            :data:`lbib.collision.DEFAULT_COLLISION` ("bgk").
        magic: TRT magic parameter Lambda (> 0), default 3/16; ignored by BGK.
        walls: "two", "one" or "none" (see module docstring).
        wall_velocity: (u_lo, u_hi), y-velocities of the walls at x = -d and x = +d (lattice units);
            u_hi must be 0 for walls="one" and both 0 for walls="none".
        body_force: uniform force density g (3 components, paper frame, lattice units: force per
            node per step).
        force_field: allocate a per-node force density field (IBM, interior force) that every step
            adds to g.
        dtype: wp.float32 or wp.float64: the arithmetic precision of the kernels and the dtype of
            rho, u and the force fields (and of the populations with ``storage="native"``); default
            that of :data:`DEFAULT_PRECISION` (float32).
        storage: how the populations are stored (:mod:`lbib.storage`): "native" (default, in
            ``dtype``) or "float16" (binary16 of (f_q - w_q) 2^15, float32 arithmetic; needs
            ``dtype`` float32). :func:`precision_options` maps the labels "float32", "float64" and
            "float16" to (dtype, storage).
        device: Warp device for every array of the states.
        rho0: reference density (> 0): the density of the moving-wall term rho_w, the default of
            :meth:`lbib.fluid.FluidSolver.init_equilibrium`, and eta = rho0 nu (populations are stored
            shifted by w_q whatever rho0 is).

    Attributes:
        ncell (int): nx * ny * nz.  d (float): half-width (nx/2; the x half-extent when walls="none").
        origin (tuple[float, float, float]): paper-frame position of node (0, 0, 0).
        nu (float): kinematic viscosity (tau - 1/2)/3.  eta (float): dynamic viscosity rho0 nu.
        omega_plus, omega_minus (float): relaxation rates of the even and odd parts.
        forcing (bool): whether Guo forcing is compiled in (nonzero g or a force field).
        vec3: wp.vec3f or wp.vec3d matching dtype.
        storage (str): "native" or "float16".  f_dtype: Warp dtype of the population arrays
            (dtype, or wp.float16).  precision (str): "float32", "float64" or "float16" (the label of
            :data:`PRECISIONS`).  bytes_per_cell (int): bytes one step moves per cell for the
            populations, 2 x 19 x bytes per population (76, 152 or 304).
    """

    def __init__(
        self,
        nx: int,
        ny: int,
        nz: int,
        tau: float,
        collision: str = DEFAULT_COLLISION,
        magic: float | None = None,
        walls: str = "two",
        wall_velocity=(0.0, 0.0),
        body_force=(0.0, 0.0, 0.0),
        force_field: bool = False,
        dtype=PRECISIONS[DEFAULT_PRECISION][0],
        device="cpu",
        rho0: float = 1.0,
        storage: str = PRECISIONS[DEFAULT_PRECISION][1],
    ):
        for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {name}={n!r}")
        nx, ny, nz = int(nx), int(ny), int(nz)
        if walls not in WALLS:
            raise ValueError(f"walls must be one of {WALLS}, got walls={walls!r}")
        if walls != "none" and (nx < 2 or nx % 2):
            raise ValueError(f"nx must be even and >= 2 with walls (nx = 2 d), got nx={nx!r}")
        op = get_collision(collision)
        self.collision = op.name
        self.omega_plus, self.omega_minus = op.relaxation_rates(tau, magic)
        self.tau = float(tau)
        self.magic = (DEFAULT_MAGIC if magic is None else float(magic)) if op.uses_magic else None
        self.dtype = _resolve_dtype(dtype)
        self.vec3 = _VEC3[self.dtype]
        st = get_storage(storage)
        if st.arithmetic is not None and self.dtype != st.arithmetic:
            raise ValueError(f"storage={storage!r} computes in {st.arithmetic.__name__}, got dtype={dtype!r}")
        self.storage = st.name
        self.f_dtype = st.array_dtype(self.dtype)
        self.precision = "float16" if st.name == "float16" else self.dtype.__name__
        self.bytes_per_cell = 2 * Q * BYTES_PER_POPULATION[self.f_dtype]
        self.device = str(wp.get_device(device))
        if not isinstance(force_field, (bool, np.bool_)):
            raise ValueError(f"force_field must be True or False, got force_field={force_field!r}")
        self.force_field = bool(force_field)

        self.nx, self.ny, self.nz, self.walls = nx, ny, nz, walls
        self.ncell = nx * ny * nz
        if self.ncell > max_nodes(self.dtype):
            raise ValueError(f"domain too large for int32 array strides: nx*ny*nz={self.ncell}")
        if isinstance(rho0, bool) or not isinstance(rho0, (int, float)) or not math.isfinite(rho0) or rho0 <= 0:
            raise ValueError(f"rho0 must be a finite number > 0, got rho0={rho0!r}")
        self.rho0 = float(rho0)
        self.nu = kinematic_viscosity(self.tau)
        self.eta = self.rho0 * self.nu
        self.d = nx / 2.0
        self.origin = (-nx / 2.0 + 0.5, 0.5, 0.5)

        uw = _finite_vector("wall_velocity", wall_velocity, 2)
        if walls == "one" and uw[1] != 0.0:
            raise ValueError(f"walls='one': the free-slip wall at x=+d cannot move, got wall_velocity={wall_velocity!r}")
        if walls == "none" and uw != (0.0, 0.0):
            raise ValueError(f"walls='none' has no wall to move, got wall_velocity={wall_velocity!r}")
        if max(abs(uw[0]), abs(uw[1])) > MAX_LATTICE_SPEED:
            raise ValueError(
                f"wall_velocity exceeds MAX_LATTICE_SPEED={MAX_LATTICE_SPEED}: wall_velocity={wall_velocity!r}"
            )
        self.wall_velocity = uw
        g = _finite_vector("body_force", body_force, 3)
        self.body_force = g
        g_t = math.hypot(g[1], g[2])  # tangential part drives a flow; g_x only builds pressure
        if walls == "two":
            implied = g_t * self.d**2 / (2.0 * self.eta)
        elif walls == "one":
            implied = 2.0 * g_t * self.d**2 / self.eta
        else:
            implied = 0.0  # periodic: a uniform force must be balanced by the scene (e.g. a particle)
        if implied + max(abs(uw[0]), abs(uw[1])) > MAX_LATTICE_SPEED:
            raise ValueError(
                f"body_force drives a steady speed {implied:.4g} (+ wall speed {max(map(abs, uw)):.3g}) above "
                f"MAX_LATTICE_SPEED={MAX_LATTICE_SPEED}: body_force={body_force!r} (nu={self.nu:.4g}, d={self.d})"
            )
        self.forcing = self.force_field or any(v != 0.0 for v in g)
        # the kernels' population accessors (lbib.storage): arithmetic dtype, 32-bit element index
        # where 19 * ncell fits (every lattice up to 113 M nodes)
        self.access = (self.dtype, index32(self.ncell))
        self._frozen = True

    def __setattr__(self, name, value):
        # solvers record their launches with these values: a later change would be silently ignored
        if getattr(self, "_frozen", False) and not name.startswith("_"):
            raise AttributeError(f"FluidModel is immutable after construction (tried to set {name!r}); build a new model")
        object.__setattr__(self, name, value)

    # -- geometry ------------------------------------------------------------------------------
    def x_coordinates(self) -> np.ndarray:
        """Paper-frame x of the node planes, numpy float64 of shape (nx,) (lattice units)."""
        return self.origin[0] + np.arange(self.nx, dtype=np.float64)

    def node_positions(self) -> np.ndarray:
        """Paper-frame positions of all nodes, numpy float64 of shape (nx, ny, nz, 3)."""
        i, j, k = np.meshgrid(np.arange(self.nx), np.arange(self.ny), np.arange(self.nz), indexing="ij")
        return np.stack([i, j, k], axis=-1).astype(np.float64) + np.asarray(self.origin)

    # -- states --------------------------------------------------------------------------------
    def state(self, force: wp.array | None = None) -> FluidState:
        """A new state with populations at rest at density 1 (f_q = w_q, stored shift 0); use
        :meth:`lbib.fluid.FluidSolver.init_rest` or ``init_equilibrium`` for another density.

        Args:
            force: the force density field to use, wp.array of vec3 (model precision), shape (ncell,);
                only when the model has ``force_field``. None allocates a zero field. Pass the field
                of another state to share it (see :meth:`lbib.fluid.FluidSolver.state_pair`).
        """
        f = wp.zeros((Q, self.ncell), dtype=self.f_dtype, device=self.device)
        if self.force_field:
            if force is None:
                force = wp.zeros(self.ncell, dtype=self.vec3, device=self.device)
            elif force.dtype != self.vec3 or force.shape != (self.ncell,) or str(force.device) != self.device:
                raise ValueError(
                    f"force must be a ({self.ncell},) array of {self.vec3.__name__} on {self.device}, "
                    f"got force with shape {force.shape}, dtype {force.dtype}, device {force.device}"
                )
        elif force is not None:
            raise ValueError("force: this model has force_field=False, so a state holds no force field")
        return FluidState(f=f, force=force)


@dataclass
class FluidState:
    """Per-step fluid data (lattice units).

    Attributes:
        f: post-collision populations shifted by their weights, f_q - w_q, in the model's storage
            format; wp.array2d of ``model.f_dtype`` (the model dtype, or wp.float16 holding
            (f_q - w_q) 2^15, see :mod:`lbib.storage`), shape (19, ncell), C-contiguous (checked:
            the kernels address element (q, c) at q * ncell + c). Read it on the host
            with :meth:`lbib.fluid.FluidSolver.populations`.
        force: force density field (per node, added to the uniform g), wp.array of vec3, shape
            (ncell,), or None when the model has no force field. The step reads ``state_in.force``;
            the two states of :meth:`lbib.fluid.FluidSolver.state_pair` share one array.
        rho: density, wp.array (ncell,), allocated by :meth:`lbib.fluid.FluidSolver.macroscopic` or a step with
            ``macroscopic=True``; None before.
        u: velocity (half-force corrected), wp.array of vec3 (ncell,), allocated likewise.
        step: number of steps taken to reach this state (host int).
    """

    f: wp.array
    force: wp.array | None = None
    rho: wp.array | None = None
    u: wp.array | None = None
    step: int = dc_field(default=0)

    def __post_init__(self):
        # the kernels address element (q, c) as data[q * ncell + c] (lbib.storage)
        if not isinstance(self.f, wp.array) or self.f.ndim != 2 or self.f.shape[0] != Q or not self.f.is_contiguous:
            shape = getattr(self.f, "shape", None)
            raise ValueError(f"f must be a C-contiguous wp.array2d of shape (19, ncell), got f with shape {shape}"
                             f"{'' if getattr(self.f, 'is_contiguous', True) else ' (not contiguous)'}")
