"""Campaigns: one TOML file sweeps scene keys into many runs, executes them with a pluggable
measurement function, resumes after an interruption, and collects one results table.

A campaign file (format: ``docs/campaigns.md``) names a base scene, per-device profiles, optional
variants and a sweep. :func:`load_campaign` validates the file (every problem at once, each naming
its key and value, :class:`CampaignError`); :meth:`Campaign.expand` builds one :class:`RunSpec` per
(variant, sweep point) and validates every expanded scene with
:func:`validation.scene.scene_from_dict` before anything runs (all problems of all runs at once,
:class:`~validation.scene.SceneError`); :func:`run_campaign` executes the runs that have no
``result.json`` yet through an :class:`Executor` and writes the table (``campaign.csv``,
``campaign.h5``, ``campaign.json``).

Override order, for every run: base scene -> campaign profile (by device kind) -> variant overrides
-> variant profile -> sweep point; derived keys (:data:`DERIVED_KEYS`) of any layer are applied
after every plain key, in that same layer order, so they see the final domain.

Measurement contract: ``measure(scene: dict, run_dir: pathlib.Path, device: str) -> dict`` of flat
scalars (str, int, float, bool), optionally ``estimate(scene: dict, device: str) -> float`` seconds
in the same module.

Neither Warp, h5py nor the scene schema is imported at module import time: worker processes only
import what the measure needs (``device="auto"`` imports Warp when it is resolved).
"""
from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import hashlib
import importlib
import io
import itertools
import json
import math
import os
import platform
import re
import shutil
import socket
import sys
import time
import tomllib
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, Callable, Iterator, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

NAME_PATTERN = r"^[A-Za-z0-9_.-]+$"
RESULT_FILE = "result.json"
#: table columns that precede the sweep keys and follow the result fields
LEADING_COLUMNS = ("run_id", "label", "variant")
TRAILING_COLUMNS = ("wall_seconds", "device", "status", "error")
RESERVED_FIELDS = frozenset(LEADING_COLUMNS + TRAILING_COLUMNS)
DEVICE_KINDS = ("cpu", "cuda")
MAX_LABEL_IN_PATH = 120  # characters of the label in a run directory's name (the id keeps it unique)


# --------------------------------------------------------------------------------------------------
class CampaignError(ValueError):
    """A campaign file (or a campaign argument) is invalid. Raised before any run starts.

    Attributes
    ----------
    problems : list[tuple[str, Any, str]]
        ``(dotted key, offending value, reason)`` for every problem found.
    """

    def __init__(self, problems: list[tuple[str, Any, str]], source: str = "campaign"):
        self.problems = problems
        self.source = source
        lines = [f"{source}: {len(problems)} problem(s)"]
        lines += [f"  {key} = {value!r}: {reason}" for key, value, reason in problems]
        super().__init__("\n".join(lines))


class ExecutorUnavailable(CampaignError):
    """The requested executor cannot be used here (e.g. dask.distributed is not installed)."""


# --------------------------------------------------------------------------------------------------
# derived keys: sweep (or override) keys that are not scene paths; applied after every plain key
def _x_over_d(scene: dict, value) -> None:
    """``x_over_d``: particle.center[0] = value * domain.d (domain.d's default when absent)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"must be a number, got {type(value).__name__}")
    particle = scene.get("particle")
    if not isinstance(particle, dict):
        raise ValueError("the scene has no [particle] table")
    domain = scene.get("domain", {})
    if "d" in domain:
        d = domain["d"]
    else:
        from .scene import Domain

        d = Domain.model_fields["d"].default
    if isinstance(d, bool) or not isinstance(d, (int, float)):
        raise ValueError(f"domain.d = {d!r} is not a number")
    center = list(particle.get("center", [0.0, 0.0, 0.0]))
    if not center:
        raise ValueError("particle.center is empty")
    center[0] = float(value) * float(d)
    particle["center"] = center


def _force_sign(scene: dict, value) -> None:
    """``force_sign``: external_force.F_g = value * |F_g| with value -1 or +1 (F_g must be set)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value not in (-1, 1):
        raise ValueError("must be -1 or 1")
    ef = scene.get("external_force")
    if not isinstance(ef, dict) or isinstance(ef.get("F_g"), bool) or not isinstance(ef.get("F_g"), (int, float)):
        raise ValueError("needs a numeric external_force.F_g in the scene (the magnitude)")
    ef["F_g"] = float(value) * abs(float(ef["F_g"]))


def _scale(scene: dict, value) -> None:
    """``scale``: the LBM scene at s times the resolution, same physics
    (:func:`validation.scaling.scale_scene`)."""
    from .scaling import scale_scene

    scale_scene(scene, value)


