"""Animated scenario files: a scene, one configuration, and the motion of groups of faces and
lights. Every error names the file and the key. Format (see docs/dynamic.md):

    name: dynamic
    scene: scenes/cornell_box.yaml              # relative to this file, or an inline mapping
    config: {bins: 64, a_min: 1/512, method: ar, push_down: 2}
    bounces: 3
    render: {width: 512, height: 512, exposure: 1.0, smooth: false}
    animation:
      duration: 6.0                             # seconds of one loop (default: longest track)
      frames: 36                                # default frame count of `linkbench animate`
      playback_fps: 12                          # frame rate of the written GIF / mp4
      groups:
        - name: tall_block
          faces: [tall_*]                       # names or shell patterns of the scene's faces
          pivot: centre                         # or [x, y, z]; centre of the bounding box
          keyframes:
            - {t: 0, translate: [0, 0, 0], rotate: {axis: [0, 1, 0], angle_deg: 0}}
            - {t: 6, translate: [0, 0, 0], rotate: {axis: [0, 1, 0], angle_deg: 360}}
        - name: light
          lights: [ceiling_light]
          path: {type: orbit, centre: [0.5, 0.995, 0.5], radius: 0.1, period: 6}
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.config import MAX_BOUNCES, METHODS, LinkConfig, check_bins, parse_amin
from framework.core.errors import ConfigError
from framework.core.scene import MAX_MAGNITUDE, Scene, check_image_size, is_number, vector3
from framework.core.yamlfile import key_text, load_yaml, short
from framework.dynamic.animated import AnimatedScenario, RenderSettings
from framework.dynamic.animation import (
    Animation,
    Group,
    KeyframeTrack,
    LinearPath,
    OrbitPath,
    SpinPath,
    Track,
)
from framework.dynamic.rigid import bounding_box_centre, rotation_vector
from framework.harness.models.memory import check_memory
from framework.harness.sweep.scenario import (DEFAULT_MEMORY_LIMIT_GB, load_scene_or_scenario,
                                             scenario_name)

_TOP_KEYS = {"name", "description", "note", "scene", "config", "bounces", "render", "animation",
             "memory_limit_gb"}
_CONFIG_KEYS = {"bins", "a_min", "method", "push_down", "note"}
_RENDER_KEYS = {"width", "height", "exposure", "smooth", "note"}
_ANIMATION_KEYS = {"duration", "frames", "playback_fps", "groups", "note"}
_GROUP_KEYS = {"name", "faces", "lights", "pivot", "keyframes", "path", "note"}
_KEYFRAME_KEYS = {"t", "translate", "rotate", "note"}
_ROTATE_KEYS = {"axis", "angle_deg"}
_PATH_KEYS = {"orbit": {"type", "centre", "radius", "axis", "period", "phase_deg", "note"},
              "linear": {"type", "start", "end", "duration", "pingpong", "note"},
              "spin": {"type", "axis", "period", "phase_deg", "note"}}


# ----- values ---------------------------------------------------------------------------------
def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _mapping(data: Any, allowed: set[str], source: str, key: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigError(source, key, short(data), "a mapping")
    for name in data:
        if name not in allowed:
            raise ConfigError(source, f"{key}.{key_text(name)}", "unknown key",
                              f"one of {sorted(allowed)}")
    return data


def _number(data: Mapping[str, Any], name: str, source: str, key: str, default: float | None = None,
            positive: bool = False, nonzero: bool = False) -> float:
    value = data.get(name, default)
    if value is None:
        raise ConfigError(source, _join(key, name), "missing", "a number")
    if not is_number(value) or (positive and value <= 0) or (nonzero and value == 0):
        wanted = "a number > 0" if positive else "a non-zero number" if nonzero else "a number"
        raise ConfigError(source, _join(key, name), short(value), f"{wanted} (finite, of "
                          f"magnitude at most {MAX_MAGNITUDE:g})")
    return float(value)


def _integer(data: Mapping[str, Any], name: str, default: int, low: int, source: str,
             key: str, high: int | None = None) -> int:
    value = data.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < low \
            or (high is not None and value > high):
        wanted = f"an integer >= {low}" + ("" if high is None else f" and <= {high}")
        raise ConfigError(source, _join(key, name), short(value), wanted)
    return value


def _vector(data: Mapping[str, Any], name: str, source: str, key: str,
            default: tuple[float, ...] | None = None, unit: bool = False) -> np.ndarray:
    value = data.get(name, default)
    if value is None:
        raise ConfigError(source, f"{key}.{name}", "missing",
                          f"a list of 3 finite numbers, each within +-{MAX_MAGNITUDE:g}")
    vector = np.asarray(vector3(value, source, f"{key}.{name}"), dtype=np.float64)
    if unit:
        length = float(np.linalg.norm(vector))
        if length < 1e-12:
            raise ConfigError(source, f"{key}.{name}", value, "a non-zero axis")
        vector = vector / length
    return vector


def _flag(data: Mapping[str, Any], name: str, default: bool, source: str, key: str) -> bool:
    value = data.get(name, default)
    if not isinstance(value, bool):
        raise ConfigError(source, f"{key}.{name}", value, "true or false")
    return value


# ----- tracks ---------------------------------------------------------------------------------
def _keyframes(raw: Any, source: str, key: str) -> KeyframeTrack:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(source, key, raw, "a non-empty list of keyframes")
    times, translations, rotations = [], [], []
    for index, frame in enumerate(raw):
        where = f"{key}[{index}]"
        frame = _mapping(frame, _KEYFRAME_KEYS, source, where)
        t = _number(frame, "t", source, where)
        if times and t <= times[-1]:
            raise ConfigError(source, f"{where}.t", t, f"a time after {times[-1]:g} "
                              "(keyframe times must increase)")
        times.append(t)
        translations.append(_vector(frame, "translate", source, where, default=(0.0, 0.0, 0.0)))
        rotate = _mapping(frame.get("rotate", {}), _ROTATE_KEYS, source, f"{where}.rotate")
        axis = _vector(rotate, "axis", source, f"{where}.rotate", default=(0.0, 1.0, 0.0),
                       unit=True)
        rotations.append(rotation_vector(axis, _number(rotate, "angle_deg", source,
                                                       f"{where}.rotate", default=0.0)))
    return KeyframeTrack(np.asarray(times), np.stack(translations), np.stack(rotations))


def _path(raw: Any, source: str, key: str) -> Track:
    kind = raw.get("type") if isinstance(raw, Mapping) else None
    if kind not in _PATH_KEYS:
        raise ConfigError(source, f"{key}.type", kind, f"one of {sorted(_PATH_KEYS)}")
    raw = _mapping(raw, _PATH_KEYS[kind], source, key)
    if kind == "orbit":
        return OrbitPath(centre=_vector(raw, "centre", source, key),
                         axis=_vector(raw, "axis", source, key, (0.0, 1.0, 0.0), unit=True),
                         radius=_number(raw, "radius", source, key, positive=True),
                         period=_number(raw, "period", source, key, nonzero=True),
                         phase_deg=_number(raw, "phase_deg", source, key, default=0.0))
    if kind == "linear":
        return LinearPath(start=_vector(raw, "start", source, key, (0.0, 0.0, 0.0)),
                          end=_vector(raw, "end", source, key),
                          duration=_number(raw, "duration", source, key, positive=True),
                          pingpong=_flag(raw, "pingpong", False, source, key))
    return SpinPath(axis=_vector(raw, "axis", source, key, (0.0, 1.0, 0.0), unit=True),
                    period=_number(raw, "period", source, key, nonzero=True),
                    phase_deg=_number(raw, "phase_deg", source, key, default=0.0))


def track_length(track: Track) -> float:
    """The natural length of one loop of a track (s): last keyframe, |period|, or the linear
    move (twice for ping-pong)."""
    if isinstance(track, KeyframeTrack):
        return float(track.times[-1])
    if isinstance(track, LinearPath):
        return track.duration * (2.0 if track.pingpong else 1.0)
    return abs(track.period)


# ----- groups ---------------------------------------------------------------------------------
def _members(raw: Any, names: list[str], kind: str, source: str, key: str) -> tuple[int, ...]:
    """Indices of the scene items named by exact names or shell patterns (``tall_*``)."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not all(isinstance(x, str) and x for x in raw):
        raise ConfigError(source, key, raw, f"a list of {kind} names or patterns such as 'tall_*'")
    chosen: list[int] = []
    for index, pattern in enumerate(raw):
        hits = [i for i, name in enumerate(names) if fnmatch.fnmatchcase(name, pattern)]
        if not hits:
            raise ConfigError(source, f"{key}[{index}]", pattern,
                              f"a {kind} of the scene (or a pattern matching one): {names}")
        chosen += [i for i in hits if i not in chosen]
    return tuple(chosen)


