"""A campaign file (TOML) -> the validated list of runs it stands for.

A campaign is one base scenario, one or more ECU presets (compared side by
side) and axes that change the scenario or the preset by key path. Every run
is the base with one value per axis; it is validated by the same loaders as
a scenario or preset file (:func:`emulator.scenario.parse_scenario`,
:func:`controller.preset.parse_preset`), all of them before the first run
starts, so a bad axis is refused with one line and nothing runs.

Schema (its keys, types and bounds: :class:`emulator.campaign_model.CampaignFile`)::

    description = "..."            # optional
    scenario = "short-noise"       # shipped name, or a file relative to this file
    presets = ["default"]          # names or files (relative to this file)
    samples = 8                    # points of the sampled axes, default 1
    sampler = "sobol"              # "sobol" | "lhs" (scipy.stats.qmc), default sobol
    seed = 1                       # seed of the sampler (not of the scenario)

    [grid]                         # every combination of these values
    "faults[0]" = ["none", {kind = "noise", sigma = 2.0}, {kind = "bias", offset = 3.0}]
    "setpoints.speed_ref_rpm" = [1000.0, 1450.0]
    "seed" = [1, 2, 3]

    [sample]                       # each grid point runs with the same `samples` points
    "motor.j" = {dist = "uniform", low = 0.01, high = 0.012}
    "motor.f_v" = {dist = "log-uniform", low = 2.7e-4, high = 3.5e-4}
    "load[0].torque" = {dist = "normal", mean = 32.93, sd = 1.0}
    "preset.fdi.threshold" = {dist = "uniform", low = 1.0, high = 2.0}

Paths: dotted keys and ``[i]`` indices into the scenario's TOML
(``load[0].t``, ``faults[0].sigma``); ``preset.`` in front addresses the
preset's TOML instead (``preset.fdi.threshold``, ``preset.ftc.hold_time``).
Every path is a key of the scenario's model (or the preset's), checked when
the campaign loads (:func:`dbc.toml_model.key_path_type`; at ``faults[i]``
the kind the base or the axis's table gives), and so is every grid value and
distribution end against that key's type and range. Tables and indices on
the way must exist in the base; the last key may be new. Values:

* ``"none"`` removes what the path names (``faults[0] = "none"``: the healthy
  run of the same campaign, for the false-alarm rates; ``faults = "none"``:
  no faults at all);
* a table at a ``faults[i]`` path *replaces* that fault's keys given in the
  table and drops the base's kind-specific keys when the kind changes, so that
  ``{kind = "bias", offset = 3.0}`` turns the base's noise fault into a bias
  on the same signal from the same start.

Runs are ``presets x grid x samples``, in that order; each has a key (a
hash of its scenario, its preset's content and the project's version) that
names its files and lets ``--resume`` skip it.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbc.toml_model import ProblemAt, key_path_type, problems, toml_key, validate_file
from emulator.campaign_model import CampaignFile, LogUniform, Normal, Uniform

__all__ = [
    "CampaignError", "Campaign", "RunSpec", "Distribution", "load_campaign", "list_campaigns",
    "CAMPAIGN_DIR", "parse_path", "apply_value", "NONE",
]

#: shipped campaigns, looked up by name
CAMPAIGN_DIR = Path(__file__).resolve().parent / "campaigns"

#: the axis value that removes what its path names
NONE = "none"

#: keys of a fault table that every kind has (emulator.scenario)
FAULT_COMMON_KEYS = ("name", "kind", "message", "signal", "start", "stop", "intermittent")

# the grammar of emulator.campaign_model.AXIS_PATH_PATTERN, one key at a time
_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[[0-9]+\])*)")


class CampaignError(ValueError):
    """A campaign file that cannot run; the message is one line naming file and key."""


@dataclass(frozen=True)
class Distribution:
    """A sampled axis: ``dist`` in ``uniform | log-uniform | normal`` and its two parameters.

    ``a, b`` are ``low, high`` (uniform, log-uniform) or ``mean, sd`` (normal),
    in the unit of the key the axis addresses.
    """

    dist: str
    a: float
    b: float

    def at(self, u: float) -> float:
        """The value at the unit-interval point *u* (inverse CDF)."""
        if self.dist == "uniform":
            return self.a + u * (self.b - self.a)
        if self.dist == "log-uniform":
            return math.exp(math.log(self.a) + u * (math.log(self.b) - math.log(self.a)))
        from scipy.stats import norm

        return float(norm.ppf(u, loc=self.a, scale=self.b))

    @classmethod
    def of(cls, spec: Uniform | LogUniform | Normal) -> Distribution:
        """The runtime axis of a validated ``[sample]`` entry."""
        if isinstance(spec, Normal):
            return cls(spec.dist, float(spec.mean), float(spec.sd))
        return cls(spec.dist, float(spec.low), float(spec.high))


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: everything a worker needs, nothing from the client's disk.

    Attributes
    ----------
    key : str
        Hash of the run's inputs (scenario dict, preset text, project version).
    index : int
        Position in the campaign (presets x grid x samples).
    preset : str
        The preset as the campaign names it.
    preset_toml : str
        The preset's TOML text (with any ``preset.`` axis applied).
    preset_changed : bool
        Whether a ``preset.`` axis changed it (its file is then written next
        to the scenario's, for the reproduce command).
    scenario : dict
        The run's scenario TOML, parsed (what ``runs/<key>.toml`` holds).
    axes : dict
        Axis path -> the value of this run (JSON-able; tables as given).
    """

    key: str
    index: int
    preset: str
    preset_toml: str
    preset_changed: bool
    scenario: dict
    axes: dict


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file and its runs."""

    name: str
    source: Path
    description: str
    scenario: str
    presets: tuple[str, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    sample: tuple[tuple[str, Distribution], ...]
    samples: int
    sampler: str
    seed: int
    runs: tuple[RunSpec, ...] = field(default=(), repr=False)

    @property
    def axis_paths(self) -> tuple[str, ...]:
        return tuple(p for p, _ in self.grid) + tuple(p for p, _ in self.sample)

    @property
    def sampled_paths(self) -> tuple[str, ...]:
        return tuple(p for p, _ in self.sample)


def list_campaigns() -> list[str]:
    """Names of the shipped campaigns, sorted."""
    return sorted(p.stem for p in CAMPAIGN_DIR.glob("*.toml"))


def project_version() -> str:
    """The installed project's version (part of every run key)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("drive-hil-bench")
    except PackageNotFoundError:  # pragma: no cover - running from a plain checkout
        return "unknown"