def _repeat(scene: dict, value) -> None:
    """``repeat``: an index (int >= 0) that changes nothing in the scene: identical runs, for the
    spread of wall times."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError("must be an integer >= 0")


#: the one registry of derived keys: name -> function(scene_dict, value) -> None (edits in place);
#: applied after every plain key, layer by layer (x_over_d and scale commute: x_c / d is kept)
DERIVED_KEYS: dict[str, Callable[[dict, Any], None]] = {
    "x_over_d": _x_over_d,
    "force_sign": _force_sign,
    "scale": _scale,
    "repeat": _repeat,
}


# --------------------------------------------------------------------------------------------------
# the campaign file's schema (pydantic); semantic checks follow in load_campaign
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _CampaignSection(_Strict):
    name: Annotated[str, Field(min_length=1, pattern=NAME_PATTERN)]
    description: str = ""
    measure: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_]*$")]
    base: str | None = None
    output: Annotated[str, Field(min_length=1)] = "out/campaigns/{name}"
    report: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_]*$")] | None = None


class _Profiles(_Strict):
    cpu: dict[str, Any] = {}
    cuda: dict[str, Any] = {}


class _Variant(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True)  # extras: the overrides
    name: Annotated[str, Field(min_length=1, pattern=NAME_PATTERN)]
    base: str | None = None
    profile: _Profiles = _Profiles()


class _Sweep(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True)  # extras: the swept keys
    mode: Literal["product", "zip"] = "product"


class _CampaignFile(_Strict):
    campaign: _CampaignSection
    profile: _Profiles = _Profiles()
    variant: list[_Variant] = []
    sweep: _Sweep = _Sweep()
    report: dict[str, Any] = {}  # free-form options of the report hook (Campaign.report_options)


# --------------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Variant:
    """One ``[[variant]]`` (or the implicit one, name ``""``, when the file has none)."""

    name: str
    base: Path
    base_scene: dict
    overrides: dict[str, Any]
    profile: dict[str, dict[str, Any]]  # "cpu"/"cuda" -> flat overrides


@dataclasses.dataclass
class RunSpec:
    """One run of a campaign: everything a worker needs (picklable).

    ``scene`` is the fully expanded scene dict (validated), ``sweep`` the sweep values of this run
    (sweep key -> value, file order), ``run_dir`` an absolute path ``<output>/runs/<label>-<id8>``.
    """

    index: int
    run_id: str
    label: str
    variant: str
    sweep: dict[str, Any]
    scene: dict
    run_dir: Path
    measure: str
    device: str

    def summary(self, output_dir: Path | None = None) -> dict:
        """JSON-serialisable description (``run_dir`` relative to ``output_dir`` when given)."""
        run_dir = self.run_dir.relative_to(output_dir) if output_dir else self.run_dir
        return {"index": self.index, "run_id": self.run_id, "label": self.label,
                "variant": self.variant, "sweep": self.sweep, "run_dir": str(run_dir),
                "scene": self.scene}


@dataclasses.dataclass
class CampaignResult:
    """What :func:`run_campaign` returns. ``rows`` equals :func:`load_table` of ``output_dir``;
    ``n_done`` runs executed now, ``n_skipped`` runs that already had a ``result.json`` (ok, or
    failed without ``retry_failed``), ``n_failed`` rows of the table whose status is "failed";
    ``device`` the resolved device; ``report`` what the campaign's report hook returned (None
    without one), ``report_error`` its error message ("" if it did not fail)."""

    output_dir: Path
    rows: list[dict]
    n_done: int
    n_skipped: int
    n_failed: int
    wall_seconds: float
    device: str = "cpu"
    report: Any = None
    report_error: str = ""


# --------------------------------------------------------------------------------------------------
def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested tables to dotted keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``); lists are values."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value:
            out.update(_flatten(value, path))
        else:
            out[path] = value
    return out


def _key_problem(key: str) -> str | None:
    """Why ``key`` is neither a derived key nor a well-formed dotted scene path (None if fine)."""
    parts = key.split(".")
    if len(parts) == 1:
        if key in DERIVED_KEYS:
            return None
        return (f"unknown derived key (derived keys: {', '.join(sorted(DERIVED_KEYS))}; "
                "scene keys are dotted paths such as 'domain.d')")
    if any(p == "" for p in parts):
        return "empty component in the dotted path"
    if parts[0].isdigit():
        return "a dotted path starts with a scene table, not a list index"
    return None


class _PathError(ValueError):
    pass


def set_path(tree: dict, path: str, value: Any) -> None:
    """Set ``path`` (dotted; an all-digit component indexes a list) in ``tree`` to a copy of
    ``value``, creating missing tables. Raises ``ValueError`` when the path cannot be followed."""
    parts = path.split(".")
    node: Any = tree
    for i, part in enumerate(parts):
        where = ".".join(parts[:i]) or "(scene)"
        if isinstance(node, list):
            if not part.isdigit():
                raise _PathError(f"{where} is a list; {part!r} is not an index")
            key: Any = int(part)
            if key >= len(node):
                raise _PathError(f"index {key} out of range: {where} has {len(node)} element(s)")
        elif isinstance(node, dict):
            key = part
        else:
            raise _PathError(f"{where} = {node!r} is neither a table nor a list")
        if i == len(parts) - 1:
            node[key] = copy.deepcopy(value)
            return
        if isinstance(node, dict) and key not in node:
            if parts[i + 1].isdigit():
                raise _PathError(f"{'.'.join(parts[:i + 1])} is not in the scene; set the whole list first")
            node[key] = {}
        node = node[key]


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ",".join(_format_value(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value)


def _short_names(keys: list[str]) -> dict[str, str]:
    """Label names of the sweep keys: from the last non-index component on (``F_g``,
    ``center.0``); the full keys if two short names collide."""
    short = {}
    for key in keys:
        parts = key.split(".")
        i = len(parts) - 1
        while i > 0 and parts[i].isdigit():
            i -= 1
        short[key] = ".".join(parts[i:])
    if len(set(short.values())) < len(short):
        return {k: k for k in keys}
    return short


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.,=+-]", "_", text)


def canonical_json(obj: Any) -> str:
    """The JSON text that identifies ``obj`` (sorted keys, no spaces): what run ids are hashed from."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def device_kind(device: str) -> str:
    """``"cpu"`` or ``"cuda"`` for a resolved device string."""
    return "cpu" if device == "cpu" else "cuda"


def resolve_device(device: str = "auto") -> str:
    """``"auto"`` -> ``"cuda:0"`` when Warp sees a GPU, else ``"cpu"`` (imports Warp lazily);
    ``"cuda"`` -> ``"cuda:0"``; ``"cpu"`` and ``"cuda:N"`` unchanged."""
    if device == "auto":
        import warp as wp

        wp.init()
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if device == "cuda":
        return "cuda:0"
    if device == "cpu" or re.fullmatch(r"cuda:\d+", device or ""):
        return device
    raise CampaignError([("device", device, "expected auto, cpu, cuda or cuda:N")], "device")


def _import_measure(spec: str) -> tuple[Any, Callable]:
    module_name, _, func_name = spec.partition(":")
    module = importlib.import_module(module_name)
    func = getattr(module, func_name)
    if not callable(func):
        raise TypeError(f"{spec} is not callable")
    return module, func