def _pivot(raw: Any, scene: Scene, faces: tuple[int, ...], lights: tuple[int, ...], source: str,
           key: str) -> np.ndarray:
    if raw is None or raw == "centre":
        items = [scene.faces[i] for i in faces] + [scene.lights[i] for i in lights]
        return bounding_box_centre(items)
    return _vector({"pivot": raw}, "pivot", source, key)


def _group(raw: Any, scene: Scene, source: str, key: str) -> Group:
    raw = _mapping(raw, _GROUP_KEYS, source, key)
    name = raw.get("name")
    if not isinstance(name, str) or not name or not name.isprintable():
        raise ConfigError(source, f"{key}.name", short(name), "a non-empty printable string")
    key = f"{key}({name})"
    faces = _members(raw.get("faces"), [f.name for f in scene.faces], "face", source,
                     f"{key}.faces")
    lights = _members(raw.get("lights"), [l.name for l in scene.lights], "light", source,
                      f"{key}.lights")
    if not faces and not lights:
        raise ConfigError(source, key, "no members", "at least one of faces or lights")
    if ("keyframes" in raw) == ("path" in raw):
        raise ConfigError(source, key, sorted(set(raw) & {"keyframes", "path"}),
                          "exactly one of keyframes or path")
    track = (_keyframes(raw["keyframes"], source, f"{key}.keyframes") if "keyframes" in raw
             else _path(raw["path"], source, f"{key}.path"))
    return Group(name=name, faces=faces, lights=lights,
                 pivot=_pivot(raw.get("pivot"), scene, faces, lights, source, f"{key}"),
                 track=track)