# ------------------------------------------------------------------ paths


def parse_path(path: str) -> list[str | int]:
    """``"load[0].torque"`` -> ``["load", 0, "torque"]``; ValueError if malformed."""
    parts: list[str | int] = []
    for piece in path.split("."):
        m = _TOKEN.fullmatch(piece)
        if not m:
            raise ValueError(f"{path!r} is not a key path (keys joined by '.', indices as [i])")
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[([0-9]+)\]", m.group(2)))
    return parts


def apply_value(data: dict, path: str, value: Any) -> None:
    """Set *value* at *path* in the parsed TOML *data* (in place).

    Raises
    ------
    KeyError
        A table or index on the way does not exist (the message says which).
    """
    parts = parse_path(path)
    node: Any = data
    walked = ""
    for part in parts[:-1]:
        walked = _walked(walked, part)
        node = _child(node, part, walked)
    last = parts[-1]
    walked_last = _walked(walked, last)
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise KeyError(f"{walked_last} does not exist in the base "
                           f"({walked or 'it'} has {len(node) if isinstance(node, list) else 0} entries)")
        if value == NONE:
            node[last] = _REMOVED
        elif isinstance(value, dict) and isinstance(node[last], dict):
            node[last] = _merge_table(node[last], value)
        else:
            node[last] = value
        return
    if not isinstance(node, dict):
        raise KeyError(f"{walked or 'the base'} is not a table, so {walked_last} cannot exist")
    if value == NONE:
        node.pop(last, None)
    else:
        node[last] = value


