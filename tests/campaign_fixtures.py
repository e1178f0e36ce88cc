"""Helpers for tests/test_campaign.py: measure functions that simulate nothing and are deterministic
functions of the scene, and small bead scenes and campaign files written to a temporary directory.

Importable as ``campaign_fixtures`` (pytest puts tests/ on sys.path; subprocesses get it through
PYTHONPATH); a campaign may name them once they are plugins (:data:`PLUGINS`). Every measure appends one line ``<run_dir name>`` to ``<output>/executions.log`` when
it starts (one ``os.write`` with O_APPEND: safe across processes), so tests can count executions.
``CAMPAIGN_FIXTURE_SLEEP`` (seconds, environment) makes each measure sleep before it returns.
``measure_h5`` also writes ``run.h5`` (h5py); ``CAMPAIGN_FIXTURE_FULL_DISK`` (environment: a
substring of run directory names) makes it write half of that file and raise
``OSError(ENOSPC)`` in those runs, as a full disk does.
"""
from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path

import numpy as np

COUNTER = "executions.log"

#: the fixture hooks, as plugins: campaigns name only registered code (validation.campaigns.hooks),
#: so the tests register these (load_campaign(plugins=...) or SOFTMIGRATION_PLUGINS)
PLUGINS = ("campaign_fixtures:measure_ok", "campaign_fixtures:measure_failing",
           "campaign_fixtures:measure_bad_result", "campaign_fixtures:measure_h5",
           "campaign_fixtures:report_ok", "campaign_fixtures:report_failing")
FULL_DISK = "CAMPAIGN_FIXTURE_FULL_DISK"

#: units of the fixture measures' fields, as a measure module declares them (validation.running.units);
#: ``value`` (x_c F_g + steps / d, of no one unit) is left undeclared
UNITS = {"x_c": "L", "F_g": "F", "steps": "1", "kind": "1", "moved": "1", "extra": "F"}


def _count(run_dir: Path) -> None:
    fd = os.open(run_dir.parents[1] / COUNTER, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (run_dir.name + "\n").encode())
    finally:
        os.close(fd)


def measure_ok(scene: dict, run_dir: Path, device: str) -> dict:
    """x_c, F_g, steps, d and value = x_c * F_g + steps / d; writes a partial file first and a
    complete one last (a killed run leaves the partial one behind; it names the process that ran it)."""
    _count(run_dir)
    (run_dir / "partial.txt").write_text("started\n")
    x_c = float(scene["particle"]["center"][0])
    F_g = float(scene.get("external_force", {}).get("F_g", 0.0))
    steps = int(scene["run"]["steps"])
    d = float(scene.get("domain", {}).get("d", 60.0))
    time.sleep(float(os.environ.get("CAMPAIGN_FIXTURE_SLEEP", "0")))
    (run_dir / "partial.txt").unlink()
    (run_dir / "measured.json").write_text(json.dumps({"x_c": x_c, "pid": os.getpid()}))
    return {"x_c": x_c, "F_g": F_g, "steps": steps, "value": x_c * F_g + steps / d,
            "kind": scene["particle"]["kind"], "moved": x_c != 0.0}


def measure_h5(scene: dict, run_dir: Path, device: str) -> dict:
    """measure_ok, and ``run_dir/run.h5`` with x_c, F_g and 1000 float64 samples written with h5py
    (two datasets); in a run whose directory name contains ``$CAMPAIGN_FIXTURE_FULL_DISK`` the
    second dataset is cut off: half of run.h5 is on disk, then ``OSError(ENOSPC)`` (no file name,
    as HDF5's file driver reports it)."""
    import h5py  # lazy: only this fixture needs it

    out = measure_ok(scene, run_dir, device)
    full = os.environ.get(FULL_DISK)
    with h5py.File(run_dir / "run.h5", "w") as f:
        f.create_dataset("xc_fg", data=np.array([out["x_c"], out["F_g"]]))
        f.flush()
        if full and full in run_dir.name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        f.create_dataset("samples", data=np.linspace(0.0, out["x_c"], 1000))
    return out


def measure_failing(scene: dict, run_dir: Path, device: str) -> dict:
    """measure_ok, except that F_g < 0 raises ``ValueError("negative force ...")``; runs with
    F_g > 0 also report ``extra`` (so the union of the result fields is tested)."""
    F_g = float(scene.get("external_force", {}).get("F_g", 0.0))
    if F_g < 0:
        _count(run_dir)
        raise ValueError(f"negative force not supported here: F_g = {F_g}")
    out = measure_ok(scene, run_dir, device)
    out["extra"] = 2.0 * F_g
    return out


def estimate(scene: dict, device: str) -> float:
    """Seconds: 1 ms per step."""
    return 1e-3 * scene["run"]["steps"]


# --------------------------------------------------------------------------------------------------
BEAD_SCENE = """\
device = "cpu"
[meta]
name = "{name}"
[domain]
walls = "two"
d = {d}
[flow]
kind = "poiseuille"
u0 = 0.05
[particle]
kind = "ring"
center = [0.0, 0.0, 0.0]
[external_force]
F_g = -0.1
[solver]
kind = "bead"
dt = 0.1
[run]
steps = {steps}
"""


def write_bead_scene(path: Path, name: str = "ring", d: float = 60.0, steps: int = 100) -> Path:
    """A small valid bead scene: heavy ring polymer (radius 6.4) between walls at x = +-d."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(BEAD_SCENE.format(name=name, d=d, steps=steps))
    return path


def write_campaign(directory: Path, body: str, measure: str = "campaign_fixtures:measure_ok",
                   name: str = "camp", extra: str = "", filename: str = "campaign.toml",
                   base: Path | None = None) -> Path:
    """``directory/campaign.toml`` with a [campaign] table (base ``base``, or ``scenes/ring.toml``,
    which is written too; output ``<directory>/out``) followed by ``body``."""
    directory = Path(directory)
    if base is None:
        write_bead_scene(directory / "scenes" / "ring.toml")
        base = "scenes/ring.toml"
    else:
        base = Path(base).as_posix()
    head = (f'[campaign]\nname = "{name}"\nmeasure = "{measure}"\nbase = "{base}"\n'
            f'output = "{(directory / "out").as_posix()}"\n{extra}\n')
    path = directory / filename
    path.write_text(head + body)
    return path


def executions(output_dir: Path) -> list[str]:
    """The run_dir names in the executions log, one per measure call (empty if none ran)."""
    p = Path(output_dir) / COUNTER
    return p.read_text().split() if p.exists() else []


def comparable(rows: list[dict]) -> list[dict]:
    """Table rows without the columns that legitimately differ between two executions (wall time),
    NaN as None so that rows compare equal."""
    return [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()
             if k != "wall_seconds"} for r in rows]


def measure_bad_result(scene: dict, run_dir: Path, device: str) -> dict:
    """Returns a list where a scalar is required (the run must be recorded as failed)."""
    _count(run_dir)
    return {"x_c": [1.0, 2.0]}


def report_ok(campaign, result, device) -> dict:
    """A ``[campaign] report`` hook: writes ``report.txt`` (labels of the ok runs) in the output."""
    ok = [r["label"] for r in result.rows if r["status"] == "ok"]
    (Path(result.output_dir) / "report.txt").write_text("\n".join(ok) + "\n")
    return {"n_ok": len(ok), "device": device, "sweep": list(campaign.sweep),
            "options": campaign.report_options}


def report_failing(campaign, result, device) -> dict:
    raise RuntimeError("the report broke")