def _check_disjoint(groups: list[Group], scene: Scene, source: str) -> None:
    owner: dict[tuple[str, int], str] = {}
    for index, group in enumerate(groups):
        if any(g.name == group.name for g in groups[:index]):
            raise ConfigError(source, f"animation.groups[{index}].name", group.name,
                              "a name unique among the groups")
        members = [("face", i) for i in group.faces] + [("light", i) for i in group.lights]
        for kind, i in members:
            if (kind, i) in owner:
                item = scene.faces[i] if kind == "face" else scene.lights[i]
                raise ConfigError(source, f"animation.groups[{index}]({group.name})",
                                  f"{kind} {item.name!r} already in group {owner[(kind, i)]!r}",
                                  "groups that share no face or light (rigid groups are disjoint)")
            owner[(kind, i)] = group.name


def parse_animation(raw: Any, scene: Scene, source: str) -> tuple[Animation, int, float]:
    """The ``animation`` mapping of a file: (Animation, default frames, playback fps).

    Raises:
        ConfigError: naming ``source`` and the key of the first bad value.
    """
    raw = _mapping(raw, _ANIMATION_KEYS, source, "animation")
    entries = raw.get("groups")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(source, "animation.groups", entries, "a non-empty list of groups")
    groups = [_group(g, scene, source, f"animation.groups[{i}]") for i, g in enumerate(entries)]
    _check_disjoint(groups, scene, source)
    longest = max(track_length(g.track) for g in groups)
    default = longest if longest > 0 else None
    duration = _number(raw, "duration", source, "animation", default=default, positive=True)
    frames = _integer(raw, "frames", 24, 1, source, "animation")
    fps = _number(raw, "playback_fps", source, "animation", default=12.0, positive=True)
    return Animation(scene=scene, groups=tuple(groups), duration=duration), frames, fps


