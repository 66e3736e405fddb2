"""Scenario YAMLs: a scene, axes expanded as a product (zipped where asked), exclusions, and how
to measure. See README "Scenario files" for the format.

    name: table1
    scene: scenes/cornell_box.yaml        # relative to this file
    axes:
      bins: [64, 256]
      a_min: [1/16, 1/64, 1/256, 1/1024]
      method: [ar, iv]
      push_down: [0]
      storage: [dense]                      # light storage: dense (default) or sparse
      backend: [all]                        # or names
      device: [all]                         # all, cpu, gpu or device names
    zip: [[bins, a_min]]                    # optional: axes paired element-wise
    exclude: [{bins: 64, method: iv}]       # optional
    measure: {modes: [staged], warmup: 1, repeats: 5, bounces: 3, check: true,
              min_time_s: 0, noise: 0.05, max_repeats: 50, cache: warm}
    memory_limit_gb: 8
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from framework.core.config import (MAX_BOUNCES, METHODS, STORAGES, LinkConfig, check_bins,
                                  format_amin, parse_amin)
from framework.core.errors import ConfigError
from framework.core.scene import Scene, scene_from_dict
from framework.core.yamlfile import key_text, load_yaml, short
from framework.flow.pipeline import MODES
from framework.harness.models.memory import check_limit, check_memory
from framework.harness.sweep.scenes import SHIPPED, load_named_scene, scenario_scenes, shipped_scenes

CONFIG_AXES = ("bins", "a_min", "method", "push_down", "storage")
MAX_NAME = 200  # characters of a scenario's name
TARGET_AXES = ("backend", "device")
AXES = CONFIG_AXES + TARGET_AXES
DEFAULT_MEMORY_LIMIT_GB = 8.0
MAX_POINTS = 100_000  # the axes' product is expanded in memory: bound it before expanding
_TOP_KEYS = {"name", "description", "scene", "scenes", "axes", "zip", "exclude", "measure",
             "memory_limit_gb", "note"}
_MEASURE_KEYS = {"modes", "warmup", "repeats", "bounces", "check", "min_time_s", "noise",
                 "max_repeats", "cache"}
CACHE_STATES = ("warm", "cold")
DEFAULT_MAX_REPEATS = 100


@dataclass(frozen=True)
class Measure:
    """How each point is measured.

    Attributes:
        modes: any of ``staged``, ``refinement``, ``fast`` (``framework.flow.pipeline``).
        warmup: untimed runs per mode before the repetitions.
        repeats: the fewest timed repetitions per mode.
        bounces: light bounces after link creation (0: none); the IT1..ITK rows.
        check: the correctness gate against the reference backend.
        min_time_s: the least measured time per mode; repetitions go on until it is reached.
        noise: target relative IQR (IQR / median) of the total; repetitions go on until it
            is met (None: no target).
        max_repeats: the most timed repetitions per mode, whatever ``min_time_s`` and ``noise``
            still ask for.
        cache: ``warm`` (repetitions follow each other) or ``cold`` (the device's cache is
            flushed before every repetition, outside the timed region).
    """

    modes: tuple[str, ...] = ("staged",)
    warmup: int = 1
    repeats: int = 5  # the fewest with which compare's rank test can decide (4 per side)
    bounces: int = 0
    check: bool = True
    min_time_s: float = 0.0
    noise: float | None = None
    max_repeats: int = DEFAULT_MAX_REPEATS
    cache: str = "warm"


@dataclass(frozen=True)
class Point:
    """One scenario point: a configuration on one backend selector and device selector."""

    config: LinkConfig
    backend: str
    device: str
    scene: str = ""  # the scene's name in a scenario of several (``scenes:``), else empty

    @property
    def key(self) -> str:
        """Stable identifier of the configuration, e.g. ``ar-n256-a1_1024-p0`` (``-sparse``
        after it for the sparse light storage; prefixed by the scene's name in a scenario of
        several: ``random64-s1-ar-n16-a1_4-p0``)."""
        c = self.config
        key = f"{c.method}-n{c.bins}-a{format_amin(c.a_min).replace('/', '_')}-p{c.push_down}"
        key += "-sparse" if c.storage == "sparse" else ""
        return f"{self.scene}-{key}" if self.scene else key


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file."""

    name: str
    source: str
    scene: Scene
    points: tuple[Point, ...]
    measure: Measure = field(default_factory=Measure)
    memory_limit_gb: float = DEFAULT_MEMORY_LIMIT_GB
    description: str = ""
    raw: Mapping[str, Any] = field(default_factory=dict)
    scenes: Mapping[str, Scene] = field(default_factory=dict)  # ``scenes:``, by name

    def scene_of(self, point: Point) -> Scene:
        """The scene ``point`` runs on."""
        return self.scenes[point.scene] if point.scene else self.scene


