"""A path-traced reference image of a scene: Mitsuba 3 (CPU ``scalar_rgb``), cached by content.

The scene is converted face by face: every parallelogram ``origin + a u + b v`` becomes a
two-triangle mesh whose front is ``u x v`` with a one-sided diffuse BSDF of its albedo (black
from behind, like a face of the link hierarchy, which receives light only on its front and
occludes from both sides) and an area emitter where it has emission; a light is a one-sided
area emitter on a black mesh. The camera is the scene's pinhole (``framework.core.image``): a
``perspective`` sensor with the vertical fov, a box pixel filter (the mean over a pixel is its
centre's value for a smooth image) and a linear RGB float film.

linkbench culls back faces for camera rays only. The sensor's near clip plane is put just behind
every face seen from behind that lies wholly in front of the nearest visible face (the front
wall of the canonical box, seen from outside); pixels where some other back face stands between
the camera and linkbench's first hit are flagged in ``occluded`` so the metrics mask them.

Mitsuba's ``max_depth`` counts path segments: 1 shows emitters, 2 adds direct light, ``K + 2``
is direct light and K bounces (``depth_for_bounces``). Images are cached as ``.npz`` under
``reference_cache.cache_directory() / "pathtraced"``, keyed by a digest of the scene's content,
camera, samples, depth, seed and the Mitsuba version.
"""

from __future__ import annotations

import dataclasses
import importlib
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from framework.core.errors import LinkbenchError
from framework.core.geometry import face_arrays
from framework.core.image import camera_rays, ray_parallelogram
from framework.core.scene import Camera, Scene
from framework.harness.gate.reference_cache import cache_directory, cached_arrays
from framework.harness.sweep.resolved import digest_of, scene_digest

VARIANT = "scalar_rgb"
INSTALL_HINT = ("the path-traced reference needs Mitsuba 3: pip install 'linkbench[quality]' "
                "(or pip install 'mitsuba>=3.5')")
CONVERTER_VERSION = 1  # bump when the scene conversion changes what is rendered


class MitsubaMissingError(LinkbenchError):
    """Mitsuba 3 is not installed; the message says how to install it."""


def load_mitsuba() -> Any:
    """The ``mitsuba`` module with the ``scalar_rgb`` variant set.

    Raises:
        MitsubaMissingError: mitsuba is not installed or lacks the variant.
    """
    try:
        mitsuba = importlib.import_module("mitsuba")
    except ModuleNotFoundError as error:
        raise MitsubaMissingError(INSTALL_HINT) from error
    if VARIANT not in mitsuba.variants():
        raise MitsubaMissingError(f"mitsuba {mitsuba.__version__} lacks the {VARIANT} variant; "
                                  + INSTALL_HINT)
    mitsuba.set_variant(VARIANT)
    return mitsuba


def depth_for_bounces(scene: Scene, bounces: int) -> int:
    """Mitsuba's ``max_depth`` for linkbench's K bounces: K + 2 with lights (direct light is
    E_direct, computed before the bounces), K + 1 when only faces emit (their emission is in
    the initial Lout, so the first bounce already gathers it).

    A scene with both lights and emissive faces gets K + 2: its faces' emission is then
    followed one bounce further by the path tracer than by linkbench.
    """
    return bounces + (2 if scene.lights else 1)


@dataclasses.dataclass(frozen=True)
class PathTraced:
    """A path-traced reference image.

    Attributes:
        radiance: (height, width, 3) float32 linear RGB, host.
        occluded: (height, width) bool, pixels where a face seen from behind hides linkbench's
            first hit from the path tracer (to be masked).
        cached: True when read from the cache.
    """

    radiance: np.ndarray
    occluded: np.ndarray
    cached: bool = False


def _obj_text(origin: Any, u: Any, v: Any) -> str:
    o, u, v = (np.asarray(x, dtype=np.float64) for x in (origin, u, v))
    corners = (o, o + u, o + u + v, o + v)  # counter-clockwise around u x v
    lines = ["v " + " ".join(repr(float(x)) for x in p) for p in corners]
    return "\n".join(lines + ["f 1 2 3", "f 1 3 4", ""])


def _rgb(values: Any) -> dict[str, Any]:
    return {"type": "rgb", "value": [float(x) for x in values]}


def _shapes(scene: Scene, folder: Path) -> dict[str, Any]:
    """Mitsuba dictionaries of the faces and lights, their OBJ files written under ``folder``."""
    shapes: dict[str, Any] = {}
    parts = [(f"face{i}", f, f.albedo, f.emission) for i, f in enumerate(scene.faces)]
    parts += [(f"light{i}", light, (0.0, 0.0, 0.0), light.radiance)
              for i, light in enumerate(scene.lights)]
    for name, part, albedo, emission in parts:
        path = folder / f"{name}.obj"
        path.write_text(_obj_text(part.origin, part.u, part.v))
        shape = {"type": "obj", "filename": str(path), "face_normals": True,
                 "bsdf": {"type": "diffuse", "reflectance": _rgb(albedo)}}
        if max(emission) > 0.0:
            shape["emitter"] = {"type": "area", "radiance": _rgb(emission)}
        shapes[name] = shape
    return shapes