# --------------------------------------------------------------------------------------------------
class Campaign:
    """A validated campaign file, not yet run. Build it with :func:`load_campaign`.

    Attributes: ``path`` (the campaign file), ``name``, ``description``, ``measure``
    ("module:function"), ``report`` ("module:function" or None), ``report_options`` (the file's
    free-form ``[report]`` table, for the hook), ``output`` (template, ``{name}``
    replaced), ``profile`` ("cpu"/"cuda" -> flat overrides), ``variants`` (list of
    :class:`Variant`; one implicit variant named "" when the file has none), ``sweep_mode``,
    ``sweep`` (key -> list of values, file order).
    """

    def __init__(self, path: Path, name: str, description: str, measure: str, output: str,
                 base: Path | None, base_scene: dict | None, profile: dict, variants: list[Variant],
                 has_variants: bool, sweep_mode: str, sweep: dict[str, list], report: str | None = None,
                 report_options: dict | None = None, profile_sweep: dict | None = None):
        self.path = path
        #: device kind -> {sweep key: values} replacing [sweep]'s values on that kind of device
        self.profile_sweep = {k: dict(v) for k, v in (profile_sweep or {}).items()}
        self.report = report
        self.report_options = dict(report_options or {})
        self.name = name
        self.description = description
        self.measure = measure
        self.output = output
        self.base = base
        self.base_scene = base_scene
        self.profile = profile
        self.variants = variants
        self.has_variants = has_variants
        self.sweep_mode = sweep_mode
        self.sweep = sweep

    # ----------------------------------------------------------------------------------------------
    def output_dir(self, output: str | Path | None = None) -> Path:
        """The output directory (absolute): ``output`` if given, else the file's ``output`` with
        ``{name}`` replaced; relative paths are relative to the current working directory."""
        out = Path(output) if output is not None else Path(self.output.replace("{name}", self.name))
        return (Path.cwd() / out).resolve() if not out.is_absolute() else out

    def sweep_for(self, kind: str | None = None) -> dict[str, list]:
        """The swept values on a device kind ("cpu"/"cuda"): [sweep] with that kind's
        ``[profile.<kind>.sweep]`` values in place; None: [sweep] as written."""
        return {**self.sweep, **(self.profile_sweep.get(kind, {}) if kind else {})}

    def points(self, kind: str | None = None) -> list[dict[str, Any]]:
        """The sweep points (key -> value, file order of the keys), in sweep order: product with the
        first key varying slowest, or zip. No sweep: one empty point. ``kind``: the device kind
        whose per-device sweep values apply (:meth:`sweep_for`)."""
        sweep = self.sweep_for(kind)
        keys = list(sweep)
        if not keys:
            return [{}]
        if self.sweep_mode == "zip":
            rows = zip(*(sweep[k] for k in keys))
        else:
            rows = itertools.product(*(sweep[k] for k in keys))
        return [dict(zip(keys, row)) for row in rows]

    def _expand_scene(self, variant: Variant, kind: str, point: dict) -> tuple[dict, list]:
        scene = copy.deepcopy(variant.base_scene)
        layers = [self.profile.get(kind, {}), variant.overrides, variant.profile.get(kind, {}), point]
        problems, derived = [], []
        for layer in layers:
            for key, value in layer.items():
                if "." not in key:
                    derived.append((key, value))
                    continue
                try:
                    set_path(scene, key, value)
                except _PathError as exc:
                    problems.append((key, value, str(exc)))
        for key, value in derived:
            try:
                DERIVED_KEYS[key](scene, value)
            except (KeyError, ValueError, TypeError, IndexError) as exc:
                problems.append((key, value, f"derived key: {exc}"))
        return scene, problems

    def expand(self, device: str = "auto", output: str | Path | None = None) -> list[RunSpec]:
        """One :class:`RunSpec` per (variant, sweep point), variant-major, in sweep order.

        Every expanded scene is validated (:func:`validation.scene.scene_from_dict`); all problems
        of all runs are raised at once as one :class:`~validation.scene.SceneError` whose keys read
        ``"<label>: <dotted key>"``. Nothing is written.
        """
        from .scene import SceneError, scene_from_dict

        device = resolve_device(device)
        kind = device_kind(device)
        out = self.output_dir(output)
        short = _short_names(list(self.sweep))
        specs: list[RunSpec] = []
        problems: list[tuple[str, Any, str]] = []
        n_bad = 0
        for variant in self.variants:
            for point in self.points(kind):
                parts = ([variant.name] if variant.name else [])
                parts += [f"{short[k]}={_format_value(v)}" for k, v in point.items()]
                label = _safe("-".join(parts) or self.name)
                scene, errs = self._expand_scene(variant, kind, point)
                try:
                    scene_from_dict(scene, source=label)
                except SceneError as exc:
                    errs = errs + exc.problems
                if errs:
                    n_bad += 1
                    problems += [(f"{label}: {k}", v, r) for k, v, r in errs]
                ident = {"scene": scene, "measure": self.measure, "device": kind}
                if "repeat" in point:  # identical scenes, distinct runs (timing repeats)
                    ident["repeat"] = point["repeat"]
                run_id = hashlib.sha1(canonical_json(ident).encode()).hexdigest()[:16]
                specs.append(RunSpec(index=len(specs), run_id=run_id, label=label,
                                     variant=variant.name, sweep=dict(point), scene=scene,
                                     run_dir=out / "runs" / f"{label[:MAX_LABEL_IN_PATH]}-{run_id[:8]}",
                                     measure=self.measure, device=device))
        if problems:
            raise SceneError(problems, f"{self.path}: {n_bad} of {len(specs)} run(s) invalid")
        seen: dict[str, str] = {}
        dups = []
        for s in specs:
            if s.run_id in seen:
                dups.append(("sweep" if not self.has_variants else "variant", s.label,
                             f"expands to the same scene as run {seen[s.run_id]!r} (run_id {s.run_id})"))
            seen.setdefault(s.run_id, s.label)
        if dups:
            raise CampaignError(dups, str(self.path))
        return specs

    def to_dict(self) -> dict:
        """The resolved campaign, base scenes inlined (JSON-serialisable)."""
        return {
            "source": str(self.path), "name": self.name, "description": self.description,
            "measure": self.measure, "report": self.report, "report_options": self.report_options,
            "output": self.output,
            "base": ({"path": str(self.base), "scene": self.base_scene} if self.base else None),
            "profile": self.profile, "profile_sweep": self.profile_sweep,
            "variants": [{"name": v.name, "base": {"path": str(v.base), "scene": v.base_scene},
                          "overrides": v.overrides, "profile": v.profile} for v in self.variants],
            "sweep": {"mode": self.sweep_mode, "keys": self.sweep},
        }