def _as_list(value: Any, source: str, key: str) -> list:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(source, key, value, "a non-empty list of values")
    return items


def _check_axis(name: str, values: list, source: str) -> list:
    key = f"axes.{name}"
    if name == "bins":
        return [check_bins(v, source, f"{key}[{i}]") for i, v in enumerate(values)]
    if name == "a_min":
        return [parse_amin(v, source, f"{key}[{i}]") for i, v in enumerate(values)]
    if name in ("method", "storage"):
        allowed = METHODS if name == "method" else STORAGES
        for i, v in enumerate(values):
            if not isinstance(v, str) or v not in allowed:
                raise ConfigError(source, f"{key}[{i}]", short(v), f"one of {list(allowed)}")
        return values
    if name == "push_down":
        for i, v in enumerate(values):
            if type(v) is not int or v not in (0, 1, 2):  # 1.0 and True are not push-downs
                raise ConfigError(source, f"{key}[{i}]", v, "0, 1 or 2")
        return values
    for i, v in enumerate(values):
        if not isinstance(v, str) or not v:
            raise ConfigError(source, f"{key}[{i}]", v, "a backend/device name or 'all'")
    return values


def _axis_groups(axes: Mapping[str, list], zips: Any, source: str) -> list[tuple[str, ...]]:
    zips = [] if zips is None else zips
    if not isinstance(zips, list) or not all(
            isinstance(z, list) and all(isinstance(n, str) for n in z) for z in zips):
        raise ConfigError(source, "zip", short(zips), "a list of lists of axis names")
    grouped: list[tuple[str, ...]] = []
    for index, group in enumerate(zips):
        for name in group:
            if name not in axes or any(name in g for g in grouped):
                raise ConfigError(source, f"zip[{index}]", name,
                                  f"an axis of {list(AXES)} in at most one zip group")
        lengths = {len(axes[name]) for name in group}
        if len(lengths) != 1:
            raise ConfigError(source, f"zip[{index}]", {n: len(axes[n]) for n in group},
                              "axes of equal length")
        grouped.append(tuple(group))
    return grouped + [(name,) for name in AXES if not any(name in g for g in grouped)]


def _expand(axes: Mapping[str, list], groups: list[tuple[str, ...]]) -> list[dict[str, Any]]:
    choices = [[dict(zip(group, values)) for values in zip(*(axes[n] for n in group))]
               for group in groups]
    return [{k: v for part in combo for k, v in part.items()} for combo in itertools.product(*choices)]


def _excluded(point: Mapping[str, Any], rules: list[Mapping[str, Any]]) -> bool:
    return any(all(point[k] == v for k, v in rule.items()) for rule in rules)


def _exclusions(raw: Any, source: str) -> list[dict[str, Any]]:
    if raw is not None and not isinstance(raw, list):
        raise ConfigError(source, "exclude", short(raw), "a list of mappings of axis: value")
    rules = []
    for index, rule in enumerate(raw or []):
        if not isinstance(rule, Mapping) or not rule:
            raise ConfigError(source, f"exclude[{index}]", rule, "a mapping of axis: value")
        for name in rule:
            if name not in AXES:
                raise ConfigError(source, f"exclude[{index}].{key_text(name)}", "unknown axis",
                                  f"one of {list(AXES)}")
        rules.append({k: _check_axis(k, [v], source)[0] for k, v in rule.items()})
    return rules


# Bounds that keep a typo from asking for a run of days: runs per mode (warm-up, repetitions)
# and the least measured time per mode; bounces as everywhere (config.MAX_BOUNCES).
MAX_RUNS = 100_000
MAX_MIN_TIME_S = 86_400


