"""Scene files: faces, area lights and a camera, loaded into immutable objects.

The format is the one of ``scenarios/scenes/cornell_box.yaml``: every face and light is a
parallelogram ``origin + a u + b v`` (a, b in [0, 1]) whose front side is ``u x v``. A scene
file may also name a Wavefront OBJ mesh beside it (``mesh: room.obj``, ``framework.core.mesh``),
whose quads are added to its faces and lights.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from framework.core.errors import ConfigError
from framework.core.yamlfile import key_text, load_yaml, short

Vec3 = tuple[float, float, float]
MAX_MAGNITUDE = 1e9
MAX_IMAGE_SIDE = 32768
MAX_PIXELS = 2 ** 26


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
_SCENE_KEYS = {"description", "faces", "lights", "camera", "note", "mesh",
               "parallelogram_tolerance"}


def _check_keys(data: Any, allowed: set[str], source: str, key: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigError(source, key, type(data).__name__, "a mapping")
    unknown = sorted(set(data) - allowed, key=str)
    if unknown:
        name = key_text(unknown[0])
        raise ConfigError(source, f"{key}.{name}" if key else name, "unknown key",
                          f"one of {sorted(allowed)}")
    return data


def is_number(value: Any, limit: float = MAX_MAGNITUDE) -> bool:
    """True for a real number (an int, a float, a NumPy scalar; not a bool) with
    ``|value| <= limit``.

    NaN and the infinities fail; an int of any size is compared exactly, never converted to a
    float (a 400-digit integer would overflow)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and abs(value) <= limit


def vector3(value: Any, source: str, key: str, low: float = -MAX_MAGNITUDE,
            high: float = MAX_MAGNITUDE) -> Vec3:
    """Validates a list of 3 numbers with components in ``[low, high]``.

    Raises:
        ConfigError: not 3 numbers, or a component NaN, infinite or outside the bounds.
    """
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(is_number(x) for x in value)
    if not ok:
        raise ConfigError(source, key, short(value),
                          f"a list of 3 finite numbers, each within +-{MAX_MAGNITUDE:g}")
    if any(not low <= x <= high for x in value):
        raise ConfigError(source, key, short(value), f"components in [{low}, {high}]")
    return (float(value[0]), float(value[1]), float(value[2]))


def _vec3(data: Mapping[str, Any], name: str, source: str, key: str,
          default: Vec3 | None = None, low: float = -MAX_MAGNITUDE,
          high: float = MAX_MAGNITUDE) -> Vec3:
    if name not in data:
        if default is None:
            raise ConfigError(source, f"{key}.{name}", "missing", "a list of 3 numbers")
        return default
    return vector3(data[name], source, f"{key}.{name}", low, high)


def _name(data: Mapping[str, Any], source: str, key: str) -> str:
    name = data.get("name")
    if not isinstance(name, str) or not name or not name.isprintable():
        raise ConfigError(source, f"{key}.name", short(name), "a non-empty printable string")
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


def check_image_size(width: Any, height: Any, source: str, key: str = "size") -> tuple[int, int]:
    """Validates an image size: positive ints of at most MAX_IMAGE_SIDE, MAX_PIXELS in all.

    Raises:
        ConfigError: naming ``key`` (``camera.width``, ``--size``...).
    """
    for value in (width, height):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
                or not 0 < value <= MAX_IMAGE_SIDE:
            raise ConfigError(source, key, short(value),
                              f"a positive integer of at most {MAX_IMAGE_SIDE} pixels")
    if width * height > MAX_PIXELS:
        raise ConfigError(source, key, f"{width}x{height}", f"at most {MAX_PIXELS} pixels "
                          f"(e.g. {math.isqrt(MAX_PIXELS)}x{math.isqrt(MAX_PIXELS)})")
    return width, height


def _norm(x: Vec3) -> float:
    return math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])


def check_camera(camera: Camera, source: str = "camera", key: str = "camera") -> Camera:
    """Validates a camera however it was built: finite vectors, a field of view in (0, 180),
    a bounded image size, a view direction, and ``up`` non-zero and not parallel to it (the
    image's right-hand axis is ``view x up``).

    Raises:
        ConfigError: naming ``source`` and ``key.<field>``.
    """
    for name in ("position", "look_at", "up"):
        vector3(getattr(camera, name), source, f"{key}.{name}")
    if not is_number(camera.vertical_fov_deg) or not 0 < camera.vertical_fov_deg < 180:
        raise ConfigError(source, f"{key}.vertical_fov_deg", camera.vertical_fov_deg,
                          "a number in (0, 180)")
    check_image_size(camera.width, camera.height, source, f"{key}.width x {key}.height")
    view = tuple(b - a for a, b in zip(camera.position, camera.look_at))
    if _norm(view) == 0.0:
        raise ConfigError(source, f"{key}.look_at", camera.look_at, "a point other than the position")
    right = _parallelogram_area(view, camera.up)
    if right <= 1e-9 * _norm(view) * _norm(camera.up):
        raise ConfigError(source, f"{key}.up", camera.up, "a non-zero vector not parallel to "
                          f"the view direction look_at - position = {view}")
    return camera