def _merge_table(base: dict, new: dict) -> dict:
    """*base* with *new*'s keys; a new ``kind`` drops the base's kind-specific keys and name."""
    out = dict(base)
    if "kind" in new and new["kind"] != base.get("kind"):
        out = {k: v for k, v in out.items() if k in FAULT_COMMON_KEYS and k != "name"}
    out.update(new)
    return out


class _Removed:
    def __repr__(self) -> str:
        return "<removed>"


_REMOVED = _Removed()


def _drop_removed(node: Any) -> Any:
    """Remove the entries :func:`apply_value` marked (indices stay valid while axes apply)."""
    if isinstance(node, dict):
        return {k: _drop_removed(v) for k, v in node.items() if v is not _REMOVED}
    if isinstance(node, list):
        return [_drop_removed(v) for v in node if v is not _REMOVED]
    return node


def _walked(prefix: str, part: str | int) -> str:
    if isinstance(part, int):
        return f"{prefix}[{part}]"
    return f"{prefix}.{part}" if prefix else part


def _child(node: Any, part: str | int, walked: str) -> Any:
    if isinstance(part, int):
        if not isinstance(node, list) or part >= len(node) or node[part] is _REMOVED:
            raise KeyError(f"{walked} does not exist in the base")
        return node[part]
    if not isinstance(node, dict) or part not in node:
        raise KeyError(f"{walked} does not exist in the base")
    return node[part]


# ------------------------------------------------------------------ loading


def load_campaign(name_or_path: str | Path, contract: Any = None) -> Campaign:
    """Load a shipped campaign by name or a campaign file, and validate every run.

    Raises
    ------
    CampaignError
        One line naming the file and the key (or the run and the loader's message).
    """
    text = str(name_or_path)
    looks_like_path = isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text
    path = Path(text) if looks_like_path else CAMPAIGN_DIR / f"{text}.toml"
    if not path.is_file():
        if looks_like_path:
            raise CampaignError(f"{path.name}: no such campaign file")
        raise CampaignError(f"no campaign named {text!r} (shipped: {', '.join(list_campaigns())})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{path.name}: cannot read: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path.name}: TOML syntax: {exc}") from exc
    return parse_campaign(data, path, contract)


