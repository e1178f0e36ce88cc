"""Small helpers shared by the particle force terms: dtype checks, parameter validation, host views.

Nothing here launches a kernel; the helpers only validate arguments and convert arrays.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np
import warp as wp

#: Warp vector type of positions/forces for each supported scalar type.
VEC_TYPES = {wp.float32: wp.vec3f, wp.float64: wp.vec3d}
#: Warp 4-vector type (per-triangle reference data) for each supported scalar type.
VEC4_TYPES = {wp.float32: wp.vec4f, wp.float64: wp.vec4d}
#: numpy dtype for each supported scalar type.
NP_TYPES = {wp.float32: np.float32, wp.float64: np.float64}


def check_dtype(dtype) -> type:
    """Return ``dtype`` if it is ``wp.float32`` or ``wp.float64``, else raise ``ValueError``."""
    if dtype not in VEC_TYPES:
        raise ValueError(f"dtype must be wp.float32 or wp.float64, got dtype={dtype!r}")
    return dtype


def positive(name: str, value) -> float:
    """Return ``float(value)`` if it is a finite real number > 0, else raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0 (use None to omit the term), got {name}={value!r}")
    return float(value)


def vector3(name: str, value) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (3,), else raise ``ValueError`` naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of 3 finite numbers, got {name}={value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a sequence of 3 finite numbers, got {name}={value!r}")
    return arr


def host_positions(positions) -> np.ndarray:
    """Positions as a float64 numpy array of shape (N, 3), from a Warp vec3 array or an array-like.

    Used only by host-side energies and geometry helpers (a device-to-host copy for Warp arrays).
    """
    if isinstance(positions, wp.array):
        positions = positions.numpy()
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got shape {x.shape}")
    return x


def check_arrays(term, positions: wp.array, forces: wp.array) -> None:
    """Check that ``positions`` and ``forces`` are (N,) arrays of the term's vec3 type on one device."""
    vt = VEC_TYPES[term.dtype]
    if positions.dtype is not vt or forces.dtype is not vt:
        raise ValueError(
            f"{term.name}: positions and forces must be wp.array(dtype={vt.__name__}), got "
            f"positions dtype={positions.dtype.__name__}, forces dtype={forces.dtype.__name__}"
        )
    if positions.shape != (term.n_vertices,) or forces.shape != (term.n_vertices,):
        raise ValueError(
            f"{term.name}: positions and forces must have shape ({term.n_vertices},), got "
            f"positions shape={positions.shape}, forces shape={forces.shape}"
        )
    if positions.device != forces.device or positions.device != term.device:
        raise ValueError(
            f"{term.name}: positions on {positions.device}, forces on {forces.device}, term built on "
            f"{term.device}; all must be on the same device"
        )


#: recorded launches kept per term (a solver alternates between two or three position/force arrays)
LAUNCH_CACHE_SIZE = 4


def recorded_launches(term, positions: wp.array, forces: wp.array, record) -> list:
    """The term's recorded kernel launches (``wp.Launch``) for this ``(positions, forces)`` pair.

    ``record(positions, forces)`` is called once per pair and returns the launches made with
    ``record_cmd=True`` (all arguments bound, including the term's fixed parameters). Replaying a
    recorded launch skips Warp's per-call argument packing and overload resolution, which dominates
    for small particles (~5 us instead of ~100-200 us per launch on a CPU). The cache keeps at most
    ``LAUNCH_CACHE_SIZE`` pairs (and references to their arrays, so an id is never reused while cached).
    """
    cache = term.__dict__.setdefault("_launch_cache", {})
    key = (id(positions), id(forces))
    entry = cache.get(key)
    if entry is None or entry[0] is not positions or entry[1] is not forces:
        entry = (positions, forces, record(positions, forces))
        cache[key] = entry
        while len(cache) > LAUNCH_CACHE_SIZE:
            cache.pop(next(iter(cache)))
    return entry[2]


def replay_launch(term, kernel, positions: wp.array, forces: wp.array, params: list) -> None:
    """Launch ``kernel(positions, *params, forces)`` over ``term.count`` threads, recorded once per
    ``(positions, forces)`` pair and replayed after that (:func:`recorded_launches`); ``params`` the
    term's fixed arguments. Returns at once when the term has no elements."""
    if term.count == 0:
        return

    def record(x, f):
        return [wp.launch(kernel, dim=term.count, inputs=[x, *params], outputs=[f], device=x.device, record_cmd=True)]

    for cmd in recorded_launches(term, positions, forces, record):
        cmd.launch()


class ForceTerm:
    """Base of the force terms: public attributes become read-only once ``_freeze()`` is called.

    The recorded launches bake the term's parameters in, so changing one afterwards would be
    silently ignored; build a new term (or model) instead.
    """

    def _freeze(self) -> None:
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, name, value):
        if self.__dict__.get("_frozen", False):
            raise AttributeError(f"{type(self).__name__}.{name} is fixed at construction; build a new term")
        object.__setattr__(self, name, value)
