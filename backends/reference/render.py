"""Rendering on NumPy, float64 (ALGORITHM.md section 7): the per-pixel work.

The reference's device is the host, so it takes the framework's host ray cast
(``framework.core.image.first_hits``) and tree descent (``deepest_patches``) as they are, and adds the
bin lookup towards the camera and the optional bilinear smoothing of leaf values.
"""

from __future__ import annotations

import numpy as np

from backends.reference.light import LightState
from backends.reference.patch import front_bin
from backends.reference.scene import ReferenceScene, Tree
from framework.toolkit import Camera, RenderOptions, camera_rays, deepest_patches, first_hits


def _lookup(exitant: np.ndarray, patch: np.ndarray, front: np.ndarray) -> np.ndarray:
    """Lout[patch, front] ((N, 3) float64) of an (NP, n/2, 3) Lout, or Lout[patch] of the
    sparse storage's (NP, 3); zero where patch is -1 (also for an empty tree)."""
    if exitant.shape[0] == 0:
        return np.zeros((patch.shape[0], 3))
    at = np.maximum(patch, 0)
    value = exitant[at] if exitant.ndim == 2 else exitant[at, front]
    return np.where((patch >= 0)[:, None], value, 0.0)


def _smoothed(scene: ReferenceScene, tree: Tree, exitant: np.ndarray, face: np.ndarray,
              a: np.ndarray, b: np.ndarray, level: np.ndarray, front: np.ndarray) -> np.ndarray:
    """Bilinear interpolation in face parameter space between the values at the centres of the
    4 nearest cells of the hit leaf's own level (cells clamped to the face, so light never
    crosses a face edge); each cell centre takes the deepest patch containing it.

    Args:
        face, level, front: (N,) int64; a, b: (N,) float64. Returns (N, 3) float64.
    """
    cells = 2.0 ** level
    ca, cb = a * cells - 0.5, b * cells - 0.5
    ia, ib = np.floor(ca), np.floor(cb)
    fa, fb = ca - ia, cb - ib
    total = np.zeros((face.shape[0], 3))
    for da, wa in ((0, 1.0 - fa), (1, fa)):
        for db, wb in ((0, 1.0 - fb), (1, fb)):
            sa = (np.clip(ia + da, 0, cells - 1) + 0.5) / cells
            sb = (np.clip(ib + db, 0, cells - 1) + 0.5) / cells
            patch, _ = deepest_patches(scene.geometry.tree.offset, tree.key, tree.first_child, face,
                                       sa, sb)
            total += (wa * wb)[:, None] * _lookup(exitant, patch, front)
    return total


def render(scene: ReferenceScene, tree: Tree, light: LightState, camera: Camera,
           options: RenderOptions) -> np.ndarray:
    """Linear RGB radiance seen through every pixel centre.

    Faces show Lout of the deepest patch containing the hit, in the front bin towards the camera
    (bilinearly smoothed if ``options.smooth``); lights show their radiance; misses are black.
    ``options.outlines`` is drawn by the framework (``framework.core.image``), not here.

    Returns:
        (height, width, 3) float32 on the host.
    """
    _, directions = camera_rays(camera)
    hits = first_hits(scene.geometry, camera)
    face, a, b = hits.face.reshape(-1), hits.a.reshape(-1), hits.b.reshape(-1)
    view = -directions.reshape(-1, 3)
    frame = np.maximum(face, 0)
    faces = scene.geometry.faces
    front = front_bin(view, faces.tangent[frame], faces.bitangent[frame], faces.normal[frame],
                      scene.geometry.bins.k)
    offset = scene.geometry.tree.offset
    patch, level = deepest_patches(offset, tree.key, tree.first_child, face, a, b)
    if options.smooth:
        value = _smoothed(scene, tree, light.exitant, face, a, b, level, front)
        value = np.where((patch >= 0)[:, None], value, 0.0)
    else:
        value = _lookup(light.exitant, patch, front)
    hit_light = hits.light.reshape(-1)
    if scene.geometry.lights.count:
        radiance = scene.geometry.lights.radiance[np.maximum(hit_light, 0)]
        value = np.where((hit_light >= 0)[:, None], radiance, value)
    return value.reshape(camera.height, camera.width, 3).astype(np.float32)