# --------------------------------------------------------------------------------------------------
def pydantic_problems(exc: ValidationError, prefix: str = "") -> list[tuple[str, Any, str]]:
    """``(dotted key, offending value, reason)`` for every error of a pydantic ValidationError; keys
    under ``prefix`` (a table name) when given, ``"(file)"`` for an error of the whole document."""
    out = []
    for e in exc.errors():
        key = ".".join(str(x) for x in e["loc"])
        key = f"{prefix}.{key}" if prefix and key else (key or prefix or "(file)")
        out.append((key, None if e["type"] == "missing" else e.get("input"), e["msg"]))
    return out


def _read_base(path: Path, key: str, problems: list) -> dict | None:
    if not path.is_file():
        problems.append((key, str(path), "base scene file not found"))
        return None
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        problems.append((key, str(path), f"base scene is not valid TOML: {exc}"))
        return None


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign TOML file (schema, keys, sweep shape, measure importable, base
    scenes readable). Raises :class:`CampaignError` with every problem. Scenes are expanded and
    validated later, by :meth:`Campaign.expand`."""
    path = Path(path).resolve()
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CampaignError([("(file)", src, "campaign file not found")], src) from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError([("(file)", src, f"not valid TOML: {exc}")], src) from None
    try:
        model = _CampaignFile.model_validate(raw)
    except ValidationError as exc:
        raise CampaignError(pydantic_problems(exc), src) from None

    problems: list[tuple[str, Any, str]] = []
    c = model.campaign
    try:
        _import_measure(c.measure)
    except Exception as exc:  # noqa: BLE001 - any import-time failure is a campaign problem
        problems.append(("campaign.measure", c.measure, f"cannot import: {type(exc).__name__}: {exc}"))
    if c.report is not None:
        try:
            _import_measure(c.report)
        except Exception as exc:  # noqa: BLE001
            problems.append(("campaign.report", c.report, f"cannot import: {type(exc).__name__}: {exc}"))

    def overrides(table: dict, where: str) -> dict[str, Any]:
        flat = _flatten(table)
        for key, value in flat.items():
            why = _key_problem(key)
            if why:
                problems.append((f"{where}.{key}" if where else key, value, why))
        return flat

    profile = {k: overrides(getattr(model.profile, k), f"profile.{k}") for k in DEVICE_KINDS}
    # [profile.<kind>.sweep]: per-device sweep values (a GPU can afford more points)
    profile_sweep: dict[str, dict[str, list]] = {}
    for k in DEVICE_KINDS:
        profile_sweep[k] = {key[len("sweep."):]: profile[k].pop(key) for key in list(profile[k])
                            if key.startswith("sweep.")}

    base = base_scene = None
    if c.base is not None:
        base = (path.parent / c.base).resolve()
        base_scene = _read_base(base, "campaign.base", problems)

    variants: list[Variant] = []
    names = [v.name for v in model.variant]
    for i, v in enumerate(model.variant):
        where = f"variant.{i}"
        if names.count(v.name) > 1 and names.index(v.name) < i:
            problems.append((f"{where}.name", v.name, "duplicate variant name"))
        if v.base is not None:
            vbase = (path.parent / v.base).resolve()
            vscene = _read_base(vbase, f"{where}.base", problems)
        elif base is None:
            problems.append(("campaign.base", None, f"required: variant {v.name!r} has no base either"))
            vbase, vscene = None, None
        else:
            vbase, vscene = base, base_scene
        vprofile = {k: overrides(getattr(v.profile, k), f"{where}.profile.{k}") for k in DEVICE_KINDS}
        variants.append(Variant(v.name, vbase, vscene, overrides(dict(v.model_extra or {}), where), vprofile))
    if not model.variant:
        if base is None:
            problems.append(("campaign.base", None, "required when the file has no [[variant]] with a base"))
        variants.append(Variant("", base, base_scene, {}, {k: {} for k in DEVICE_KINDS}))

    sweep: dict[str, list] = {}
    for key, values in _flatten(dict(model.sweep.model_extra or {})).items():
        why = _key_problem(key)
        if why:
            problems.append((f"sweep.{key}", values, why))
        elif not isinstance(values, list) or not values:
            problems.append((f"sweep.{key}", values, "a swept key takes a non-empty list of values"))
        else:
            sweep[key] = values
    if model.sweep.mode == "zip" and sweep:
        lengths = {k: len(v) for k, v in sweep.items()}
        if len(set(lengths.values())) > 1:
            for key, n in lengths.items():
                problems.append((f"sweep.{key}", sweep[key],
                                 "mode = 'zip' needs lists of one length; lengths are "
                                 + ", ".join(f"{k}: {m}" for k, m in lengths.items())))
    for k, sw in profile_sweep.items():
        for key, values in sw.items():
            if key not in sweep:
                problems.append((f"profile.{k}.sweep.{key}", values, "not a key of [sweep]"))
            elif not isinstance(values, list) or not values:
                problems.append((f"profile.{k}.sweep.{key}", values, "a swept key takes a non-empty list of values"))
        if model.sweep.mode == "zip" and sw and all(isinstance(v, list) for v in sw.values()):
            # zip: a per-device sweep replaces every zipped key, with lists of one length
            lens = {key: len(v) for key, v in sw.items()}
            missing = [key for key in sweep if key not in sw]
            if missing or len(set(lens.values())) > 1:
                for key, values in sw.items():
                    problems.append((f"profile.{k}.sweep.{key}", values,
                                     "with mode = 'zip' a per-device sweep gives every zipped key "
                                     f"({', '.join(sweep)}), lists of one length"))
    if problems:
        raise CampaignError(problems, src)
    return Campaign(path=path, name=c.name, description=c.description, measure=c.measure,
                    output=c.output, base=base, base_scene=base_scene, profile=profile,
                    variants=variants, has_variants=bool(model.variant), sweep_mode=model.sweep.mode,
                    sweep=sweep, report=c.report, report_options=model.report, profile_sweep=profile_sweep)


# --------------------------------------------------------------------------------------------------
# the worker side: one run, its result.json written by the process that ran it
def _write_json_atomic(path: Path, obj: Any) -> None:
    from .io.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def _check_result(result: Any, spec: RunSpec) -> dict:
    if not isinstance(result, dict):
        raise TypeError(f"measure returned {type(result).__name__}, expected a dict of scalars")
    out = {}
    for key, value in result.items():
        if not isinstance(key, str) or not key or "/" in key:
            raise ValueError(f"result field name {key!r}: a non-empty str without '/'")
        if key in RESERVED_FIELDS or key in spec.sweep:
            raise ValueError(f"result field {key!r} collides with a table column")
        if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
            value = value.item()  # numpy scalar
        if not isinstance(value, (str, bool, int, float)):
            raise TypeError(f"result field {key!r} = {value!r}: expected str, int, float or bool")
        out[key] = value
    return out


def _record(spec: RunSpec, **fields) -> dict:
    rec = {"run_id": spec.run_id, "label": spec.label, "variant": spec.variant, "index": spec.index,
           "sweep": spec.sweep, "measure": spec.measure, "result": {}, "wall_seconds": 0.0,
           "device": spec.device, "host": socket.gethostname(), "pid": os.getpid(),
           "status": "ok", "error": "", "traceback": "",
           "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    rec.update(fields)
    return rec


def _traceback_tail(limit_lines: int = 25, limit_chars: int = 4000) -> str:
    tail = "".join(traceback.format_exc().splitlines(keepends=True)[-limit_lines:])
    return tail[-limit_chars:]


def execute_run(spec: RunSpec) -> dict:
    """Run one spec in this process: wipe and recreate ``run_dir``, call the measure, write
    ``result.json`` atomically (status "ok", or "failed" with the error and a traceback tail), and
    return the record. Never raises for a failing measure."""
    run_dir = Path(spec.run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        _, measure = _import_measure(spec.measure)
        result = _check_result(measure(copy.deepcopy(spec.scene), run_dir, spec.device), spec)
        rec = _record(spec, result=result, wall_seconds=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
        rec = _record(spec, wall_seconds=time.perf_counter() - t0, status="failed",
                      error=f"{type(exc).__name__}: {exc}", traceback=_traceback_tail())
    _write_json_atomic(run_dir / RESULT_FILE, rec)
    return rec


def _failure(spec: RunSpec, exc: BaseException) -> dict:
    """Record (and write) a run whose worker died or whose task was lost."""
    rec = _record(spec, status="failed", error=f"worker failed: {type(exc).__name__}: {exc}",
                  traceback="".join(traceback.format_exception(exc))[-4000:])
    Path(spec.run_dir).mkdir(parents=True, exist_ok=True)
    _write_json_atomic(Path(spec.run_dir) / RESULT_FILE, rec)
    return rec


def read_result(spec: RunSpec) -> dict | None:
    """The record in ``spec.run_dir/result.json`` if it is complete and belongs to ``spec``."""
    try:
        rec = json.loads((Path(spec.run_dir) / RESULT_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("run_id") != spec.run_id:
        return None
    if rec.get("status") not in ("ok", "failed"):
        return None
    return rec


# --------------------------------------------------------------------------------------------------
# executors: one interface, one registry
class Executor:
    """Runs specs and yields their records (the dicts written to ``result.json``) as they complete.

    Subclasses implement :meth:`map_runs`; use as a context manager (``close`` releases workers).
    """

    name = "base"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler

    def map_runs(self, specs: list[RunSpec]) -> Iterator[dict]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalExecutor(Executor):
    """In this process, one run after the other."""

    name = "local"

    def map_runs(self, specs):
        for spec in specs:
            yield execute_run(spec)


class ProcessExecutor(Executor):
    """``workers`` processes (default ``os.cpu_count()``), multiprocessing *spawn* context (Warp
    must not be forked)."""

    name = "processes"

    def map_runs(self, specs):
        import concurrent.futures as cf
        import multiprocessing

        if not specs:
            return
        n = max(1, min(self.workers, len(specs)))
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = {pool.submit(execute_run, s): s for s in specs}
            for fut in cf.as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker died (BrokenProcessPool, ...)
                    yield _failure(futures[fut], exc)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """dask.distributed: the scheduler at ``scheduler`` ("tcp://host:port"), or a LocalCluster of
    ``workers`` processes with one thread each. One task per run. The measure's module must be
    importable on the workers."""

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        super().__init__(workers, scheduler)
        try:
            import distributed  # noqa: F401 - checked here, before anything is written
        except ImportError as exc:
            why = f"dask.distributed is not installed ({exc}): pip install .[distributed]"
            raise ExecutorUnavailable([("executor", "dask", why)], "executor") from None

    def map_runs(self, specs):
        from distributed import Client, LocalCluster, as_completed

        if not specs:
            return
        cluster = None
        if self.scheduler:
            client = Client(self.scheduler)
        else:
            cluster = LocalCluster(n_workers=max(1, min(self.workers, len(specs))), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            futures = {client.submit(execute_run, s, key=f"run-{s.run_id}", pure=False): s for s in specs}
            for fut in as_completed(list(futures)):
                try:
                    yield fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, lost task, ...
                    yield _failure(futures[fut], exc)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


#: the one registry of executors: name -> class taking (workers=, scheduler=)
EXECUTORS: dict[str, type[Executor]] = {
    "local": LocalExecutor,
    "processes": ProcessExecutor,
    "dask": DaskExecutor,
}


# --------------------------------------------------------------------------------------------------
# the table
_MISSING = object()


def _typed_column(values: list) -> tuple[str, list]:
    """(kind, values) with kind "int", "bool", "float" or "str"; missing -> NaN or ""."""
    present = [v for v in values if v is not _MISSING]
    complete = len(present) == len(values)
    if present and all(isinstance(v, bool) for v in present) and complete:
        return "bool", list(values)
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present) and complete:
        return "int", list(values)
    if all(isinstance(v, (int, float)) for v in present):  # bools count as numbers here
        return "float", [math.nan if v is _MISSING else float(v) for v in values]
    return "str", ["" if v is _MISSING else v if isinstance(v, str) else _format_cell(v) for v in values]


def _format_cell(value: Any) -> str:
    if isinstance(value, (list, dict)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def build_table(specs: list[RunSpec], records: dict[str, dict],
                sweep_keys: list[str]) -> tuple[list[str], dict[str, str], list[dict]]:
    """(columns, kinds, rows) of the results table, rows in spec order."""
    result_keys: list[str] = []
    for s in specs:
        for k in records.get(s.run_id, {}).get("result", {}):
            if k not in result_keys:
                result_keys.append(k)
    columns = list(LEADING_COLUMNS) + sweep_keys + result_keys + list(TRAILING_COLUMNS)
    raw: dict[str, list] = {c: [] for c in columns}
    for s in specs:
        rec = records.get(s.run_id)
        meta = {"run_id": s.run_id, "label": s.label, "variant": s.variant,
                "wall_seconds": rec["wall_seconds"] if rec else _MISSING,
                "device": rec["device"] if rec else s.device,
                "status": rec["status"] if rec else "missing",
                "error": rec["error"] if rec else ""}
        for c in LEADING_COLUMNS + TRAILING_COLUMNS:
            raw[c].append(meta[c])
        for k in sweep_keys:
            raw[k].append(s.sweep.get(k, _MISSING))
        res = rec.get("result", {}) if rec else {}
        for k in result_keys:
            raw[k].append(res.get(k, _MISSING))
    kinds, typed = {}, {}
    for c in columns:
        kinds[c], typed[c] = _typed_column(raw[c])
    rows = [{c: typed[c][i] for c in columns} for i in range(len(specs))]
    return columns, kinds, rows


def _csv_text(columns: list[str], kinds: dict[str, str], rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([("true" if row[c] else "false") if kinds[c] == "bool" else
                    repr(row[c]) if kinds[c] == "float" else row[c] for c in columns])
    return buf.getvalue()


def _write_h5(path: Path, columns: list[str], kinds: dict[str, str], rows: list[dict],
              campaign_json: str) -> None:
    import h5py
    import numpy as np

    from .io.atomic import atomic_path

    dtypes = {"int": np.int64, "float": np.float64, "bool": np.bool_}
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            g = f.create_group("table")
            g.attrs["columns"] = json.dumps(columns)
            g.attrs["n_rows"] = len(rows)
            for c in columns:
                values = [r[c] for r in rows]
                if kinds[c] == "str":
                    ds = g.create_dataset(c, data=np.array(values, dtype=object), dtype=h5py.string_dtype())
                else:
                    ds = g.create_dataset(c, data=np.array(values, dtype=dtypes[kinds[c]]))
                ds.attrs["kind"] = kinds[c]
            f.create_dataset("campaign", data=campaign_json, dtype=h5py.string_dtype())


def write_records(stem: str | Path, records: list[dict], meta: str = "{}") -> None:
    """Write a list of flat dicts (str/int/float/bool values; keys may differ between records) as
    ``<stem>.csv`` and ``<stem>.h5`` in the layout of the campaign table (columns in first-seen
    order, one typed dataset per column under ``table/``, missing numbers NaN, missing strings
    empty; ``meta``: a JSON string stored beside it), atomically. :func:`load_table` reads the
    ``.h5`` back."""
    from .io.atomic import write_text_atomic

    stem = Path(stem)
    columns: list[str] = []
    for r in records:
        columns += [k for k in r if k not in columns]
    kinds, cells = {}, {}
    for c in columns:
        kinds[c], cells[c] = _typed_column([r.get(c, _MISSING) for r in records])
    rows = [{c: cells[c][i] for c in columns} for i in range(len(records))]
    write_text_atomic(stem.with_suffix(".csv"), _csv_text(columns, kinds, rows))
    _write_h5(stem.with_suffix(".h5"), columns, kinds, rows, meta)


def load_table(output_dir: str | Path) -> list[dict]:
    """The results table of a campaign output directory (or of a ``campaign.h5`` path): a list of
    row dicts in table order, keys in column order; values are Python str, int, float (NaN where a
    run has no such field) or bool."""
    import h5py

    path = Path(output_dir)
    if path.is_dir():
        path = path / "campaign.h5"
    with h5py.File(path, "r") as f:
        g = f["table"]
        columns = json.loads(g.attrs["columns"])
        n = int(g.attrs["n_rows"])
        data = {}
        for c in columns:
            ds = g[c]
            kind = ds.attrs["kind"]
            if kind == "str":
                data[c] = [str(v) for v in ds.asstr()[()]] if n else []
            elif kind == "int":
                data[c] = [int(v) for v in ds[()]]
            elif kind == "bool":
                data[c] = [bool(v) for v in ds[()]]
            else:
                data[c] = [float(v) for v in ds[()]]
    return [{c: data[c][i] for c in columns} for i in range(n)]


# --------------------------------------------------------------------------------------------------
def _estimate(campaign: Campaign, specs: list[RunSpec]) -> list[float] | None:
    """Per-run estimates [s] from the measure module's ``estimate``, or None if it has none."""
    module, _ = _import_measure(campaign.measure)
    est = getattr(module, "estimate", None)
    if not callable(est):
        return None
    try:
        return [float(est(copy.deepcopy(s.scene), s.device)) for s in specs]
    except Exception as exc:  # noqa: BLE001 - an estimate is advice only
        print(f"estimate failed ({type(exc).__name__}: {exc}); no estimate", file=sys.stderr)
        return None


