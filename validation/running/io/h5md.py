"""HDF5 output in the H5MD 1.1 layout (de Buyl, Colberg & Höfling, Comput. Phys. Commun. 185, 1546
(2014); https://www.nongnu.org/h5md/).

Layout written here::

    /h5md                       version = [1, 1]; author/ (name: :func:`default_author`),
                                creator/ (name, version)
    /particles/<name>/box       attrs dimension = 3, boundary = ("none"|"periodic",)*3; edges
    /particles/<name>/position  step (int64, T), time (float64, T), value (T, N, 3)
    /particles/<name>/velocity  (optional, same layout)
    /particles/<name>/force     (optional, same layout)
    /connectivity/<name>        (F, 3) int32 triangles or (N, 2) bonds, attr particles_group
    /observables/<name>         step, time, value (T, ...)
    /parameters                 scene (JSON of the resolved scene), effects (list of str), any
                                extra entries (JSON; e.g. a campaign run's overrides), attrs

Every dataset carries a ``unit`` attribute: the unit table's names for lengths, times, velocities
and forces, ``"1"`` for a dimensionless quantity, a step count, an index and a text (JSON) entry.

The file is built under a temporary name and renamed to its final name by :meth:`H5MDWriter.close`
(atomic), so a killed run leaves no truncated file under the final name.
"""
from __future__ import annotations

import getpass
import json
import os
from pathlib import Path

import h5py
import numpy as np

from .atomic import temporary_sibling

_STR = h5py.string_dtype()

#: the unit of a dimensionless quantity, a count (steps), an index (connectivity) or a text entry
DIMENSIONLESS = "1"

#: environment variable naming the H5MD author (``/h5md/author/name``)
AUTHOR_ENV = "SOFTMIGRATION_AUTHOR"


def default_author() -> str:
    """The H5MD author: ``$SOFTMIGRATION_AUTHOR``, else the login name (:func:`getpass.getuser`),
    else "unknown" (no environment variable and no password entry). No subprocess: cheap enough
    for every file."""
    name = os.environ.get(AUTHOR_ENV, "").strip()
    if name:
        return name
    try:
        return getpass.getuser() or "unknown"
    except Exception:  # noqa: BLE001 - getuser raises OSError/KeyError without a user entry
        return "unknown"


def _unit(unit: str | None) -> str:
    """A unit attribute's value: ``unit``, or "1" where it is empty (a dimensionless quantity)."""
    return unit if unit else DIMENSIONLESS


