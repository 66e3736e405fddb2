"""Direct light on NumPy, float64 (ALGORITHM.md section 6).

E_direct at the centre of every compact leaf, from each area light sampled on a 4 x 4 grid of
sample centres, with two-sided visibility of the segment to each sample against all faces.
"""

from __future__ import annotations

import numpy as np

from backends.reference.linkgen import Tree
from backends.reference.patches import dot, patches
from framework.core.geometry import LightArrays, SceneGeometry
from framework.core.image import ray_parallelogram

SAMPLES_PER_SIDE = 4
SHADOW_OFFSET = 1e-5      # m, along the receiver normal, so a segment never hits its own face
LEAF_CHUNK = 2048         # leaves per block: bounds memory at 16 samples x F faces per leaf


def light_samples(lights: LightArrays) -> tuple[np.ndarray, ...]:
    """The 4 x 4 sample centres of every light, light-major.

    Returns:
        (point (S, 3), normal (S, 3), radiance (S, 3), area dA (S,)), float64, S = 16 NLt.
    """
    centre = (np.arange(SAMPLES_PER_SIDE) + 0.5) / SAMPLES_PER_SIDE
    a, b = (g.reshape(-1) for g in np.meshgrid(centre, centre, indexing="ij"))
    point = (lights.origin[:, None] + a[None, :, None] * lights.u[:, None]
             + b[None, :, None] * lights.v[:, None]).reshape(-1, 3)
    per_light = SAMPLES_PER_SIDE ** 2
    return (point, np.repeat(lights.normal, per_light, axis=0),
            np.repeat(lights.radiance, per_light, axis=0),
            np.repeat(lights.area / per_light, per_light))


def segments_blocked(start: np.ndarray, end: np.ndarray, geometry: SceneGeometry) -> np.ndarray:
    """Whether each segment ``start -> end`` ((N, 3) float64 each) crosses a face, from either
    side (the segment's open interior, t in (0, 1)). Returns (N,) bool."""
    faces = geometry.faces
    t, a, b = ray_parallelogram(start, end - start, faces.origin, faces.u, faces.v)
    crossing = (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
    return crossing.any(axis=1)


def _irradiance(geometry: SceneGeometry, centre: np.ndarray, normal: np.ndarray,
                samples: tuple[np.ndarray, ...]) -> np.ndarray:
    """E_direct at C receiver points (centre, normal: (C, 3)) from S light samples; (C, 3)."""
    point, light_normal, radiance, area = samples
    offset = point[None] - centre[:, None]                        # (C, S, 3)
    dist2 = dot(offset, offset)
    w = offset / np.sqrt(dist2)[..., None]
    cos_r = np.maximum(0.0, dot(w, normal[:, None]))
    cos_l = np.maximum(0.0, -dot(w, light_normal[None]))
    geometric = cos_r * cos_l / dist2 * area[None]
    lit = geometric > 0.0
    start = np.broadcast_to((centre + SHADOW_OFFSET * normal)[:, None], offset.shape)
    visible = np.zeros(lit.shape, dtype=bool)
    # Only segments that carry light need the visibility test.
    visible[lit] = ~segments_blocked(start[lit], np.broadcast_to(point[None], offset.shape)[lit],
                                     geometry)
    return np.einsum("cs,sk->ck", geometric * visible, radiance)


def direct_light(geometry: SceneGeometry, tree: Tree) -> np.ndarray:
    """E_direct per compact patch (ALGORITHM.md 6).

    Returns:
        (NP, 3) float64 irradiance in W/m^2 per unit radiance; zero at inner patches and when the
        scene has no lights.
    """
    num = tree.key.shape[0]
    direct = np.zeros((num, 3))
    leaves = np.flatnonzero(tree.first_child < 0)
    if geometry.lights.count == 0 or leaves.size == 0:
        return direct
    samples = light_samples(geometry.lights)
    leaf = patches(geometry.faces, geometry.tree, tree.key[leaves])
    for lo in range(0, leaves.size, LEAF_CHUNK):
        part = slice(lo, lo + LEAF_CHUNK)
        direct[leaves[part]] = _irradiance(geometry, leaf.centre[part], leaf.normal[part], samples)
    return direct
