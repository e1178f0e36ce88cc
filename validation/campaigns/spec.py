"""What a campaign is: the campaign file's schema and its validation (:func:`load_campaign`), the
derived keys (:data:`DERIVED_KEYS`), the expansion into one :class:`RunSpec` per run
(:meth:`Campaign.expand`), and the errors raised before anything runs.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Callable, Iterable, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..running.devices import resolve_device
from ..running.problems import ProblemsError
from ..running.scaling import scale_scene
from ..running.scene import Domain, SceneError, resolve_paths, scene_from_dict
from . import hooks

NAME_PATTERN = r"^[A-Za-z0-9_.-]+$"
DEVICE_KINDS = ("cpu", "cuda")
MAX_LABEL_IN_PATH = 120  # characters of the label in a run directory's name (the id keeps it unique)


# --------------------------------------------------------------------------------------------------
class CampaignError(ProblemsError):
    """A campaign file (or a campaign argument) is invalid. Raised before any run starts
    (``problems``: ``(dotted key, offending value, reason)``)."""

    default_source = "campaign"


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
        if isinstance(scene.get("particles"), list):
            raise ValueError("the scene has several particles ([[particles]]): sweep 'particles.<i>.center' instead")
        raise ValueError("the scene has no [particle] table")
    domain = scene.get("domain", {})
    if "d" in domain:
        d = domain["d"]
    else:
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
    (:func:`validation.running.scaling.scale_scene`)."""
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
#: the unit of each derived key's value (validation.running.units): the table states it for a swept one
DERIVED_UNITS: dict[str, str] = {"x_over_d": "1", "force_sign": "1", "scale": "1", "repeat": "1"}


# --------------------------------------------------------------------------------------------------
# the campaign file's schema (pydantic); semantic checks follow in load_campaign
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _CampaignSection(_Strict):
    name: Annotated[str, Field(min_length=1, pattern=NAME_PATTERN)]
    description: str = ""
    measure: Annotated[str, Field(min_length=1)]  # a registered hook (validation.campaigns.hooks)
    base: str | None = None
    output: Annotated[str, Field(min_length=1)] = "out/campaigns/{name}"
    report: Annotated[str, Field(min_length=1)] | None = None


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
    (sweep key -> value, file order), ``overrides`` every key the campaign set on the base scene
    to make ``scene`` (campaign profile, variant overrides, variant profile, sweep point, merged in
    that order: dotted scene keys and derived keys), ``run_dir`` an absolute path
    ``<output>/runs/<label>-<id8>``.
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
    plugins: tuple[str, ...] = ()  # the campaign's plugins: the worker resolves ``measure`` with them
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)

    def summary(self, output_dir: Path | None = None) -> dict:
        """JSON-serialisable description (``run_dir`` relative to ``output_dir`` when given)."""
        run_dir = self.run_dir.relative_to(output_dir) if output_dir else self.run_dir
        return {"index": self.index, "run_id": self.run_id, "label": self.label,
                "variant": self.variant, "sweep": self.sweep, "overrides": self.overrides,
                "run_dir": str(run_dir), "scene": self.scene}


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


def campaign_device(device: str = "auto") -> str:
    """The device a campaign plans its runs for: :func:`validation.running.devices.resolve_device` without
    the check that this machine has the CUDA device (its runs may go to workers elsewhere);
    CampaignError on ``device`` for a name that is none of auto, cpu, cuda, cuda:N."""
    try:
        return resolve_device(device, check_available=False)
    except ValueError:
        raise CampaignError([("device", device, "expected auto, cpu, cuda or cuda:N")], "device") from None


def _several_particles_problem(measure: str, value: str, scene: dict | None,
                               where: str) -> tuple[str, Any, str] | None:
    """The problem ``("campaign.measure", value, reason)`` when ``scene`` (a scene dict, or None)
    holds several particles (``[[particles]]``) and the resolved ``measure`` reads one particle's
    trajectory (:func:`.hooks.reads_one_particle`); None otherwise. ``value``: the measure as the
    file wrote it; ``where``: the scene's name in the reason."""
    particles = (scene or {}).get("particles")
    if not isinstance(particles, list) or not hooks.reads_one_particle(measure):
        return None
    return ("campaign.measure", value,
            f"{measure} reads one particle's trajectory, and 'particles' of {where} holds {len(particles)} "
            "([[particles]]); measure a scene of one [particle]")


#: imports a "module:function" that load_campaign resolved (a Campaign's measure and report)
_import_measure = hooks.import_target


