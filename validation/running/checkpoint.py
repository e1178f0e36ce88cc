"""HDF5 checkpoints of a whole simulation state: what a restarted run needs to continue the same
trajectory (bitwise on the CPU), and what the watchdog writes as the last good state.

Layout (format ``softmigration-checkpoint``, version :data:`VERSION`)::

    /                   attrs: format, version, solver ("bead" | "lbm"), step (int64),
                        time (float64, scene units), device (where it was written), created (UTC)
    /scene              attrs: input (JSON of the validated scene, ``Scene.model_dump``, re-validated
                        on reading), resolved (JSON of ``Scene.resolved()``, for people)
    /state/<name>       every per-step array of the simulation's states, at its own dtype, e.g.
        bead/positions          (N, 3) float64 bead positions (the integrators keep no history)
        fluid/f                 (19, ncell) populations f_q - w_q in the model's storage (float32 /
                                float64, or float16 holding (f_q - w_q) 2^15, lbib.storage)
        fluid/force             (ncell, 3) force density of the last step (IBM runs)
        ibm/positions           (N, 3) float64 vertex positions
        ibm/velocities          (N, 3) float64 interpolated velocities U^{n-1} (the AB2 history)
        ibm/bbox                (6 S,) int32 integer bounding box of each particle's positions, and with several
                                particles their union (S = lbib.box.bbox_slots(P); fused step)
        ibm/fused/boxinfo       (5 P, 4) int32 per box: origin, previous origin, unwrapped origin,
                                previous bounding box (lbib.box.BOXINFO_SIZE)
        ibm/fused/box_force     (P B, 3) box-local force density of the P boxes (zero between steps)
        ibm/fused/overflow      (1,) int32 sticky box-overflow flag

Files are written under a temporary name in the same directory, flushed to disk and renamed
(``os.replace``): a killed run never leaves a truncated checkpoint under the final name.
"""
from __future__ import annotations

import json
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from .io.atomic import atomic_path
from .scene import Scene, scene_from_dict

FORMAT = "softmigration-checkpoint"
VERSION = 1
#: scene sections a restart may change (how long to run, what to write, where); the others define
#: the physics and must equal the checkpoint's
RESTART_FREE_SECTIONS = ("meta", "run", "output", "device")


@dataclass
class Checkpoint:
    """A checkpoint read back: ``scene`` (validated :class:`Scene`), ``solver`` ("bead" | "lbm"),
    ``step`` (int), ``time`` (float, scene units), ``arrays`` (name -> numpy array, see the module
    docstring), ``attrs`` (the root attributes), ``path``."""

    scene: Scene
    solver: str
    step: int
    time: float
    arrays: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)
    path: Path | None = None


def write_checkpoint(path, scene: Scene, step: int, time: float, arrays: dict, device: str = "") -> Path:
    """Write a checkpoint of ``arrays`` (name -> numpy array) at ``step``/``time`` of ``scene`` to
    ``path`` atomically. Returns the path."""
    path = Path(path)

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = np.int64(VERSION)
            f.attrs["solver"] = scene.solver.kind
            f.attrs["step"] = np.int64(step)
            f.attrs["time"] = np.float64(time)
            f.attrs["device"] = str(device)
            f.attrs["created"] = _time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime())
            g = f.create_group("scene")
            g.attrs["input"] = json.dumps(scene.model_dump(mode="json"), sort_keys=True)
            g.attrs["resolved"] = json.dumps(scene.resolved(), sort_keys=True)
            st = f.create_group("state")
            for name, arr in arrays.items():
                st.create_dataset(name, data=np.ascontiguousarray(arr))
    return path


def read_checkpoint(path) -> Checkpoint:
    """Read a checkpoint written by :func:`write_checkpoint`. Raises ValueError (path named) for a
    file that is not a checkpoint, or of another format version."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        fmt, ver = f.attrs.get("format"), f.attrs.get("version")
        if fmt != FORMAT:
            raise ValueError(f"{path}: not a softmigration checkpoint (format attribute {fmt!r})")
        if int(ver) != VERSION:
            raise ValueError(f"{path}: checkpoint format version {int(ver)}, this code reads version {VERSION}")
        scene = scene_from_dict(json.loads(f["scene"].attrs["input"]))
        arrays = {}
        f["state"].visititems(lambda name, obj: arrays.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset)
                              else None)
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
    return Checkpoint(scene=scene, solver=str(attrs["solver"]), step=int(attrs["step"]), time=float(attrs["time"]),
                      arrays=arrays, attrs=attrs, path=path)


def restart_mismatch(checkpoint_scene: Scene, scene: Scene) -> list[str]:
    """The scene sections (other than :data:`RESTART_FREE_SECTIONS`) in which ``scene`` differs from
    the checkpoint's: a restart with such a scene would not continue the same physics."""
    a, b = checkpoint_scene.model_dump(mode="json"), scene.model_dump(mode="json")
    return sorted(k for k in set(a) | set(b) if k not in RESTART_FREE_SECTIONS and a.get(k) != b.get(k))