def _positive_int(data: Mapping[str, Any], name: str, default: int, source: str, key: str) -> int:
    value = data.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(source, f"{key}.{name}", short(value), "a positive integer")
    return value


def parse_camera(data: Any, source: str, key: str = "camera") -> Camera:
    """Validates a camera mapping (see ``Camera`` and ``check_camera``).

    Raises:
        ConfigError: naming ``source`` and the key.
    """
    data = _check_keys(data, _CAMERA_KEYS, source, key)
    fov = data.get("vertical_fov_deg", 40.0)
    if not is_number(fov) or not 0 < fov < 180:
        raise ConfigError(source, f"{key}.vertical_fov_deg", short(fov), "a number in (0, 180)")
    camera = Camera(position=_vec3(data, "position", source, key),
                    look_at=_vec3(data, "look_at", source, key),
                    up=_vec3(data, "up", source, key, default=(0.0, 1.0, 0.0)),
                    vertical_fov_deg=float(fov),
                    width=_positive_int(data, "width", 512, source, key),
                    height=_positive_int(data, "height", 512, source, key))
    return check_camera(camera, source, key)


def _unique_names(items: tuple, source: str, key: str) -> None:
    seen: set[str] = set()
    for index, item in enumerate(items):
        if item.name in seen:
            raise ConfigError(source, f"{key}[{index}].name", item.name, "a name unique in the scene")
        seen.add(item.name)


def _mesh_items(data: Mapping[str, Any], folder: Path | None, source: str) -> tuple[tuple, tuple]:
    """The faces and lights of the scene's ``mesh`` (none without one)."""
    if data.get("mesh") is None:
        return (), ()
    from framework.core import mesh

    if folder is None:
        raise ConfigError(source, "mesh", data["mesh"], "a mesh named in a scene file (an "
                          "inline scene has no folder to find it in)")
    tolerance = data.get("parallelogram_tolerance", mesh.DEFAULT_TOLERANCE)
    if not is_number(tolerance) or not 0 < tolerance < 1:
        raise ConfigError(source, "parallelogram_tolerance", short(tolerance),
                          "a number in (0, 1): the largest distance of a quad's corner from "
                          "its parallelogram, relative to its diagonal")
    return _items(mesh.read_mesh(mesh.mesh_path(data["mesh"], folder, source), folder,
                                 float(tolerance), MAX_MAGNITUDE))


def _items(mesh: Any) -> tuple[tuple[Face, ...], tuple[Light, ...]]:
    """The faces and area lights of a ``framework.core.mesh.MeshFaces``: a quad of an emissive
    material (any Ke above 0) is a light of radiance Ke, every other quad a face of albedo Kd;
    each is named ``<object>#<index of the quad in the file>``."""
    faces, lights = [], []
    for k in range(len(mesh.material)):
        m = int(mesh.material[k])
        corner = (tuple(mesh.origin[k].tolist()), tuple(mesh.u[k].tolist()),
                  tuple(mesh.v[k].tolist()))
        name = f"{mesh.shape[k]}#{k}"
        if mesh.emission[m].max() > 0.0:
            lights.append(Light(name, *corner, radiance=tuple(mesh.emission[m].tolist())))
        else:
            faces.append(Face(name, *corner, albedo=tuple(mesh.albedo[m].tolist())))
    return tuple(faces), tuple(lights)


def _listed(data: Mapping[str, Any], name: str, source: str) -> list:
    raw = data.get(name) or []
    if not isinstance(raw, list):
        raise ConfigError(source, name, type(raw).__name__, f"a list of {name}")
    return raw


def scene_from_dict(data: Any, source: str = "<memory>", folder: Path | None = None) -> Scene:
    """Builds a validated Scene from the parsed YAML mapping of a scene file.

    Args:
        folder: the scene file's folder, where its ``mesh`` is (None: an inline scene).
    Raises:
        ConfigError: naming ``source`` (or the mesh file) and the key of the first bad value.
    """
    data = _check_keys(data, _SCENE_KEYS, source, "")
    mesh_faces, mesh_lights = _mesh_items(data, folder, source)
    raw_faces = _listed(data, "faces", source)
    if len(raw_faces) + len(mesh_faces) < 2:
        raise ConfigError(source, "faces", len(raw_faces) + len(mesh_faces),
                          "a list of at least 2 faces (with the mesh's)")
    faces = tuple(_parse_face(f, source, f"faces[{i}]") for i, f in enumerate(raw_faces))
    raw_lights = _listed(data, "lights", source)
    lights = tuple(_parse_light(l, source, f"lights[{i}]") for i, l in enumerate(raw_lights))
    faces, lights = faces + mesh_faces, lights + mesh_lights
    _unique_names(faces, source, "faces")
    _unique_names(lights, source, "lights")
    camera = parse_camera(data["camera"], source) if data.get("camera") is not None else None
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(source, "description", type(description).__name__, "a string")
    return Scene(faces=faces, lights=lights, camera=camera, source=source,
                 description=description)


def load_scene(path: str | Path) -> Scene:
    """Reads and validates a scene YAML file (``framework.core.yamlfile``).

    Raises:
        ConfigError: the file is missing, is not YAML, or holds a bad value.
    """
    return scene_from_dict(load_yaml(path, "scene file"), str(path), Path(path).parent)