# --------------------------------------------------------------------------------------------------
class Campaign:
    """A validated campaign file, not yet run. Build it with :func:`load_campaign`.

    Attributes: ``path`` (the campaign file), ``name``, ``description``, ``measure``
    (the registered "module:function", :mod:`.hooks`), ``report`` (the same, or None),
    ``report_options`` (the file's free-form ``[report]`` table, for the hook), ``output``
    (template, ``{name}`` replaced), ``profile`` ("cpu"/"cuda" -> flat overrides), ``variants``
    (list of :class:`Variant`; one implicit variant named "" when the file has none),
    ``sweep_mode``, ``sweep`` (key -> list of values, file order), ``plugins`` (the
    "module:function" plugins that make a hook legal besides the registered ones, passed on to
    the workers).
    """

    def __init__(self, path: Path, name: str, description: str, measure: str, output: str,
                 base: Path | None, base_scene: dict | None, profile: dict, variants: list[Variant],
                 has_variants: bool, sweep_mode: str, sweep: dict[str, list], report: str | None = None,
                 report_options: dict | None = None, profile_sweep: dict | None = None,
                 plugins: tuple[str, ...] = (), overrides: dict | None = None):
        self.path = path
        self.plugins = tuple(plugins)
        #: the command line's ``--set`` overrides (dotted key -> value), applied last to every run
        self.overrides = dict(overrides or {})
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

    def layers(self, variant: Variant, kind: str, point: dict) -> list[dict[str, Any]]:
        """The override layers of one run, in the order they apply: campaign profile, variant
        overrides, variant profile (for device kind ``kind``), sweep point, the command line's
        ``--set`` (:attr:`overrides`: they change every run's scene, hence its run id and folder)."""
        return [self.profile.get(kind, {}), variant.overrides, variant.profile.get(kind, {}), point, self.overrides]

    def _expand_scene(self, variant: Variant, kind: str, point: dict) -> tuple[dict, list]:
        scene = copy.deepcopy(variant.base_scene)
        layers = self.layers(variant, kind, point)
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

        Every expanded scene is validated (:func:`validation.running.scene.scene_from_dict`); all problems
        of all runs are raised at once as one :class:`~validation.running.scene.SceneError` whose keys read
        ``"<label>: <dotted key>"``. Nothing is written.
        """
        self._check_hooks()
        device = campaign_device(device)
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
                ident = {"scene": scene, "measure": hooks.run_identity(self.measure), "device": kind}
                if "repeat" in point:  # identical scenes, distinct runs (timing repeats)
                    ident["repeat"] = point["repeat"]
                run_id = hashlib.sha1(canonical_json(ident).encode()).hexdigest()[:16]
                merged = {k: copy.deepcopy(v) for layer in self.layers(variant, kind, point) for k, v in layer.items()}
                specs.append(RunSpec(index=len(specs), run_id=run_id, label=label,
                                     variant=variant.name, sweep=dict(point), scene=scene,
                                     run_dir=out / "runs" / f"{label[:MAX_LABEL_IN_PATH]}-{run_id[:8]}",
                                     measure=self.measure, device=device, plugins=self.plugins,
                                     overrides=merged))
        several = [p for s in specs
                   if (p := _several_particles_problem(self.measure, self.measure, s.scene, f"run {s.label!r}"))]
        if several:  # the measure cannot read these runs: refused before their scenes' own problems
            raise CampaignError(several, str(self.path))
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

    def _check_hooks(self) -> None:
        """Refuse (:class:`CampaignError`) a measure or report that is not registered with this
        campaign's plugins (a Campaign built in Python, not by :func:`load_campaign`); a short name
        becomes its "module:function"."""
        problems = []
        for attr, kind in (("measure", "measure"), ("report", "report")):
            value = getattr(self, attr)
            if value is None:
                continue
            try:
                setattr(self, attr, hooks.resolve(kind, value, self.plugins))
            except hooks.HookError as exc:
                problems.append((f"campaign.{attr}", value, str(exc)))
        if problems:
            raise CampaignError(problems, str(self.path))

    def to_dict(self) -> dict:
        """The resolved campaign, base scenes inlined (JSON-serialisable)."""
        return {
            "source": str(self.path), "name": self.name, "description": self.description,
            "measure": self.measure, "report": self.report, "report_options": self.report_options,
            "plugins": list(self.plugins), "output": self.output,
            "base": ({"path": str(self.base), "scene": self.base_scene} if self.base else None),
            "profile": self.profile, "profile_sweep": self.profile_sweep,
            "variants": [{"name": v.name, "base": {"path": str(v.base), "scene": v.base_scene},
                          "overrides": v.overrides, "profile": v.profile} for v in self.variants],
            "sweep": {"mode": self.sweep_mode, "keys": self.sweep},
            "overrides": self.overrides,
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
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        problems.append((key, str(path), f"base scene is not valid TOML: {exc}"))
        return None

    return resolve_paths(data, path.parent)  # a relative particle.mesh: the base scene's directory


def _resolve_hooks(c: _CampaignSection, plugins: tuple[str, ...], problems: list) -> dict[str, str | None]:
    """The targets of the file's measure and report (:func:`.hooks.resolve`), each imported once;
    a refused or unimportable one is a problem naming its key and value."""
    targets: dict[str, str | None] = {}
    for kind in ("measure", "report"):
        value = getattr(c, kind)
        targets[kind] = None
        if value is None:
            continue
        try:
            targets[kind] = hooks.resolve(kind, value, plugins)
            hooks.import_target(targets[kind])
        except hooks.HookError as exc:
            problems.append((f"campaign.{kind}", value, str(exc)))
        except Exception as exc:  # noqa: BLE001 - any import-time failure is a campaign problem
            problems.append((f"campaign.{kind}", value, f"cannot import {targets[kind]}: {type(exc).__name__}: {exc}"))
    return targets


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of the command line's ``--set`` as (dotted key, value): VALUE is read as a TOML
    value (``0.5``, ``true``, ``[1, 2]``, ``"x"``), or kept as the bare string when it is not one
    (``float32``). Raises ValueError naming the text when there is no ``=`` or no key."""
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key:
        raise ValueError(f"--set takes KEY=VALUE (a dotted scene key), got {text!r}")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value