# ----- the file -------------------------------------------------------------------------------
def _config(raw: Any, source: str) -> LinkConfig:
    raw = _mapping(raw, _CONFIG_KEYS, source, "config")
    for name in ("bins", "a_min"):
        if name not in raw:
            raise ConfigError(source, f"config.{name}", "missing", "a value")
    method = raw.get("method", "ar")
    if method not in METHODS:
        raise ConfigError(source, "config.method", method, f"one of {list(METHODS)}")
    push_down = raw.get("push_down", 0)
    if isinstance(push_down, bool) or push_down not in (0, 1, 2):
        raise ConfigError(source, "config.push_down", push_down, "0, 1 or 2")
    return LinkConfig(check_bins(raw["bins"], source, "config.bins"),
                      parse_amin(raw["a_min"], source, "config.a_min"), method, push_down)


def _render(raw: Any, source: str) -> RenderSettings:
    raw = _mapping(raw or {}, _RENDER_KEYS, source, "render")
    exposure = _number(raw, "exposure", source, "render", default=1.0, positive=True)
    width, height = check_image_size(raw.get("width", 512), raw.get("height", 512), source,
                                     "render.width x render.height")
    return RenderSettings(width=width, height=height, exposure=exposure,
                          smooth=_flag(raw, "smooth", False, source, "render"))


def _document(path: Path) -> Mapping[str, Any]:
    raw = load_yaml(path, "YAML file")
    if not isinstance(raw, Mapping):
        raise ConfigError(path, "<document>", type(raw).__name__, "a mapping")
    return _mapping(raw, _TOP_KEYS, str(path), "<document>")


def load_animated_scenario(path: str | Path, frames: int | None = None,
                           size: tuple[int, int] | None = None) -> AnimatedScenario:
    """Reads and validates an animated scenario file.

    Args:
        frames, size: the frame count and (width, height) the run will use where they differ
            from the file's (the command line's overrides); the memory estimate counts them.
    Raises:
        ConfigError: naming the file and the key of the first bad value (an unknown group member
            lists the scene's faces or lights), or a configuration over the memory limit.
    """
    path = Path(path)
    source = str(path)
    raw = _document(path)
    for name in ("scene", "config", "animation"):
        if name not in raw:
            raise ConfigError(source, name, "missing", "a value (see docs/dynamic.md)")
    name = scenario_name(raw, path)
    config = _config(raw["config"], source)
    render = _render(raw.get("render"), source)
    scene = load_scene_or_scenario(path)
    if scene.camera is None:
        raise ConfigError(source, "scene.camera", None, "a scene with a camera")
    limit = _number(raw, "memory_limit_gb", source, "", default=DEFAULT_MEMORY_LIMIT_GB,
                    positive=True)
    animation, default_frames, fps = parse_animation(raw["animation"], scene, source)
    check_memory(scene, config, limit, source, image=size or (render.width, render.height),
                 frames=frames or default_frames)
    return AnimatedScenario(name=name, source=source,
                            animation=animation, config=config,
                            bounces=_integer(raw, "bounces", 3, 0, source, "", MAX_BOUNCES),
                            frames=default_frames, playback_fps=fps, render=render,
                            description=str(raw.get("description", "")))
