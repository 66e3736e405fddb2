"""Images, the same for every backend: camera rays, host ray casting, patch outlines, tone mapping
and atomic PNG / raw writers (ALGORITHM.md section 7).

A backend's ``render`` only does the per-pixel work (nearest hit, tree descent, bin lookup,
smoothing) and may take its rays from ``camera_rays``. The framework draws patch outlines itself
(``outline_mask``, from the host CompactTree) over the tone-mapped image, so outlines look the same
whichever backend rendered the radiance.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from framework.core.atomic import OutputExistsError, write_file
from framework.core.geometry import SceneGeometry
from framework.core.scene import Camera, check_camera

GAMMA = 2.2
RAY_CHUNK = 1 << 16
OUTLINE_COLOUR = (20, 20, 20)


@functools.lru_cache(maxsize=8)
def camera_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """One ray through the centre of every pixel of a pinhole camera.

    Cached per camera (a fixed camera is the rule across the frames of an animation): the
    arrays are shared and read-only.

    Returns:
        (origin (3,), directions (height, width, 3)), float64 on the host; directions are unit
        vectors, row 0 is the top of the image.
    Raises:
        ConfigError: a camera ``check_camera`` refuses (``up`` zero or parallel to the view
            direction, non-finite vectors, an image too large), however it was built.
    """
    check_camera(camera)
    position = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half_height = math.tan(math.radians(camera.vertical_fov_deg) / 2.0)
    half_width = half_height * camera.width / camera.height
    x = ((np.arange(camera.width) + 0.5) / camera.width * 2.0 - 1.0) * half_width
    y = (1.0 - (np.arange(camera.height) + 0.5) / camera.height * 2.0) * half_height
    directions = (forward[None, None, :] + x[None, :, None] * right[None, None, :]
                  + y[:, None, None] * up[None, None, :])
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    for array in (position, directions):
        array.setflags(write=False)
    return position, directions


def ray_parallelogram(start: np.ndarray, direction: np.ndarray, origin: np.ndarray,
                      u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersections of N rays ``start + t direction`` with M parallelograms ``origin + a u + b v``.

    Args:
        start, direction: (N, 3) float64 (direction need not be unit).
        origin, u, v: (M, 3) float64.
    Returns:
        (t, a, b), each (N, M) float64; t is +inf where the ray is parallel to the plane.
    """
    normal = np.cross(u, v)
    norm2 = np.einsum("mi,mi->m", normal, normal)
    denom = direction @ normal.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("nmi,mi->nm", origin[None] - start[:, None], normal) / denom
    t = np.where(np.abs(denom) > 1e-300, t, np.inf)
    finite = np.where(np.isfinite(t), t, 0.0)
    rel = start[:, None] + finite[..., None] * direction[:, None] - origin[None]
    a = np.einsum("nmi,mi->nm", np.cross(rel, v[None]), normal) / norm2
    b = np.einsum("nmi,mi->nm", np.cross(u[None], rel), normal) / norm2
    return t, a, b


@dataclass(frozen=True)
class Hits:
    """Nearest front-facing hit of every pixel, (height, width) arrays on the host.

    Attributes:
        face: int64 face index, -1 where the ray hits no face (or a light first).
        a, b: float64 face parameters of the hit, in [0, 1] where face >= 0.
        light: int64 index of the light drawn at the pixel, -1 where none is nearer than the face.
    """

    face: np.ndarray
    a: np.ndarray
    b: np.ndarray
    light: np.ndarray