def load_campaign(path: str | Path, plugins: Iterable[str] = (), overrides: dict | None = None) -> Campaign:
    """Read and validate a campaign TOML file (schema, keys, sweep shape, measure and report
    registered and importable, base scenes readable). Raises :class:`CampaignError` with every
    problem. Scenes are expanded and validated later, by :meth:`Campaign.expand`.

    ``overrides``: dotted scene key -> value applied to every run after all of the file's layers
    (``lbib campaign FILE --set KEY=VALUE``); a swept key cannot be overridden (it would make the
    sweep's runs one scene).

    ``plugins``: "module:function" hooks that the file may name besides the registered ones
    (:mod:`.hooks`; ``--plugin``), with those of the environment variable ``SOFTMIGRATION_PLUGINS``."""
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

    plugins = (plugins,) if isinstance(plugins, str) else tuple(plugins)
    problems = hooks.plugin_problems(plugins) + hooks.plugin_problems(hooks.env_plugins(), hooks.PLUGINS_ENV)
    plugins = tuple(dict.fromkeys(plugins + hooks.env_plugins()))
    c = model.campaign
    targets = _resolve_hooks(c, plugins, problems)

    def flat_layer(table: dict, where: str) -> dict[str, Any]:
        flat = _flatten(table)
        for key, value in flat.items():
            why = _key_problem(key)
            if why:
                problems.append((f"{where}.{key}" if where else key, value, why))
        return flat

    profile = {k: flat_layer(getattr(model.profile, k), f"profile.{k}") for k in DEVICE_KINDS}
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
        vprofile = {k: flat_layer(getattr(v.profile, k), f"{where}.profile.{k}") for k in DEVICE_KINDS}
        variants.append(Variant(v.name, vbase, vscene, flat_layer(dict(v.model_extra or {}), where), vprofile))
    if not model.variant:
        if base is None:
            problems.append(("campaign.base", None, "required when the file has no [[variant]] with a base"))
        variants.append(Variant("", base, base_scene, {}, {k: {} for k in DEVICE_KINDS}))
    for v in variants:
        if targets["measure"] is not None and v.base is not None:
            p = _several_particles_problem(targets["measure"], c.measure, v.base_scene, f"the base scene {v.base}")
            if p and p not in problems:  # variants sharing the campaign's base: one problem
                problems.append(p)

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
    overrides = dict(overrides or {})
    for key, value in overrides.items():
        why = _key_problem(key) or ("a swept key: --set would make its runs one scene" if key in sweep else None)
        if why:
            problems.append((f"--set {key}", value, why))
    if problems:
        raise CampaignError(problems, src)
    return Campaign(path=path, name=c.name, description=c.description, measure=targets["measure"],
                    output=c.output, base=base, base_scene=base_scene, profile=profile,
                    variants=variants, has_variants=bool(model.variant), sweep_mode=model.sweep.mode,
                    sweep=sweep, report=targets["report"], report_options=model.report,
                    profile_sweep=profile_sweep, plugins=plugins, overrides=overrides)