class H5MDWriter:
    """Append-only H5MD writer for one run.

    Parameters
    ----------
    path : final file name (``.h5``); written to a hidden sibling until :meth:`close`.
    scene : resolved scene (JSON-serialisable dict) stored under ``/parameters/scene``.
    effects : the list of active effects stored under ``/parameters/effects``.
    units : unit names, keys "system", "length", "time", "velocity", "force" (stored as attributes
        of ``/parameters`` and as the ``unit`` attribute of every dataset they apply to).
    parameters : extra ``/parameters/<name>`` entries (JSON-serialisable values, stored as JSON
        text), e.g. a campaign run's overrides.
    author : ``/h5md/author/name`` (default :func:`default_author`).
    """

    def __init__(self, path, scene: dict | None = None, effects: list[str] | None = None,
                 units: dict | None = None, creator: str = "softmigration", version: str = "0.1.0",
                 parameters: dict | None = None, author: str | None = None):
        self.units = {"system": "", "length": "", "time": "", "velocity": "", "force": ""}
        self.units.update(units or {})
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = temporary_sibling(self.path)
        self.file = h5py.File(self._tmp, "w")
        self._buffers: dict = {}
        self._shapes: dict = {}
        self._datasets: dict = {}  # element key -> its (step, time, value) datasets
        h = self.file.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], dtype=np.int32)
        h.create_group("author").attrs["name"] = author or default_author()
        c = h.create_group("creator")
        c.attrs["name"] = creator
        c.attrs["version"] = version
        par = self.file.create_group("parameters")
        for key, val in self.units.items():
            par.attrs[f"unit_{key}"] = val
        par.attrs["frame"] = "paper: flow along y, walls normal to x at x = -d and x = +d"
        if scene is not None:
            par.create_dataset("scene", data=json.dumps(scene, sort_keys=True), dtype=_STR)
            par["scene"].attrs["unit"] = DIMENSIONLESS
        if effects is not None:
            par.create_dataset("effects", data=np.array(effects, dtype=object), dtype=_STR)
            par["effects"].attrs["unit"] = DIMENSIONLESS
        for name, value in (parameters or {}).items():
            ds = par.create_dataset(name, data=json.dumps(value, sort_keys=True), dtype=_STR)
            ds.attrs["unit"] = DIMENSIONLESS

    # ----------------------------------------------------------------------------------------------
    def _element(self, group: str, name: str, value: np.ndarray, unit: str) -> str:
        """The key ``<group>/<name>`` of its element (created on first use; its datasets are kept in
        a dict by that key after that: h5py lookups, and even a group's ``.name``, cost microseconds
        to tens of microseconds each)."""
        key = f"{group}/{name}"
        if key in self._datasets:
            return key
        g = self.file.require_group(group).create_group(name)
        self._shapes[key] = value.shape
        g.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
        g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
        chunk = (1,) + value.shape if value.size > 256 else (64,) + value.shape
        v = g.create_dataset("value", shape=(0,) + value.shape, maxshape=(None,) + value.shape,
                             dtype=value.dtype, chunks=chunk)
        v.attrs["unit"] = _unit(unit)
        g["step"].attrs["unit"] = DIMENSIONLESS
        g["time"].attrs["unit"] = _unit(self.units["time"])
        self._datasets[key] = (g["step"], g["time"], v)
        return key

    #: bytes of buffered samples per element before they are written (one resize per block)
    BUFFER_BYTES = 1 << 18

    def _append(self, key: str, step: int, time: float, value: np.ndarray) -> None:
        """Buffer one sample of the element ``key`` (:meth:`_element`); the block is written when
        it reaches :data:`BUFFER_BYTES` and at :meth:`flush` / :meth:`close` (a resize per block,
        not per sample: per-sample resizes cost milliseconds each)."""
        if self._shapes[key] != value.shape:
            raise ValueError(f"/{key}: value shape {value.shape} differs from {self._shapes[key]}")
        buf = self._buffers.get(key)
        if buf is None:
            buf = self._buffers[key] = (self._datasets[key], [], [], [])
        buf[1].append(step)
        buf[2].append(time)
        buf[3].append(np.array(value, copy=True))
        if len(buf[3]) * max(1, value.nbytes) >= self.BUFFER_BYTES:
            self._write(key)

    def _write(self, name: str) -> None:
        (step_ds, time_ds, value_ds), steps, times, values = self._buffers.pop(name)
        if not steps:
            return
        n, k = step_ds.shape[0], len(steps)
        for ds in (step_ds, time_ds, value_ds):
            ds.resize(n + k, axis=0)
        step_ds[n:] = np.asarray(steps, dtype=np.int64)
        time_ds[n:] = np.asarray(times, dtype=np.float64)
        value_ds[n:] = np.stack(values)

    def _write_all(self) -> None:
        for name in list(self._buffers):
            self._write(name)

    def set_box(self, name: str, edges, boundary) -> None:
        """``/particles/<name>/box``: ``edges`` (3,) box lengths [length] (NaN along an unbounded
        axis), ``boundary`` 3 strings "periodic" or "none"."""
        box = self.file.require_group(f"particles/{name}").require_group("box")
        box.attrs["dimension"] = 3
        box.attrs.create("boundary", np.array(list(boundary), dtype=object), dtype=_STR)
        if "edges" not in box:
            ds = box.create_dataset("edges", data=np.asarray(edges, dtype=np.float64))
            ds.attrs["unit"] = _unit(self.units["length"])

    def append_particles(self, name: str, step: int, time: float, position,
                         velocity=None, force=None) -> None:
        """Append one frame of particle data: ``position`` (N, 3) float64 [length], optionally
        ``velocity`` (N, 3) [length/time] and ``force`` (N, 3) [force]."""
        u = self.units
        for key, arr, unit in (("position", position, u["length"]), ("velocity", velocity, u["velocity"]),
                               ("force", force, u["force"])):
            if arr is None:
                continue
            arr = np.asarray(arr)
            self._append(self._element(f"particles/{name}", key, arr, unit), step, time, arr)

    def set_connectivity(self, name: str, cells, particles_group: str) -> None:
        """``/connectivity/<name>``: static (F, 3) triangles or (B, 2) bonds of ``particles_group``."""
        con = self.file.require_group("connectivity")
        ds = con.create_dataset(name, data=np.asarray(cells, dtype=np.int32))
        ds.attrs["particles_group"] = particles_group
        ds.attrs["unit"] = DIMENSIONLESS  # vertex indices

    def append_observable(self, name: str, step: int, time: float, value, unit: str = DIMENSIONLESS) -> None:
        """Append one sample of ``/observables/<name>`` (scalar or array of fixed shape); ``unit``
        "1" (or empty) for a dimensionless quantity."""
        value = np.asarray(value)
        self._append(self._element("observables", name, value, unit), step, time, value)

    def flush(self) -> None:
        """Write every buffered sample and flush the (temporary) file."""
        self._write_all()
        self.file.flush()

    def close(self) -> Path:
        """Write what is buffered, close the file and rename it to its final name (atomic).
        Returns the final path."""
        if self.file:
            self._write_all()
            self.file.close()
            self._tmp.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Close and delete the temporary file; no final file is created."""
        if self.file:
            self.file.close()
        if self._tmp.exists():
            self._tmp.unlink()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