def _planar_depth(points: np.ndarray, camera: Camera) -> np.ndarray:
    position = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - position
    return (points - position) @ (forward / np.linalg.norm(forward))


def _culled_geometry(scene: Scene, camera: Camera) -> tuple[float, np.ndarray]:
    """The near clip distance and the pixels a remaining back face hides (see module doc).

    Returns:
        (near clip, planar distance along the view axis; occluded (height, width) bool).
    """
    faces = face_arrays(scene)
    position, directions = camera_rays(camera)
    flat = directions.reshape(-1, 3)
    start = np.broadcast_to(position, flat.shape)
    t, a, b = ray_parallelogram(start, flat, faces.origin, faces.u, faces.v)
    inside = (t > 0) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    front = (flat @ np.cross(faces.u, faces.v).T) < 0
    forward = np.asarray(camera.look_at, dtype=np.float64) - position
    forward /= np.linalg.norm(forward)
    planar = t * (flat @ forward)[:, None]
    first = np.where(inside & front, planar, np.inf).min(axis=1)
    nearest = first[np.isfinite(first)].min() if np.isfinite(first).any() else np.inf
    corners = np.stack([faces.origin, faces.origin + faces.u, faces.origin + faces.v,
                        faces.origin + faces.u + faces.v], axis=1)
    far_corner = _planar_depth(corners.reshape(-1, 3), camera).reshape(-1, 4).max(axis=1)
    behind = np.einsum("fi,fi->f", position[None] - faces.origin, np.cross(faces.u, faces.v)) < 0
    clipped = behind & (far_corner <= nearest + 1e-9 * max(1.0, abs(nearest)))
    near = 1e-4 if not clipped.any() else float(far_corner[clipped].max()) + 1e-6
    blocking = inside & ~front & ~clipped[None] & (planar > near) & (planar < first[:, None])
    return near, blocking.any(axis=1).reshape(directions.shape[:2])


def _sensor(camera: Camera, near: float, samples: int, seed: int) -> dict[str, Any]:
    mitsuba = load_mitsuba()
    transform = mitsuba.ScalarTransform4f().look_at(origin=list(camera.position),
                                                    target=list(camera.look_at),
                                                    up=list(camera.up))
    return {"type": "perspective", "fov_axis": "y", "fov": float(camera.vertical_fov_deg),
            "near_clip": near, "far_clip": 1e7, "to_world": transform,
            "sampler": {"type": "independent", "sample_count": samples, "seed": seed},
            "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                     "pixel_format": "rgb", "component_format": "float32",
                     "rfilter": {"type": "box"}}}


def render_mitsuba(scene: Scene, camera: Camera, samples: int, depth: int,
                   seed: int = 0) -> PathTraced:
    """Path-traces ``scene`` through ``camera`` (no cache).

    Args:
        samples: samples per pixel; depth: Mitsuba ``max_depth`` (``depth_for_bounces``).
    Returns:
        PathTraced (radiance float32 (H, W, 3)).
    Raises:
        MitsubaMissingError: Mitsuba 3 is not installed.
    """
    mitsuba = load_mitsuba()
    near, occluded = _culled_geometry(scene, camera)
    with tempfile.TemporaryDirectory(prefix="linkbench-mitsuba-") as folder:
        description = {"type": "scene", "sensor": _sensor(camera, near, samples, seed),
                       "integrator": {"type": "path", "max_depth": depth, "hide_emitters": False},
                       **_shapes(scene, Path(folder))}
        loaded = mitsuba.load_dict(description)
        image = np.asarray(mitsuba.render(loaded, spp=samples, seed=seed), dtype=np.float32)
    return PathTraced(radiance=image[..., :3].copy(), occluded=occluded)


def reference_key(scene: Scene, camera: Camera, samples: int, depth: int, seed: int) -> str:
    """The cache key: a digest of the content, the camera and the renderer's settings."""
    mitsuba = load_mitsuba()
    return digest_of({"scene": scene_digest(scene), "camera": dataclasses.asdict(camera),
                      "samples": samples, "depth": depth, "seed": seed, "variant": VARIANT,
                      "mitsuba": mitsuba.__version__, "converter": CONVERTER_VERSION})


def _cache_path(key: str) -> Path | None:
    root = cache_directory()
    return None if root is None else root / "pathtraced" / f"{key}.npz"


def path_traced(scene: Scene, camera: Camera, samples: int, depth: int,
                seed: int = 0) -> PathTraced:
    """``render_mitsuba`` through the on-disk cache (``LINKBENCH_CACHE=off``: no cache).

    A cache file that cannot be read is rendered again and replaced.

    Raises:
        MitsubaMissingError: Mitsuba 3 is not installed.
    """
    path = _cache_path(reference_key(scene, camera, samples, depth, seed))
    result, read = cached_arrays(
        path, lambda: render_mitsuba(scene, camera, samples, depth, seed),
        lambda traced: {"radiance": traced.radiance, "occluded": traced.occluded},
        lambda arrays: PathTraced(arrays["radiance"], arrays["occluded"]))
    return dataclasses.replace(result, cached=read)
