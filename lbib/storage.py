"""How the populations are held in memory: the storage formats of :class:`lbib.fluid.FluidModel`.

The fluid always stores the *shifted* populations ``f_q - w_q`` (see :mod:`lbib.lattice`), which
are O(w_q (rho - 1) + w_q c_q . u) small and so keep the relative precision of the deviations that
carry the physics. A storage format says in which number format that shifted value sits in the
``(19, ncell)`` population arrays, and gives the kernels one Warp function to load a population
into the arithmetic precision and one to store it back (each used through ``wp.static``, so a
kernel compiles exactly one of them and never branches at run time):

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


@wp.func
def _load_native(f: wp.array2d(dtype=Any), q: int, c: int):
    return f[q, c]


@wp.func
def _store_native(f: wp.array2d(dtype=Any), q: int, c: int, value: Any):
    f[q, c] = value


@wp.func
def _load_half(f: wp.array2d(dtype=wp.float16), q: int, c: int):
    return wp.float32(f[q, c]) * wp.float32(HALF_UNSCALE)


@wp.func
def _store_half(f: wp.array2d(dtype=wp.float16), q: int, c: int, value: wp.float32):
    f[q, c] = wp.float16(value * wp.float32(HALF_SCALE))


class NativeStorage:
    """Populations f_q - w_q in the arithmetic dtype (float32 or float64) itself."""

    name = "native"
    load = _load_native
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
