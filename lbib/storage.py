"""How the populations are held in memory: the storage formats of :class:`lbib.fluid.FluidModel`.

The fluid always stores the *shifted* populations ``f_q - w_q`` (see :mod:`lbib.lattice`), which
are O(w_q (rho - 1) + w_q c_q . u) small and so keep the relative precision of the deviations that
carry the physics. A storage format says in which number format that shifted value sits in the
``(19, ncell)`` population arrays (C-contiguous), and gives the kernels Warp functions to load a
population into the arithmetic precision (``load(f, q, c)``; ``load_select(f, qa, ca, qb, cb, b)``
loads element (qb, cb) where ``b`` holds and (qa, ca) elsewhere, one load either way) and to store
it back (``store(f, q, c, value)``), each used through ``wp.static``, so that a kernel compiles
exactly one of them and never branches at run time:

- ``"native"``: the array has the arithmetic dtype (float32 or float64); load and store are plain
  array accesses. 4 or 8 bytes per population.
- ``"float16"``: IEEE-754 binary16 holding ``(f_q - w_q) * 2^15`` (FluidX3D's "FP16S", Lehmann,
  Krause, Amati, Sega, Harting & Gekle, Phys. Rev. E 106, 015308, 2022), with float32 arithmetic.
  The power-of-two scale is exact in both directions and moves binary16's normal range
  [2^-14, 65504] to |f_q - w_q| in [2^-29, 1.999]: every deviation down to 1.9e-9 keeps the full
  11-bit significand (relative rounding error <= 2^-11 = 4.9e-4, round to nearest even on the CPU
  (clang ``_Float16``) and on CUDA (``cvt.rn.f16.f32``)). |f_q - w_q| >= 65520 / 2^15 = 1.9995
  overflows to infinity, which the watchdog (:mod:`lbib.watchdog`) reports as non-finite
  populations. 2 bytes per population: one step moves 2 x 19 x 2 = 76 B per cell.

Host-side helpers convert between a stored array (numpy, as ``wp.array.numpy()`` gives it) and
the shifted populations ``f_q - w_q`` in float64: :meth:`decode` and :meth:`encode`.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

HALF_SCALE = 32768.0
"""Scale 2^15 of the float16 storage: the stored binary16 value is (f_q - w_q) * HALF_SCALE."""
HALF_UNSCALE = 1.0 / HALF_SCALE
"""2^-15, exact in float32."""


# Element (q, c) of a C-contiguous (19, ncell) population array sits at data[q * ncell + c]. These
# native accessors compute that address directly: Warp's own f[q, c] also wraps negative indices
# and multiplies by the run-time strides on every access, about a third of the stream-collide
# kernel's integer instructions (the arrays are contiguous by construction, FluidState checks it).
# ``q`` is a compile-time constant at every call of the stepper, so the row's base address is
# per-launch uniform work and a load is one multiply-add on the node index.
_ROW = "(f.data + (size_t)({q}) * (size_t)f.shape[1])"


_LD = f"return {_ROW.format(q='q')}[c];"
_LDS = f"return b ? {_ROW.format(q='qb')}[cb] : {_ROW.format(q='qa')}[ca];"
_ST = f"{_ROW.format(q='q')}[c] = v;"


@wp.func_native(_LD)
def _ld32(f: wp.array2d(dtype=wp.float32), q: int, c: int) -> wp.float32: ...


@wp.func_native(_LDS)
def _lds32(f: wp.array2d(dtype=wp.float32), qa: int, ca: int, qb: int, cb: int, b: bool) -> wp.float32: ...


@wp.func_native(_ST)
def _st32(f: wp.array2d(dtype=wp.float32), q: int, c: int, v: wp.float32): ...


@wp.func_native(_LD)
def _ld64(f: wp.array2d(dtype=wp.float64), q: int, c: int) -> wp.float64: ...


@wp.func_native(_LDS)
def _lds64(f: wp.array2d(dtype=wp.float64), qa: int, ca: int, qb: int, cb: int, b: bool) -> wp.float64: ...


@wp.func_native(_ST)
def _st64(f: wp.array2d(dtype=wp.float64), q: int, c: int, v: wp.float64): ...


@wp.func_native(_LD)
def _ld16(f: wp.array2d(dtype=wp.float16), q: int, c: int) -> wp.float16: ...


@wp.func_native(_LDS)
def _lds16(f: wp.array2d(dtype=wp.float16), qa: int, ca: int, qb: int, cb: int, b: bool) -> wp.float16: ...


@wp.func_native(_ST)
def _st16(f: wp.array2d(dtype=wp.float16), q: int, c: int, v: wp.float16): ...


# One Warp function per storage and operation, overloaded on the array dtype (the kernels are
# generic over float32/float64).
@wp.func
def _load_native(f: wp.array2d(dtype=wp.float32), q: int, c: int):
    return _ld32(f, q, c)


@wp.func
def _load_native(f: wp.array2d(dtype=wp.float64), q: int, c: int):  # noqa: F811 (overload)
    return _ld64(f, q, c)


@wp.func
def _load_select_native(f: wp.array2d(dtype=wp.float32), qa: int, ca: int, qb: int, cb: int, b: bool):
    return _lds32(f, qa, ca, qb, cb, b)


@wp.func
def _load_select_native(f: wp.array2d(dtype=wp.float64), qa: int, ca: int, qb: int, cb: int, b: bool):  # noqa: F811
    return _lds64(f, qa, ca, qb, cb, b)


@wp.func
def _store_native(f: wp.array2d(dtype=wp.float32), q: int, c: int, value: wp.float32):
    _st32(f, q, c, value)


@wp.func
def _store_native(f: wp.array2d(dtype=wp.float64), q: int, c: int, value: wp.float64):  # noqa: F811
    _st64(f, q, c, value)


@wp.func
def _load_half(f: wp.array2d(dtype=wp.float16), q: int, c: int):
    return wp.float32(_ld16(f, q, c)) * wp.float32(HALF_UNSCALE)


@wp.func
def _load_select_half(f: wp.array2d(dtype=wp.float16), qa: int, ca: int, qb: int, cb: int, b: bool):
    return wp.float32(_lds16(f, qa, ca, qb, cb, b)) * wp.float32(HALF_UNSCALE)


@wp.func
def _store_half(f: wp.array2d(dtype=wp.float16), q: int, c: int, value: wp.float32):
    _st16(f, q, c, wp.float16(value * wp.float32(HALF_SCALE)))


class NativeStorage:
    """Populations f_q - w_q in the arithmetic dtype (float32 or float64) itself."""

    name = "native"
    load = _load_native
    load_select = _load_select_native
    store = _store_native
    arithmetic = None  # any

    @staticmethod
    def array_dtype(dtype):
        """Warp dtype of the population arrays for arithmetic ``dtype``."""
        return dtype

    @staticmethod
    def decode(raw: np.ndarray) -> np.ndarray:
        """Stored array -> f_q - w_q, numpy float64 of the same shape."""
        return np.asarray(raw).astype(np.float64)

    @staticmethod
    def encode(shifted: np.ndarray, dtype) -> np.ndarray:
        """f_q - w_q (any float array) -> the stored numpy array for arithmetic ``dtype``."""
        return np.asarray(shifted).astype({wp.float32: np.float32, wp.float64: np.float64}[dtype])


class Float16Storage:
    """Populations (f_q - w_q) * 2^15 in IEEE binary16, float32 arithmetic (see module docstring)."""

    name = "float16"
    load = _load_half
    load_select = _load_select_half
    store = _store_half
    arithmetic = wp.float32

    @staticmethod
    def array_dtype(dtype):
        return wp.float16

    @staticmethod
    def decode(raw: np.ndarray) -> np.ndarray:
        return np.asarray(raw).astype(np.float64) * HALF_UNSCALE

    @staticmethod
    def encode(shifted: np.ndarray, dtype=None) -> np.ndarray:
        """Round (f_q - w_q) * 2^15 to binary16 (nearest even; float32 first, as the kernels do)."""
        with np.errstate(over="ignore"):  # |f - w| >= 1.9995 -> inf, as the kernels store it
            return (np.asarray(shifted).astype(np.float32) * np.float32(HALF_SCALE)).astype(np.float16)


STORAGES = {"native": NativeStorage, "float16": Float16Storage}
"""Population storage formats by name."""

BYTES_PER_POPULATION = {wp.float16: 2, wp.float32: 4, wp.float64: 8}
"""Bytes of one stored population by array dtype."""


def get_storage(name: str):
    """The storage format called ``name`` ("native" or "float16"); ValueError otherwise."""
    try:
        return STORAGES[name]
    except (KeyError, TypeError):
        raise ValueError(f"storage must be one of {sorted(STORAGES)}, got storage={name!r}") from None