def parse_campaign(data: dict, source: Path, contract: Any = None) -> Campaign:
    """Validate the parsed campaign *data* of the file *source* and build its runs."""
    from controller.preset import PresetError, parse_preset, resolve_preset_path
    from emulator.scenario import SCENARIO_DIR, ScenarioError, parse_scenario

    if contract is None:
        from dbc import load_contract

        contract = load_contract()
    src = source.name

    def fail(key: str, why: str) -> CampaignError:
        return CampaignError(f"{src}: {key}: {why}")

    # keys, types and bounds of the file itself; what lies in other files
    # (the scenario, the presets, the axes' targets) is checked below
    spec = validate_file(CampaignFile, data, source, error=CampaignError)
    scenario_ref = spec.scenario
    if scenario_ref.endswith(".toml") or "/" in scenario_ref:
        scenario_path = (source.parent / scenario_ref).resolve()
    else:
        scenario_path = SCENARIO_DIR / f"{scenario_ref}.toml"
    if not scenario_path.is_file():
        raise fail("scenario", f"no scenario {scenario_ref!r}")
    try:
        base = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise fail("scenario", f"{scenario_path.name}: TOML syntax: {exc}") from exc

    presets = spec.presets
    preset_texts: dict[str, str] = {}
    for name in presets:
        ref = str(source.parent / name) if name.endswith(".toml") else name
        try:
            ppath = resolve_preset_path(ref)
        except PresetError as exc:
            raise fail("presets", str(exc)) from exc
        preset_texts[name] = ppath.read_text(encoding="utf-8")

    # every axis's key against the file models, before any run is built: a
    # misspelt key is named at the axis, not by the scenario loader at run N
    _check_axes(spec, base, {n: tomllib.loads(t) for n, t in preset_texts.items()}, src, contract)

    samples, sampler, seed = spec.samples, spec.sampler, spec.seed
    grid = [(p, tuple(values)) for p, values in spec.grid.items()]
    sample = [(p, Distribution.of(d)) for p, d in spec.sample.items()]

    points = _sample_points(sample, samples if sample else 1, sampler, seed)
    version = project_version()
    runs: list[RunSpec] = []
    combos = list(itertools.product(*(values for _, values in grid)))
    for preset_name in presets:
        preset_base = tomllib.loads(preset_texts[preset_name])
        for combo in combos:
            for point in points:
                axes = {p: v for (p, _), v in zip(grid, combo)}
                axes.update({p: v for (p, _), v in zip(sample, point)})
                scenario = copy.deepcopy(base)
                preset_data = copy.deepcopy(preset_base)
                label = ", ".join(f"{p} = {_label(v)}" for p, v in axes.items())
                where = f"{src}: run {len(runs)} ({preset_name}{', ' + label if label else ''})"
                for p, v in axes.items():
                    target, sub = ((preset_data, p[len("preset."):]) if p.startswith("preset.")
                                   else (scenario, p))
                    try:
                        apply_value(target, sub, v)
                    except KeyError as exc:
                        raise CampaignError(f"{src}: axis {p}: {exc.args[0]}") from None
                scenario = _drop_removed(scenario)
                preset_data = _drop_removed(preset_data)
                try:
                    parse_scenario(copy.deepcopy(scenario), source=scenario_path, contract=contract)
                except ScenarioError as exc:
                    raise CampaignError(f"{where}: {exc}") from None
                changed = any(p.startswith("preset.") for p in axes)
                if changed:
                    import tomli_w

                    ptext = tomli_w.dumps(preset_data)
                    try:
                        parse_preset(copy.deepcopy(preset_data), source=f"{preset_name}.toml")
                    except PresetError as exc:
                        raise CampaignError(f"{where}: {exc}") from None
                else:
                    ptext = preset_texts[preset_name]
                key = run_key(scenario, ptext, version)
                runs.append(RunSpec(key, len(runs), preset_name, ptext, changed, scenario,
                                    _jsonable(axes)))
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        raise CampaignError(f"{src}: two runs have the same inputs (an axis value repeats, or "
                            "an axis does not change the run); each run must differ")
    return Campaign(
        name=source.stem, source=source, description=spec.description,
        scenario=str(scenario_path), presets=tuple(presets), grid=tuple(grid),
        sample=tuple(sample), samples=samples if sample else 1, sampler=sampler, seed=seed,
        runs=tuple(runs),
    )


