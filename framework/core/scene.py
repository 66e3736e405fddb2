"""Scene files: faces, area lights and a camera, loaded into immutable objects.

The format is the one of ``scenarios/scenes/cornell_box.yaml``: every face and light is a
parallelogram ``origin + a u + b v`` (a, b in [0, 1]) whose front side is ``u x v``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from framework.core.errors import ConfigError

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Face:
    """A parallelogram of the link hierarchy; units are metres, colours linear RGB."""

    name: str
    origin: Vec3
    u: Vec3
    v: Vec3
    albedo: Vec3
    emission: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Light:
    """An area light emitting ``radiance`` on the side of ``u x v``; it gets no links."""

    name: str
    origin: Vec3
    u: Vec3
    v: Vec3
    radiance: Vec3


@dataclass(frozen=True)
class Camera:
    """A pinhole camera; ``vertical_fov_deg`` is the full vertical opening angle."""

    position: Vec3
    look_at: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    vertical_fov_deg: float = 40.0
    width: int = 512
    height: int = 512


@dataclass(frozen=True)
class Scene:
    """Faces, lights and an optional camera, as read from ``source``."""

    faces: tuple[Face, ...]
    lights: tuple[Light, ...] = ()
    camera: Camera | None = None
    source: str = "<memory>"
    description: str = ""

    def face_index(self, name: str) -> int:
        """Index of the face called ``name``; raises KeyError naming the known faces."""
        for index, face in enumerate(self.faces):
            if face.name == name:
                return index
        raise KeyError(f"no face {name!r} in {self.source}; faces: {[f.name for f in self.faces]}")


_FACE_KEYS = {"name", "origin", "u", "v", "albedo", "emission", "note"}
_LIGHT_KEYS = {"name", "origin", "u", "v", "radiance", "note"}
_CAMERA_KEYS = {"position", "look_at", "up", "vertical_fov_deg", "width", "height", "note"}
_SCENE_KEYS = {"description", "faces", "lights", "camera", "note"}


def _check_keys(data: Any, allowed: set[str], source: str, key: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigError(source, key, type(data).__name__, "a mapping")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(source, f"{key}.{unknown[0]}" if key else unknown[0], "unknown key",
                          f"one of {sorted(allowed)}")
    return data


def _vec3(data: Mapping[str, Any], name: str, source: str, key: str,
          default: Vec3 | None = None, low: float = -math.inf, high: float = math.inf) -> Vec3:
    if name not in data:
        if default is None:
            raise ConfigError(source, f"{key}.{name}", "missing", "a list of 3 numbers")
        return default
    value = data[name]
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
    if not ok:
        raise ConfigError(source, f"{key}.{name}", value, "a list of 3 finite numbers")
    if any(not low <= x <= high for x in value):
        raise ConfigError(source, f"{key}.{name}", value, f"components in [{low}, {high}]")
    return (float(value[0]), float(value[1]), float(value[2]))


def _name(data: Mapping[str, Any], source: str, key: str) -> str:
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(source, f"{key}.name", name, "a non-empty string")
    return name


def _parallelogram_area(u: Vec3, v: Vec3) -> float:
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    return math.sqrt(cx * cx + cy * cy + cz * cz)


def _parse_face(data: Any, source: str, key: str) -> Face:
    data = _check_keys(data, _FACE_KEYS, source, key)
    name = _name(data, source, key)
    key = f"{key}({name})"
    u = _vec3(data, "u", source, key)
    v = _vec3(data, "v", source, key)
    scale = max(1.0, max(abs(x) for x in u + v))
    if _parallelogram_area(u, v) <= 1e-12 * scale * scale:
        raise ConfigError(source, f"{key}.u x {key}.v", _parallelogram_area(u, v),
                          f"a non-zero area for face {name!r} (u and v must not be parallel)")
    return Face(name=name, origin=_vec3(data, "origin", source, key), u=u, v=v,
                albedo=_vec3(data, "albedo", source, key, low=0.0, high=1.0),
                emission=_vec3(data, "emission", source, key, default=(0.0, 0.0, 0.0), low=0.0))


def _parse_light(data: Any, source: str, key: str) -> Light:
    data = _check_keys(data, _LIGHT_KEYS, source, key)
    name = _name(data, source, key)
    key = f"{key}({name})"
    u = _vec3(data, "u", source, key)
    v = _vec3(data, "v", source, key)
    if _parallelogram_area(u, v) <= 1e-12:
        raise ConfigError(source, f"{key}.u x {key}.v", 0.0, f"a non-zero area for light {name!r}")
    return Light(name=name, origin=_vec3(data, "origin", source, key), u=u, v=v,
                 radiance=_vec3(data, "radiance", source, key, low=0.0))


def _positive_int(data: Mapping[str, Any], name: str, default: int, source: str, key: str) -> int:
    value = data.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(source, f"{key}.{name}", value, "a positive integer")
    return value


def parse_camera(data: Any, source: str, key: str = "camera") -> Camera:
    """Validates a camera mapping (see ``Camera``); raises ConfigError naming the key."""
    data = _check_keys(data, _CAMERA_KEYS, source, key)
    fov = data.get("vertical_fov_deg", 40.0)
    if isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 0 < fov < 180:
        raise ConfigError(source, f"{key}.vertical_fov_deg", fov, "a number in (0, 180)")
    camera = Camera(position=_vec3(data, "position", source, key),
                    look_at=_vec3(data, "look_at", source, key),
                    up=_vec3(data, "up", source, key, default=(0.0, 1.0, 0.0)),
                    vertical_fov_deg=float(fov),
                    width=_positive_int(data, "width", 512, source, key),
                    height=_positive_int(data, "height", 512, source, key))
    if camera.position == camera.look_at:
        raise ConfigError(source, f"{key}.look_at", camera.look_at, "a point other than the position")
    return camera


def _unique_names(items: tuple, source: str, key: str) -> None:
    seen: set[str] = set()
    for index, item in enumerate(items):
        if item.name in seen:
            raise ConfigError(source, f"{key}[{index}].name", item.name, "a name unique in the scene")
        seen.add(item.name)


def scene_from_dict(data: Any, source: str = "<memory>") -> Scene:
    """Builds a validated Scene from the parsed YAML mapping of a scene file.

    Raises:
        ConfigError: naming ``source`` and the key of the first bad value.
    """
    data = _check_keys(data, _SCENE_KEYS, source, "")
    raw_faces = data.get("faces")
    if not isinstance(raw_faces, list) or len(raw_faces) < 2:
        raise ConfigError(source, "faces", raw_faces if raw_faces is None else len(raw_faces or []),
                          "a list of at least 2 faces")
    faces = tuple(_parse_face(f, source, f"faces[{i}]") for i, f in enumerate(raw_faces))
    raw_lights = data.get("lights") or []
    if not isinstance(raw_lights, list):
        raise ConfigError(source, "lights", type(raw_lights).__name__, "a list of lights")
    lights = tuple(_parse_light(l, source, f"lights[{i}]") for i, l in enumerate(raw_lights))
    _unique_names(faces, source, "faces")
    _unique_names(lights, source, "lights")
    camera = parse_camera(data["camera"], source) if data.get("camera") is not None else None
    return Scene(faces=faces, lights=lights, camera=camera, source=source,
                 description=str(data.get("description", "")))


def load_scene(path: str | Path) -> Scene:
    """Reads and validates a scene YAML file.

    Raises:
        ConfigError: the file is missing, is not YAML, or holds a bad value.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ConfigError(path, "<file>", str(error), "a readable scene file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(path, "<yaml>", str(error).splitlines()[0], "valid YAML") from None
    return scene_from_dict(data, str(path))
