"""Wavefront OBJ meshes of parallelograms, read with tinyobjloader, as scene faces and lights.

A scene file names a mesh beside it (``mesh: room.obj``, ``framework.core.scene``). Every polygon
of the OBJ must be a quad ``p0 p1 p2 p3`` (counter-clockwise seen from its front) that is a
parallelogram within ``tolerance`` times its longest diagonal; it becomes the face
``origin = p0, u = p1 - p0, v = p3 - p0`` (front side ``u x v``, as the OBJ's winding says).
Its material's ``Kd`` is the albedo; a material with a ``Ke`` above zero makes its faces area
lights of radiance ``Ke`` instead (``docs/spec-choices.md``, "Meshes").

tinyobjloader (the official binding, polygons kept with ``triangulate = False``) parses the
file. Three things it does quietly are checked here first, on the text read within bounds:
a coordinate it cannot parse (``nan``, ``inf``, a typo) it reads as 0, the material files it
would open are any path the OBJ names, and the binding does not expose ``Ke``; a warning of its
own (an index out of range, a material the ``.mtl`` lacks) is an error here. The binding's
``numpy_*`` accessors return invalid data in 2.0.0rc13 (zeros, wrong dtypes), so its lists are
read instead.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from framework.core.errors import ConfigError
from framework.core.yamlfile import read_text

MAX_MESH_FACES = 200_000
DEFAULT_TOLERANCE = 1e-4
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d{1,3})?"
_VERTEX = re.compile(rf"v(?:\s+{_NUMBER}){{3,4}}(?:\s+{_NUMBER}){{0,3}}")
_KE = re.compile(rf"Ke\s+({_NUMBER})\s+({_NUMBER})\s+({_NUMBER})")


@dataclass(frozen=True)
class MeshFaces:
    """The quads of a mesh, as float64 NumPy arrays on the host.

    Attributes:
        origin, u, v: (Q, 3) float64, metres; the parallelogram ``origin + a u + b v``.
        material: (Q,) int, the index of each quad's material in ``names``.
        names: material names; ``albedo``, ``emission``: (M, 3) float64, their Kd and Ke.
        shape: (Q,) str, the OBJ object or group of each quad (the file's stem where none).
        lines: (Q,) int, the 1-based line of each quad's ``f`` statement.
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    material: np.ndarray
    names: tuple[str, ...]
    albedo: np.ndarray
    emission: np.ndarray
    shape: tuple[str, ...]
    lines: np.ndarray


def _inside(target: Path, folder: Path, source: str, key: str, name: str) -> Path:
    """``target`` (the file named ``name``), refused where it leads (links followed) out of
    ``folder``."""
    real, base = os.path.realpath(target), os.path.realpath(folder)
    if real != base and not real.startswith(base.rstrip(os.sep) + os.sep):
        raise ConfigError(source, key, name, f"a file inside the scene's folder {folder} "
                          f"(it leads to {real})")
    return target


def _statement_lines(text: str, keyword: str) -> list[tuple[int, str]]:
    """(1-based line, text) of every statement ``keyword ...`` of an OBJ or MTL text."""
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith(keyword) and stripped[len(keyword):len(keyword) + 1] in (" ", "\t"):
            found.append((number, stripped))
    return found


def _where(what: str, k: int, lines: list[int]) -> str:
    """``face 3 (line 17)``: the k-th face or vertex and the line of its statement."""
    return f"{what} {k} (line {lines[k]})" if k < len(lines) else f"{what} {k}"


def _check_vertices(text: str, source: str) -> None:
    """Every ``v`` statement holds 3 (or 4) finite decimal numbers, up to 3 colour values."""
    for number, line in _statement_lines(text, "v"):
        if not _VERTEX.fullmatch(line):
            raise ConfigError(source, f"line {number}", line[:60],
                              "a vertex 'v x y z' of finite decimal numbers")


def _read_materials(text: str, path: Path, folder: Path) -> str:
    """The text of every ``mtllib`` the OBJ names, each inside ``folder``."""
    parts = []
    for number, line in _statement_lines(text, "mtllib"):
        for name in line.split()[1:]:
            target = _inside(path.parent / name, folder, str(path), f"line {number}: mtllib", name)
            if not target.is_file():
                raise ConfigError(path, f"line {number}: mtllib", name,
                                  f"a material file beside the OBJ file (in {folder})")
            parts.append(read_text(target, "Wavefront MTL file"))
    return "\n".join(parts)


def _emissions(mtl: str, names: tuple[str, ...], source: str) -> np.ndarray:
    """(M, 3) float64: each material's ``Ke`` (0 where it gives none), from the MTL text."""
    emission, current = {}, None
    for line in mtl.splitlines():
        words = line.split()
        if words[:1] == ["newmtl"]:
            current = " ".join(words[1:])
        elif words[:1] == ["Ke"] and current is not None:
            match = _KE.fullmatch(" ".join(words[:4]))
            values = [float(x) for x in match.groups()] if match else []
            if not values or not all(0.0 <= x <= 1e9 for x in values):
                raise ConfigError(source, f"material {current!r}: Ke", line.strip()[:60],
                                  "3 finite non-negative numbers (RGB radiance)")
            emission[current] = values
    return np.array([emission.get(n, [0.0, 0.0, 0.0]) for n in names], dtype=np.float64) \
        .reshape(len(names), 3)


def _parse(text: str, mtl: str, source: str):
    """tinyobjloader's reader of the OBJ ``text`` with the materials ``mtl``, polygons kept.

    Raises:
        ConfigError: tinyobjloader is not installed, fails, or warns (its first line).
    """
    try:
        import tinyobjloader
    except ImportError as error:
        raise ConfigError(source, "mesh", f"tinyobjloader not importable ({error})",
                          "pip install tinyobjloader (a core dependency of linkbench)") from None
    reader, config = tinyobjloader.ObjReader(), tinyobjloader.ObjReaderConfig()
    config.triangulate = False  # quads stay quads
    ok = reader.ParseFromString(text, mtl, config)
    # an index out of range is checked per face afterwards: its warning's line is the shape's end
    problems = [line for line in f"{reader.Error()}\n{reader.Warning()}".splitlines()
                if line.strip() and not line.startswith("Vertex indices out of bounds")]
    if not ok or problems:
        raise ConfigError(source, "<obj>", (problems or ["unparsable"])[0].strip()[:120],
                          "a Wavefront OBJ file tinyobjloader reads without warnings")
    return reader


def _quads(reader, stem: str, lines: list[int], source: str):
    """(Q, 4) int64 vertex indices, (Q,) int64 material ids (-1: none) and the shape name of
    each of the OBJ's polygons.

    Raises:
        ConfigError: more than MAX_MESH_FACES faces, or a polygon that is not a quad.
    """
    corners, materials, shapes, index = [], [], [], 0
    for shape in reader.GetShapes():
        counts = np.asarray(shape.mesh.num_face_vertices, dtype=np.int64)
        if index + counts.size > MAX_MESH_FACES:
            raise ConfigError(source, "faces", f"more than {MAX_MESH_FACES}",
                              f"at most {MAX_MESH_FACES} faces in a mesh")
        bad = np.flatnonzero(counts != 4)
        if bad.size:
            k = index + int(bad[0])
            what = "a triangle" if counts[bad[0]] == 3 else f"a polygon of {counts[bad[0]]} corners"
            raise ConfigError(source, _where("face", k, lines), what,
                              "a quad: every face of a scene is a parallelogram (no triangles)")
        corners.append(np.asarray(shape.mesh.vertex_indices(), dtype=np.int64).reshape(-1, 4))
        materials.append(np.asarray(shape.mesh.material_ids, dtype=np.int64))
        shapes += [shape.name or stem] * counts.size
        index += counts.size
    if not corners:
        return np.zeros((0, 4), np.int64), np.zeros(0, np.int64), ()
    return np.concatenate(corners), np.concatenate(materials), tuple(shapes)


def _parallelograms(points: np.ndarray, corners: np.ndarray, tolerance: float,
                    lines: list[int], source: str):
    """origin, u, v ((Q, 3) float64) of quads ``corners`` ((Q, 4) int) of ``points`` ((V, 3)).

    Raises:
        ConfigError: the first quad whose fourth corner is off the parallelogram of the other
            three by more than ``tolerance`` times its longest diagonal, or of zero area.
    """
    if corners.size and (corners.min() < 0 or corners.max() >= len(points)):
        k = int(np.flatnonzero((corners < 0).any(1) | (corners >= len(points)).any(1))[0])
        raise ConfigError(source, _where("face", k, lines), corners[k].tolist(),
                          f"vertex indices of the {len(points)} vertices")
    p0, p1, p2, p3 = (points[corners[:, i]] for i in range(4))
    diagonal = np.maximum(np.linalg.norm(p2 - p0, axis=1), np.linalg.norm(p3 - p1, axis=1))
    deviation = np.linalg.norm(p2 - (p1 + p3 - p0), axis=1)
    bad = np.flatnonzero(deviation > tolerance * diagonal)
    if bad.size:
        k = int(bad[0])
        raise ConfigError(source, _where("face", k, lines),
                          f"a quad whose third corner is {deviation[k]:.3g} m off p1 + p3 - p0",
                          f"a parallelogram within {tolerance:g} x its diagonal "
                          f"({tolerance * diagonal[k]:.3g} m)")
    u, v = p1 - p0, p3 - p0
    area = np.linalg.norm(np.cross(u, v), axis=1)
    flat = np.flatnonzero(area <= 1e-12 * np.maximum(1.0, np.abs(np.hstack([u, v])).max(1,
                                                                          initial=0.0)) ** 2)
    if flat.size:
        k = int(flat[0])
        raise ConfigError(source, _where("face", k, lines), float(area[k]),
                          "a non-zero area (u = p1 - p0 and v = p3 - p0 not parallel)")
    return p0, u, v


def _vertices(reader, lines: list[int], limit: float, source: str) -> np.ndarray:
    """(V, 3) float64 vertices; ``lines``: the line of each ``v`` statement."""
    points = np.asarray(reader.GetAttrib().vertices, dtype=np.float64).reshape(-1, 3)
    bad = np.flatnonzero(~(np.abs(points) <= limit).all(axis=1))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(source, _where("vertex", k, lines), points[k].tolist(),
                          f"vertex coordinates within +-{limit:g}")
    return points


def _material_table(reader, mtl: str, source: str):
    materials = reader.GetMaterials()
    names = tuple(m.name for m in materials)
    albedo = np.array([list(m.diffuse) for m in materials], dtype=np.float64).reshape(-1, 3)
    for name, kd in zip(names, albedo):
        if not ((kd >= 0.0) & (kd <= 1.0)).all():
            raise ConfigError(source, f"material {name!r}: Kd", kd.tolist(),
                              "an albedo of 3 numbers in [0, 1]")
    return names, albedo, _emissions(mtl, names, source)


def read_mesh(path: Path, folder: Path, tolerance: float = DEFAULT_TOLERANCE,
              limit: float = 1e9) -> MeshFaces:
    """Reads the OBJ file ``path`` (and its ``mtllib`` files), all inside ``folder``.

    Args:
        path: the OBJ file, as named beside its scene (already checked inside ``folder``).
        folder: the scene file's folder; no file read may lead out of it.
        tolerance: the largest distance of a quad's third corner from the parallelogram of the
            other three, relative to its longest diagonal.
        limit: the largest magnitude of a coordinate (metres).
    Returns:
        The quads as parallelograms with their materials (``MeshFaces``).
    Raises:
        ConfigError: one line naming the file, the face (index and line) or key, what was found
            and what was expected: an unreadable or oversized file, a non-finite coordinate, a
            triangle or other polygon, a quad that is not a parallelogram, a face without a
            material, a missing material file or one outside ``folder``.
    """
    source = str(path)
    text = read_text(path, "Wavefront OBJ file")
    _check_vertices(text, source)
    mtl = _read_materials(text, path, folder)
    lines = [number for number, _ in _statement_lines(text, "f")]
    reader = _parse(text, mtl, source)
    corners, material, shapes = _quads(reader, path.stem, lines, source)
    names, albedo, emission = _material_table(reader, mtl, source)
    missing = np.flatnonzero((material < 0) | (material >= len(names)))
    if missing.size:
        k = int(missing[0])
        raise ConfigError(source, _where("face", k, lines), "no material",
                          "a material (usemtl naming one of the mtllib file) with Kd")
    points = _vertices(reader, [n for n, _ in _statement_lines(text, "v")], limit, source)
    origin, u, v = _parallelograms(points, corners, tolerance, lines, source)
    return MeshFaces(origin=origin, u=u, v=v, material=material, names=names, albedo=albedo,
                     emission=emission, shape=shapes, lines=np.asarray(lines[:len(corners)]))


def mesh_path(name: object, folder: Path, source: str) -> Path:
    """The mesh a scene file names (``mesh: room.obj``): a relative path inside ``folder``.

    Raises:
        ConfigError: not a non-empty string, or a path that leads out of ``folder``.
    """
    if not isinstance(name, str) or not name or not name.isprintable() or os.path.isabs(name):
        raise ConfigError(source, "mesh", name, "a relative path of a Wavefront OBJ file "
                          "beside the scene file")
    return _inside(folder / name, folder, source, "mesh", name)