def _fmt_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.2f} h"


def _status(spec: RunSpec, retry_failed: bool) -> tuple[str, dict | None]:
    """("ok" | "failed" | "todo", record): what a start finds for this run."""
    rec = read_result(spec)
    if rec is None:
        return "todo", None
    if rec["status"] == "failed" and retry_failed:
        return "todo", rec
    return rec["status"], rec


def _cleanup_temporaries(output_dir: Path) -> None:
    """Remove hidden temporaries of the table files left by a killed campaign."""
    for p in output_dir.glob(".campaign.tmp-*"):
        if p.is_file():
            p.unlink()


def device_name(device: str) -> str:
    """A readable name of the device a campaign ran on: the GPU's name for CUDA, the CPU model
    (from /proc/cpuinfo where there is one) and its core count for the CPU."""
    if device_kind(device) == "cuda":
        import warp as wp

        return str(wp.get_device(device).name)
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({os.cpu_count()} cores)"


def _log_invocation(out: Path, **fields) -> None:
    """Append this invocation (device and its name, host, executor, counts, wall time, finish time)
    to ``<out>/history.json``: the record of where and how long each part of a campaign ran."""
    from .io.atomic import write_text_atomic

    path = out / "history.json"
    try:
        history = json.loads(path.read_text()) if path.exists() else []
    except (OSError, ValueError):
        history = []
    history.append({**fields, "device_name": device_name(fields["device"]), "host": socket.gethostname(),
                    "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    write_text_atomic(path, json.dumps(history, indent=2, default=str) + "\n")


GPU_WORKERS = 2
"""Worker processes that share one GPU by default (each with its own CUDA context). The comparison
campaign's runs are too small to fill an H100 one at a time: with 2 processes the 30 runs of
campaigns/comparison_quick.toml took 3.8 min instead of 4.8 min (same card, same call;
docs/performance.md)."""


def default_executor(kind: str, executor: str | None = None, workers: int | None = None,
                     scheduler: str | None = None) -> tuple[str, int | None]:
    """The executor name and worker count a campaign uses when they are not given.

    ``kind``: "cpu" or "cuda" (:func:`device_kind` of the resolved device). Executor: "dask" when a
    ``scheduler`` is given, else "processes". Workers: ``workers`` if given; on cuda
    :data:`GPU_WORKERS` processes share the one card (also for a dask LocalCluster); on the cpu None
    (the executor's own default, ``os.cpu_count()``); a remote dask scheduler keeps its workers."""
    if executor is None:
        executor = "dask" if scheduler else "processes"
    if workers is None and kind == "cuda" and executor != "local" and not scheduler:
        workers = GPU_WORKERS
    return executor, workers


def run_campaign(campaign_or_path: Campaign | str | Path, device: str = "auto", executor: str | None = None,
                 workers: int | None = None, scheduler: str | None = None, output: str | Path | None = None,
                 retry_failed: bool = False, progress: bool = True, report: bool = True) -> CampaignResult:
    """Expand, validate and run a campaign; skip runs already finished; write the table.

    Parameters
    ----------
    campaign_or_path : a :class:`Campaign` or the path of a campaign file.
    device : "auto" (cuda:0 when Warp sees a GPU, else cpu), "cpu", "cuda" or "cuda:N".
    executor : a name in :data:`EXECUTORS`; default "processes", "dask" when ``scheduler`` is given
        (:func:`default_executor`).
    workers : worker processes for "processes" and a dask LocalCluster (default: os.cpu_count() on
        the cpu, :data:`GPU_WORKERS` sharing the card on cuda).
    scheduler : dask scheduler address ("tcp://host:port"); None: a LocalCluster.
    output : output directory (default: the file's ``campaign.output``).
    retry_failed : rerun runs whose result.json has status "failed" (ok runs are never rerun).
    progress : show a tqdm bar over the runs (the per-run lines are printed either way).
    report : call the campaign's ``report`` hook, ``report(campaign, result, device)``, once the table is
        written (its failure is printed and recorded in ``result.report_error``, the table stays).

    Raises :class:`CampaignError` or :class:`~validation.scene.SceneError` before anything runs.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    campaign = campaign_or_path if isinstance(campaign_or_path, Campaign) else load_campaign(campaign_or_path)
    device = resolve_device(device)
    executor, workers = default_executor(device_kind(device), executor, workers, scheduler)
    if executor not in EXECUTORS:
        raise CampaignError([("executor", executor, f"unknown executor (known: {', '.join(EXECUTORS)})")],
                            "executor")
    if workers is not None and workers < 1:
        raise CampaignError([("workers", workers, "must be >= 1")], "workers")
    specs = campaign.expand(device, output)  # raises before anything is written
    ex = EXECUTORS[executor](workers=workers, scheduler=scheduler)  # checks only; starts nothing
    out = campaign.output_dir(output)
    out.mkdir(parents=True, exist_ok=True)
    _cleanup_temporaries(out)
    campaign_json = json.dumps({"campaign": campaign.to_dict(), "device": device,
                                "device_kind": device_kind(device),
                                "runs": [s.summary(out) for s in specs]}, indent=2, default=str) + "\n"
    from .io.atomic import write_text_atomic

    write_text_atomic(out / "campaign.json", campaign_json)

    records: dict[str, dict] = {}
    todo: list[RunSpec] = []
    n_skipped = 0
    for s in specs:
        state, rec = _status(s, retry_failed)
        if state == "todo":
            todo.append(s)
        else:
            records[s.run_id] = rec
            n_skipped += 1
    print(f"campaign {campaign.name}: {len(specs)} run(s) on {device}, {n_skipped} already done, "
          f"{len(todo)} to run ({executor}) -> {out}")
    est = _estimate(campaign, todo) if todo else None
    if est is not None:
        # workers on one GPU share it (2 gave 1.26x, not 2x): the estimate divides only over cpu workers
        shared = device_kind(device) == "cuda" and not scheduler
        n_par = 1 if executor == "local" or shared else min(workers or os.cpu_count() or 1, len(todo))
        print(f"estimated: {_fmt_seconds(sum(est))} of compute for {len(todo)} run(s)"
              + (f", about {_fmt_seconds(sum(est) / n_par)} on {n_par} workers" if n_par > 1 else "")
              + (f" ({workers} worker processes share the GPU)" if shared and executor != "local" else ""))

    n_done = 0
    if todo:
        with ex, tqdm(total=len(todo), unit="run", desc=campaign.name, disable=not progress,
                          dynamic_ncols=True) as bar:
            for rec in ex.map_runs(todo):
                records[rec["run_id"]] = rec
                n_done += 1
                line = (f"[{n_done}/{len(todo)}] {rec['label']}: {rec['status']} in "
                        f"{rec['wall_seconds']:.2f} s" + (f" ({rec['error']})" if rec["error"] else ""))
                if progress:
                    bar.write(line, file=sys.stdout)
                else:
                    print(line, flush=True)
                bar.update(1)

    columns, kinds, rows = build_table(specs, records, list(campaign.sweep))
    write_text_atomic(out / "campaign.csv", _csv_text(columns, kinds, rows))
    _write_h5(out / "campaign.h5", columns, kinds, rows, campaign_json)
    n_failed = sum(1 for r in rows if r["status"] != "ok")
    wall = time.perf_counter() - t0
    print(f"campaign {campaign.name}: {n_done} run(s) done, {n_skipped} skipped, {n_failed} failed "
          f"in {_fmt_seconds(wall)}; table {out / 'campaign.csv'}")
    _log_invocation(out, device=device, executor=executor, workers=workers, n_done=n_done,
                    n_skipped=n_skipped, n_failed=n_failed, wall_seconds=wall)
    result = CampaignResult(output_dir=out, rows=rows, n_done=n_done, n_skipped=n_skipped,
                            n_failed=n_failed, wall_seconds=wall, device=device)
    if report and campaign.report:
        try:
            _, hook = _import_measure(campaign.report)
            result.report = hook(campaign, result, device)
        except Exception as exc:  # noqa: BLE001 - the runs and the table are safe on disk
            result.report_error = f"{type(exc).__name__}: {exc}"
            print(f"report {campaign.report} failed: {result.report_error}\n{_traceback_tail()}",
                  file=sys.stderr)
    return result


# --------------------------------------------------------------------------------------------------
# command line
def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="campaign TOML file")
    p.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    p.add_argument("--executor", choices=list(EXECUTORS),
                   help="default: processes (dask with --scheduler)")
    p.add_argument("--workers", type=int,
                   help=f"worker processes (processes, dask LocalCluster); default: all cores on the cpu, "
                        f"{GPU_WORKERS} sharing the GPU on cuda")
    p.add_argument("--scheduler", help="dask scheduler address tcp://host:port (default: a LocalCluster)")
    p.add_argument("--out", help="output directory (default: the file's campaign.output)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs recorded as failed")
    p.add_argument("--dry-run", action="store_true", help="print the runs and the estimate; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="do not call the campaign's report hook")


def add_cli(subparsers) -> argparse.ArgumentParser:
    """Register ``campaign FILE [options]`` on an argparse subparsers object; the handler is set as
    ``func`` (``args.func(args)`` returns the exit code: 0 ok, 1 a run or the report failed,
    2 invalid campaign or scene)."""
    p = subparsers.add_parser("campaign", help="run a campaign: sweep scene keys, measure, tabulate",
                              description="Run (or, with --dry-run, list) the runs of a campaign file; "
                                          "finished runs are never recomputed.")
    _add_arguments(p)
    p.set_defaults(func=_cmd_campaign)
    return p


def _dry_run(args) -> int:
    campaign = load_campaign(args.file)
    device = resolve_device(args.device)
    specs = campaign.expand(device, args.out)
    states = [_status(s, args.retry_failed)[0] for s in specs]
    est = _estimate(campaign, specs)
    out = campaign.output_dir(args.out)
    width = max(len(s.label) for s in specs)
    print(f"campaign {campaign.name}: {len(specs)} run(s) on {device} -> {out}")
    print(f"{'#':>4}  {'label':<{width}}  {'run_id':<16}  {'state':<6}" + ("  estimate" if est else ""))
    for i, (s, st) in enumerate(zip(specs, states)):
        print(f"{i:>4}  {s.label:<{width}}  {s.run_id:<16}  {st:<6}"
              + (f"  {_fmt_seconds(est[i])}" if est else ""))
    n_todo = states.count("todo")
    print(f"{states.count('ok')} done, {states.count('failed')} failed, {n_todo} to run")
    if est is not None:
        print(f"estimated: {_fmt_seconds(sum(e for e, st in zip(est, states) if st == 'todo'))} of compute "
              f"for the {n_todo} run(s) to run ({_fmt_seconds(sum(est))} for all)")
    return 0


def _cmd_campaign(args) -> int:
    from .scene import SceneError

    try:
        if args.dry_run:
            return _dry_run(args)
        res = run_campaign(args.file, device=args.device, executor=args.executor, workers=args.workers,
                           scheduler=args.scheduler, output=args.out, retry_failed=args.retry_failed,
                           progress=not args.no_progress, report=not args.no_report)
    except (CampaignError, SceneError) as exc:
        print(exc, file=sys.stderr)
        return 2
    return 1 if res.n_failed or res.report_error else 0


def main(argv: list[str] | None = None) -> int:
    """``python -m validation.campaign FILE [options]``: the same as ``lbib campaign``."""
    p = argparse.ArgumentParser(prog="python -m validation.campaign", description="Run a campaign file.")
    _add_arguments(p)
    return _cmd_campaign(p.parse_args(argv))


if __name__ == "__main__":
    from validation.campaign import main as _main  # the importable module, not __main__ (pickling)

    sys.exit(_main())