def _measure(raw: Any, source: str) -> Measure:
    raw = raw or {}
    if not isinstance(raw, Mapping):
        raise ConfigError(source, "measure", raw, "a mapping")
    for name in raw:
        if name not in _MEASURE_KEYS:
            raise ConfigError(source, f"measure.{key_text(name)}", "unknown key",
                              f"one of {sorted(_MEASURE_KEYS)}")
    modes = tuple(_as_list(raw.get("modes", ["staged"]), source, "measure.modes"))
    for i, mode in enumerate(modes):
        if mode not in MODES:
            raise ConfigError(source, f"measure.modes[{i}]", mode, f"one of {list(MODES)}")
        if mode in modes[:i]:
            raise ConfigError(source, f"measure.modes[{i}]", mode,
                              "each mode once (a duplicate would write duplicate rows)")
    numbers = {}
    for name, low in (("warmup", 0), ("repeats", 1), ("bounces", 0)):
        value = raw.get(name, getattr(Measure, name))
        high = MAX_BOUNCES if name == "bounces" else MAX_RUNS
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ConfigError(source, f"measure.{name}", value,
                              f"an integer from {low} to {high}")
        numbers[name] = value
    check = raw.get("check", True)
    if not isinstance(check, bool):
        raise ConfigError(source, "measure.check", check, "true or false")
    min_time = raw.get("min_time_s", 0.0)
    if isinstance(min_time, bool) or not isinstance(min_time, (int, float)) \
            or not 0 <= min_time <= MAX_MIN_TIME_S:
        raise ConfigError(source, "measure.min_time_s", min_time,
                          f"a number of seconds from 0 to {MAX_MIN_TIME_S}")
    cache = raw.get("cache", "warm")
    if cache not in CACHE_STATES:
        raise ConfigError(source, "measure.cache", cache, f"one of {list(CACHE_STATES)}")
    return Measure(modes=modes, check=check, min_time_s=float(min_time), cache=cache,
                   **_noise_target(raw, source, numbers["repeats"]), **numbers)


def _noise_target(raw: Mapping[str, Any], source: str, repeats: int) -> dict[str, Any]:
    """``noise`` (target relative IQR, or None) and ``max_repeats`` (>= ``repeats``)."""
    noise = raw.get("noise")
    if noise is not None and (isinstance(noise, bool) or not isinstance(noise, (int, float))
                              or not 0 < noise < 1):
        raise ConfigError(source, "measure.noise", noise,
                          "a relative IQR between 0 and 1 (e.g. 0.05), or null")
    max_repeats = raw.get("max_repeats", max(DEFAULT_MAX_REPEATS, repeats))
    if isinstance(max_repeats, bool) or not isinstance(max_repeats, int) \
            or not repeats <= max_repeats <= MAX_RUNS:
        raise ConfigError(source, "measure.max_repeats", max_repeats,
                          f"an integer from measure.repeats ({repeats}) to {MAX_RUNS}")
    return {"noise": None if noise is None else float(noise), "max_repeats": max_repeats}


def _read_yaml(path: Path) -> Any:
    return load_yaml(path, "YAML file")


def shipped_scenarios() -> dict[str, Path]:
    """The scenarios that ship with linkbench (``framework/scenarios/*.yaml``), by name."""
    return {path.stem: path for path in sorted(SHIPPED.glob("*.yaml"))}


def resolve(path: str | Path, scenes: bool = False) -> Path:
    """A scenario (or, with ``scenes``, also a scene) given as a path or as a shipped name.

    An existing file wins; otherwise a bare name (``smoke``, ``table1.yaml``) names a shipped
    scenario, then (with ``scenes``) a shipped scene; anything else is returned unchanged, so
    that reading it reports the missing file.
    """
    path = Path(path)
    if path.is_file() or len(path.parts) != 1 or path.suffix not in ("", ".yaml"):
        return path
    found = shipped_scenarios().get(path.stem)
    if found is None and scenes:
        found = shipped_scenes().get(path.stem)
    return found or path


def _unknown_name(path: Path) -> ConfigError:
    names = ", ".join(shipped_scenarios())
    return ConfigError(path, "<file>", "no such file or shipped scenario",
                       f"a scenario file or one of the shipped names: {names}")


def _not_a_scene(raw: Any, source: str) -> None:
    """Names the mix-up of a scene file passed where a scenario belongs."""
    if isinstance(raw, Mapping) and ("faces" in raw or "mesh" in raw) and "scene" not in raw \
            and "scenes" not in raw:
        raise ConfigError(source, "<document>", "a scene (it has faces)",
                          "a scenario (name, scene, axes, measure): this file is a scene; name "
                          "it in a scenario's scene: key, or pass it to render, links or solve")


def _scene_of(raw: Mapping[str, Any], path: Path) -> Scene:
    ref = raw.get("scene")
    if isinstance(ref, str):
        return load_named_scene(ref, path)  # a file beside the scenario, else a shipped name
    if isinstance(ref, Mapping):
        return scene_from_dict(ref, f"{path}:scene", path.parent)
    raise ConfigError(path, "scene", ref, "a path to a scene file or an inline scene mapping")


