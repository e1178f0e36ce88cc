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

Elements appended with the same ``clock`` (a writer's regular records: the positions and the
observables; the fluid fields at their own steps) are sampled at the same steps, and H5MD 1.1 lets
their ``step`` and ``time`` be hard links to one pair of datasets: the first element of a clock
owns the pair, the others link to it, so a record writes one step and one time however many
elements it holds.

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


class _Clock:
    """The steps and times that the elements of one clock share: their datasets (owned by the
    clock's first element, hard-linked from the others), every step sampled so far (to check each
    element's samples against), and the samples not yet written."""

    def __init__(self, name: str, step_ds, time_ds):
        self.name, self.step_ds, self.time_ds = name, step_ds, time_ds
        self.steps: list[int] = []
        self._times: list[float] = []
        self._written = 0

    def sample(self, key: str, i: int, step: int, time: float) -> None:
        """Element ``key``'s sample number ``i`` is at ``step``: the clock's next sample, or one
        it holds already at that index (else ValueError)."""
        if i == len(self.steps):
            self.steps.append(int(step))
            self._times.append(float(time))
        elif i > len(self.steps) or self.steps[i] != step:
            have = self.steps[i] if i < len(self.steps) else None
            raise ValueError(f"/{key}: sample {i} at step {step}, but clock {self.name!r} is at step {have} there: "
                             "the elements of one clock are sampled at the same steps")

    def buffered(self) -> int:
        return len(self.steps) - self._written

    def write(self) -> None:
        """Write the steps and times sampled since the last write."""
        n, k = self._written, len(self.steps)
        if k == n:
            return
        for ds in (self.step_ds, self.time_ds):
            ds.resize(k, axis=0)
        self.step_ds[n:] = np.asarray(self.steps[n:], dtype=np.int64)
        self.time_ds[n:] = np.asarray(self._times, dtype=np.float64)
        self._times, self._written = [], k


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
        # no chunk cache: each block is written once and never read back, and a cache would hold
        # the dirty chunks until the file closes (about 4 ms a run's file at the close, against a
        # little more work per block while the device steps)
        self.file = h5py.File(self._tmp, "w", rdcc_nbytes=0)
        self._buffers: dict = {}
        self._shapes: dict = {}
        self._datasets: dict = {}  # element key -> its (step, time, value) datasets
        self._clocks: dict = {}  # clock name -> _Clock
        self._on_clock: dict = {}  # element key -> (its clock, the samples it has appended)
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
    def _element(self, group: str, name: str, value: np.ndarray, unit: str, step: int, clock: str | None) -> str:
        """The key ``<group>/<name>`` of its element (created on first use; its datasets are kept in
        a dict by that key after that: h5py lookups, and even a group's ``.name``, cost microseconds
        to tens of microseconds each). An element of ``clock`` links to the clock's step and time
        when its first sample is the clock's first (step ``step``); the first element of a clock,
        or one that joins it later, has its own."""
        key = f"{group}/{name}"
        if key in self._datasets:
            return key
        g = self.file.require_group(group).create_group(name)
        self._shapes[key] = value.shape
        clk = self._clocks.get(clock) if clock is not None else None
        if clk is not None and clk.steps == [step]:
            g["step"], g["time"] = clk.step_ds, clk.time_ds  # hard links: one pair for the clock
            self._on_clock[key] = [clk, 0]
        else:
            g.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
            g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
            g["step"].attrs["unit"] = DIMENSIONLESS
            g["time"].attrs["unit"] = _unit(self.units["time"])
            if clock is not None and clock not in self._clocks:
                clk = self._clocks[clock] = _Clock(clock, g["step"], g["time"])
                self._on_clock[key] = [clk, 0]
        chunk = (1,) + value.shape if value.size > 256 else (64,) + value.shape
        v = g.create_dataset("value", shape=(0,) + value.shape, maxshape=(None,) + value.shape,
                             dtype=value.dtype, chunks=chunk)
        v.attrs["unit"] = _unit(unit)
        self._datasets[key] = (g["step"], g["time"], v)
        return key

    #: bytes of buffered samples per element before they are written (one resize per block)
    BUFFER_BYTES = 1 << 18

    def _append(self, key: str, step: int, time: float, value: np.ndarray) -> None:
        """Buffer one sample of the element ``key`` (:meth:`_element`); the block is written when
        it reaches :data:`BUFFER_BYTES` and at :meth:`flush` / :meth:`close` (a resize per block,
        not per sample: per-sample resizes cost milliseconds each). The step and time of an element
        on a clock go to the clock, once per sample index for all its elements; a sample at another
        step than the clock's at that index raises ValueError (its elements would disagree)."""
        if self._shapes[key] != value.shape:
            raise ValueError(f"/{key}: value shape {value.shape} differs from {self._shapes[key]}")
        buf = self._buffers.get(key)
        if buf is None:
            buf = self._buffers[key] = (self._datasets[key], [], [], [])
        on = self._on_clock.get(key)
        if on is None:
            buf[1].append(step)
            buf[2].append(time)
        else:
            clk, i = on
            clk.sample(key, i, step, time)
            on[1] = i + 1
            if clk.buffered() * 16 >= self.BUFFER_BYTES:
                clk.write()
        buf[3].append(np.array(value, copy=True))
        if len(buf[3]) * max(1, value.nbytes) >= self.BUFFER_BYTES:
            self._write(key)

    def _write(self, name: str) -> None:
        (step_ds, time_ds, value_ds), steps, times, values = self._buffers.pop(name)
        if not values:
            return
        n = value_ds.shape[0]
        value_ds.resize(n + len(values), axis=0)
        value_ds[n:] = np.stack(values)
        if name in self._on_clock:  # its step and time are the clock's
            return
        for ds in (step_ds, time_ds):
            ds.resize(n + len(steps), axis=0)
        step_ds[n:] = np.asarray(steps, dtype=np.int64)
        time_ds[n:] = np.asarray(times, dtype=np.float64)

    def _write_all(self) -> None:
        for name in list(self._buffers):
            self._write(name)
        for clk in self._clocks.values():
            clk.write()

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
                         velocity=None, force=None, clock: str | None = None) -> None:
        """Append one frame of particle data: ``position`` (N, 3) float64 [length], optionally
        ``velocity`` (N, 3) [length/time] and ``force`` (N, 3) [force]; ``clock``: the name of the
        sampling they share with other elements (one step and time for all, see the module's
        docstring), or None (their own)."""
        u = self.units
        for key, arr, unit in (("position", position, u["length"]), ("velocity", velocity, u["velocity"]),
                               ("force", force, u["force"])):
            if arr is None:
                continue
            arr = np.asarray(arr)
            self._append(self._element(f"particles/{name}", key, arr, unit, step, clock), step, time, arr)

    def set_connectivity(self, name: str, cells, particles_group: str) -> None:
        """``/connectivity/<name>``: static (F, 3) triangles or (B, 2) bonds of ``particles_group``."""
        con = self.file.require_group("connectivity")
        ds = con.create_dataset(name, data=np.asarray(cells, dtype=np.int32))
        ds.attrs["particles_group"] = particles_group
        ds.attrs["unit"] = DIMENSIONLESS  # vertex indices

    def append_observable(self, name: str, step: int, time: float, value, unit: str = DIMENSIONLESS,
                          clock: str | None = None) -> None:
        """Append one sample of ``/observables/<name>`` (scalar or array of fixed shape); ``unit``
        "1" (or empty) for a dimensionless quantity; ``clock`` as for :meth:`append_particles`."""
        value = np.asarray(value)
        self._append(self._element("observables", name, value, unit, step, clock), step, time, value)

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