def _nearest(start: np.ndarray, direction: np.ndarray, origin: np.ndarray, u: np.ndarray,
             v: np.ndarray) -> tuple[np.ndarray, ...]:
    """Nearest hit among M parallelograms whose front (the u x v side) faces the ray.

    Returns:
        (index (N,) int64, -1 for none; t, a, b (N,) float64, t = +inf for none).
    """
    count = start.shape[0]
    if origin.shape[0] == 0:
        return np.full(count, -1), np.full(count, np.inf), np.zeros(count), np.zeros(count)
    t, a, b = ray_parallelogram(start, direction, origin, u, v)
    facing = (direction @ np.cross(u, v).T) < 0.0
    inside = facing & (t > 0.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
    t = np.where(inside, t, np.inf)
    index = np.argmin(t, axis=1)
    rows = np.arange(count)
    best = t[rows, index]
    return np.where(np.isfinite(best), index, -1), best, a[rows, index], b[rows, index]


def first_hits(geometry: SceneGeometry, camera: Camera) -> Hits:
    """Casts the camera's rays against the faces (back faces culled) and the lights (drawn only
    from their emitting side); host float64, in chunks of RAY_CHUNK rays."""
    position, directions = camera_rays(camera)
    flat = directions.reshape(-1, 3)
    faces, lights = geometry.faces, geometry.lights
    out = [np.empty(flat.shape[0], dtype) for dtype in (np.int64, np.float64, np.float64, np.int64)]
    for lo in range(0, flat.shape[0], RAY_CHUNK):
        d = flat[lo:lo + RAY_CHUNK]
        start = np.broadcast_to(position, d.shape)
        face, t_face, a, b = _nearest(start, d, faces.origin, faces.u, faces.v)
        light, t_light, _, _ = _nearest(start, d, lights.origin, lights.u, lights.v)
        light = np.where(t_light < t_face, light, -1)
        out[0][lo:lo + RAY_CHUNK] = np.where(light >= 0, -1, face)
        out[1][lo:lo + RAY_CHUNK], out[2][lo:lo + RAY_CHUNK] = a, b
        out[3][lo:lo + RAY_CHUNK] = light
    shape = directions.shape[:2]
    return Hits(*(x.reshape(shape) for x in out))


def deepest_patches(tree_offset: np.ndarray, key: np.ndarray, first_child: np.ndarray,
                    face: np.ndarray, a: np.ndarray,
                    b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Descends the compact tree from each face's root to the deepest patch containing (a, b).

    Args:
        tree_offset: (F + 1,) int64 perfect-tree offsets of the faces.
        key, first_child: (NP,) int64 of the compact tree (keys increasing, TREE order).
        face: (N,) int64, -1 for none; a, b: (N,) float64 in [0, 1].
    Returns:
        (patch (N,) int64 compact index, -1 where the face is missing or has no patch;
        level (N,) int64 of that patch).
    """
    level = np.zeros(face.shape, dtype=np.int64)
    if key.shape[0] == 0:
        return np.full(face.shape, -1, dtype=np.int64), level
    roots = tree_offset[np.maximum(face, 0)]
    slot = np.minimum(np.searchsorted(key, roots), key.shape[0] - 1)
    patch = np.where((face >= 0) & (key[slot] == roots), slot, -1)
    while True:
        child = np.where(patch >= 0, first_child[np.maximum(patch, 0)], -1)
        down = child >= 0
        if not down.any():
            return patch, level
        scale = 2.0 ** (level + 1)
        qa = np.minimum(np.floor(a * scale), scale - 1).astype(np.int64) & 1
        qb = np.minimum(np.floor(b * scale), scale - 1).astype(np.int64) & 1
        patch = np.where(down, child + qa + 2 * qb, patch)
        level = level + down


def outline_mask(patch: np.ndarray) -> np.ndarray:
    """Pixels on a patch boundary: where the patch differs from the pixel's right or lower
    neighbour (one-pixel lines, as the paper's Figure 6 a, b, d, e).

    Args:
        patch: (height, width) int64 compact patch index per pixel, -1 for none.
    Returns:
        (height, width) bool.
    """
    mask = np.zeros(patch.shape, dtype=bool)
    mask[:, :-1] |= patch[:, :-1] != patch[:, 1:]
    mask[:-1, :] |= patch[:-1, :] != patch[1:, :]
    return mask & (patch >= 0)


def patch_image(geometry: SceneGeometry, tree: Any, camera: Camera) -> np.ndarray:
    """Compact patch index seen at every pixel, (height, width) int64, -1 for none; ``tree`` is
    a host CompactTree (or any object with ``key`` and ``first_child``)."""
    hits = first_hits(geometry, camera)
    patch, _ = deepest_patches(geometry.tree.offset, tree.key, tree.first_child,
                               hits.face.reshape(-1), hits.a.reshape(-1), hits.b.reshape(-1))
    return patch.reshape(hits.face.shape)


def tone_map(radiance: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """``round(255 clamp(exposure L, 0, 1)^(1/2.2))`` to 8 bits.

    Evaluated in float32 (a frame's display step, on the host): a value within float32 rounding
    of a level's boundary may land one level from the float64 result.

    Args:
        radiance: (height, width, 3) linear RGB, any float dtype.
    Returns:
        (height, width, 3) uint8.
    """
    display = np.multiply(radiance, np.float32(exposure), dtype=np.float32)
    np.clip(display, 0.0, 1.0, out=display)
    np.power(display, np.float32(1.0 / GAMMA), out=display)
    display *= np.float32(255.0)
    display += np.float32(0.5)
    return display.astype(np.uint8)


def pixels_into(out: np.ndarray | None, pixels: np.ndarray) -> np.ndarray:
    """``pixels`` ((height, width, 3) uint8) written into ``out`` (an array of that shape and
    dtype) and ``out`` returned; ``pixels`` itself where ``out`` is None."""
    if out is None:
        return pixels
    np.copyto(out, pixels)
    return out


def draw_outlines(pixels: np.ndarray, mask: np.ndarray,
                  colour: tuple[int, int, int] = OUTLINE_COLOUR) -> np.ndarray:
    """Copy of ``pixels`` ((H, W, 3) uint8) with ``colour`` where ``mask`` ((H, W) bool) is set."""
    out = pixels.copy()
    out[mask] = colour
    return out


def atomic_write(path: str | Path, write: Callable[[Any], None], force: bool = False) -> Path:
    """Writes a file through ``write(binary file object)`` atomically
    (``framework.core.atomic.write_file``).

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is False, or it is not a regular file.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force to overwrite it")
    return write_file(path, write)


def write_png(path: str | Path, pixels: np.ndarray, force: bool = False) -> Path:
    """Writes (H, W, 3) uint8 sRGB pixels as a PNG (Pillow, maximum compression)."""
    from PIL import Image

    image = Image.fromarray(np.ascontiguousarray(pixels), mode="RGB")
    return atomic_write(path, lambda stream: image.save(stream, format="PNG", optimize=True), force)


def write_raw(path: str | Path, radiance: np.ndarray, force: bool = False) -> Path:
    """Writes linear radiance as an (H, W, 3) float32 ``.npy``."""
    data = np.asarray(radiance, dtype=np.float32)
    return atomic_write(path, lambda stream: np.save(stream, data), force)