def _axes(raw: Any, source: str) -> dict[str, list]:
    if not isinstance(raw, Mapping):
        raise ConfigError(source, "axes", raw, "a mapping of axis: list of values")
    for name in raw:
        if name not in AXES:
            raise ConfigError(source, f"axes.{key_text(name)}", "unknown axis", f"one of {list(AXES)}")
    for name in ("bins", "a_min", "method"):
        if name not in raw:
            raise ConfigError(source, f"axes.{name}", "missing", "a list of values")
    defaults = {"push_down": [0], "storage": ["dense"], "backend": ["all"], "device": ["all"]}
    return {name: _check_axis(name, _as_list(raw.get(name, defaults.get(name)), source,
                                             f"axes.{name}"), source) for name in AXES}


def _memory_limit(raw: Mapping[str, Any], source: str) -> float:
    return check_limit(raw.get("memory_limit_gb", DEFAULT_MEMORY_LIMIT_GB), source)


def expand_axes(raw: Mapping[str, Any], source: str) -> list[dict[str, Any]]:
    """The points (one mapping of axis -> value each) that a scenario document's ``axes``,
    ``zip`` and ``exclude`` give, in the order ``linkbench run`` measures them.

    Raises:
        ConfigError: a malformed axis, zip group or exclusion, naming ``source`` and the key.
    """
    axes = _axes(raw.get("axes"), source)
    rules = _exclusions(raw.get("exclude"), source)
    groups = _axis_groups(axes, raw.get("zip"), source)
    count = math.prod(len(axes[group[0]]) for group in groups)
    if count > MAX_POINTS:
        raise ConfigError(source, "axes", f"{count} points before exclusions",
                          f"at most {MAX_POINTS} points")
    return [c for c in _expand(axes, groups) if not _excluded(c, rules)]


def scenario_name(raw: Mapping[str, Any], path: Path) -> str:
    """The scenario's name as text of at most MAX_NAME characters (it is printed with every
    point and stored in every row: 100,000 characters made a one-point run take 55 s)."""
    name = str(raw.get("name", path.stem))
    if len(name) > MAX_NAME:
        raise ConfigError(path, "name", short(name), f"a name of at most {MAX_NAME} characters")
    return name


def load_scenario(path: str | Path, memory_limit_gb: float | None = None) -> Scenario:
    """Reads, validates and expands a scenario file.

    Args:
        memory_limit_gb: overrides the file's ``memory_limit_gb``.
    Raises:
        ConfigError: naming the file and key of the first bad value, or a point whose memory
            estimate is over the limit.
    """
    path = resolve(path)
    source = str(path)
    if not path.is_file() and len(path.parts) == 1 and path.suffix in ("", ".yaml"):
        raise _unknown_name(path)
    raw = _read_yaml(path)
    _not_a_scene(raw, source)
    if not isinstance(raw, Mapping):
        raise ConfigError(source, "<document>", type(raw).__name__, "a mapping")
    for name in raw:
        if name not in _TOP_KEYS:
            raise ConfigError(source, key_text(name), "unknown key", f"one of {sorted(_TOP_KEYS)}")
    combos = expand_axes(raw, source)
    if not combos:
        raise ConfigError(source, "exclude", len(raw.get("exclude") or []),
                          "exclusions that leave at least one point")
    scenes = scenario_scenes(raw, path) if "scenes" in raw else {"": _scene_of(raw, path)}
    limit = (_memory_limit(raw, source) if memory_limit_gb is None
             else check_limit(memory_limit_gb, "command line", "--memory-limit-gb"))
    points, checked = [], set()
    for name, scene in scenes.items():
        for combo in combos:
            config = LinkConfig(**{k: combo[k] for k in CONFIG_AXES})
            if (name, config) not in checked:  # the backend and device axes repeat it
                check_memory(scene, config, limit, f"{source} (scene {name})" if name else source)
                checked.add((name, config))
            points.append(Point(config, combo["backend"], combo["device"], name))
    return Scenario(name=scenario_name(raw, path), source=source,
                    scene=next(iter(scenes.values())), points=tuple(points),
                    measure=_measure(raw.get("measure"), source), memory_limit_gb=limit,
                    description=str(raw.get("description", "")), raw=raw,
                    scenes={} if "" in scenes else scenes)


def load_scene_or_scenario(path: str | Path) -> Scene:
    """The scene of a scene file, or of a scenario file (one with a ``scene`` key); either may
    be given as a shipped name (``cornell_box``, ``smoke``)."""
    path = resolve(path, scenes=True)
    raw = _read_yaml(path)
    if isinstance(raw, Mapping) and "scenes" in raw and "faces" not in raw:
        return next(iter(scenario_scenes(raw, path).values()))  # the first of a sweep's scenes
    if isinstance(raw, Mapping) and "scene" in raw and "faces" not in raw:
        return _scene_of(raw, path)
    return scene_from_dict(raw, str(path), path.parent)