def _check_axes(spec: CampaignFile, base: dict, presets: dict[str, dict], src: str,
                contract: Any) -> None:
    """Each axis path a key of :class:`ScenarioFile` (or, after ``preset.``, of :class:`PresetFile`),
    and each grid value and distribution bound a value of that key.

    The tagged member at a ``faults[i]`` (its kind) is the base's there, or the
    axis value's when it sets ``kind``. ``"none"`` is not checked (it removes
    the key), nor are the rules across keys (the run's loaders check them).

    Raises
    ------
    CampaignError
        ``<file>: grid."motor.jj": unknown key 'jj' of [motor] (did you mean 'j'?)``
    """
    from controller.preset_model import PresetFile
    from emulator.scenario_model import ScenarioFile, scenario_context

    context = scenario_context(contract)
    axes: list[tuple[str, str, Any]] = [("grid", p, v) for p, v in spec.grid.items()]
    axes += [("sample", p, d) for p, d in spec.sample.items()]
    for table, path, values in axes:
        at = f"{src}: {table}.{toml_key(path)}"
        if path.startswith("preset."):
            sub = path[len("preset."):]
            several = len(presets) > 1
            targets = [(PresetFile, doc, "the preset", None, f" (preset {name!r})" if several else "")
                       for name, doc in presets.items()]
        else:
            sub, targets = path, [(ScenarioFile, base, "the scenario", context, "")]
        parts = parse_path(sub)
        for model, doc, name, ctx, which in targets:
            check = _AxisCheck(model, doc, name, ctx, which)
            leaf = check.leaf(parts, doc, at)
            if table == "grid":
                for k, value in enumerate(values):
                    check.value(parts, leaf, value, f"{at}[{k}]")
            else:
                # the distribution's ends (the mean of a normal): sampled values are floats
                for key in ("mean",) if isinstance(values, Normal) else ("low", "high"):
                    check.value(parts, leaf, float(getattr(values, key)), f"{at}.{key}",
                                " (a sampled axis gives floats)")


@dataclass(frozen=True)
class _AxisCheck:
    """One axis against one file model: its key (:func:`key_path_type`), its values (TypeAdapter)."""

    model: Any
    doc: dict
    name: str
    context: dict | None
    which: str

    def leaf(self, parts: list[str | int], doc: dict, at: str) -> Any:
        try:
            return key_path_type(self.model, parts, doc, self.name)
        except ProblemAt as exc:
            raise CampaignError(f"{at}: {exc}{self.which}") from None

    def value(self, parts: list[str | int], leaf: Any, value: Any, at: str, why: str = "") -> None:
        from pydantic import TypeAdapter, ValidationError

        if value == NONE or leaf is Any:
            return
        if isinstance(value, dict):
            # a table's keys, one by one: at faults[i] it may give only some keys (they
            # replace the base's), and its own kind picks the member they belong to
            merged = copy.deepcopy(self.doc)
            try:
                apply_value(merged, _path_text(parts), value)
            except KeyError:
                merged = self.doc  # not in the base: apply_value names it when the runs are built
            for key, item in value.items():
                sub = parts + [key]
                self.value(sub, self.leaf(sub, merged, at), item, f"{at}.{toml_key(key)}")
            return
        try:
            TypeAdapter(leaf).validate_python(value, strict=True, context=self.context)
        except ValidationError as exc:
            line = problems(exc, leaf)[0]
            # a problem inside an array value starts with its index: part of the key path
            line = line if line.startswith("[") else f": {line}"
            raise CampaignError(f"{at}{line}{why}{self.which}") from None


def _path_text(parts: list[str | int]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else p)
                   for i, p in enumerate(parts))


def run_key(scenario: dict, preset_toml: str, version: str) -> str:
    """Hash of a run's inputs: 16 hex digits of SHA-256."""
    blob = json.dumps({"scenario": scenario, "preset": preset_toml, "version": version},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:16]


def _sample_points(sample: list[tuple[str, Distribution]], n: int, sampler: str,
                   seed: int) -> list[tuple[float, ...]]:
    """*n* points of the sampled axes (scipy.stats.qmc), as axis values."""
    if not sample:
        return [()]
    from scipy.stats import qmc

    d = len(sample)
    engine = (qmc.Sobol(d, scramble=True, seed=seed) if sampler == "sobol"
              else qmc.LatinHypercube(d, seed=seed))
    import warnings

    with warnings.catch_warnings():
        # Sobol's balance needs n a power of 2; other n are valid points, less balanced
        warnings.simplefilter("ignore", UserWarning)
        u = engine.random(n)
    return [tuple(dist.at(float(x)) for (_, dist), x in zip(sample, row)) for row in u]


def _label(v: Any) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_label(x)}" for k, x in v.items()) + "}"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _jsonable(axes: dict) -> dict:
    return json.loads(json.dumps(axes, default=str))
