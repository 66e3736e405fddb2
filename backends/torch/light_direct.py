"""Direct light in torch (ALGORITHM.md section 6): E_direct at the centre of every compact leaf
from each area light, sampled on a 4 x 4 grid of sample centres, with two-sided visibility of
the segment to each sample against all faces. The light's cosines are float32, the shadow
segments float64 (``GEOMETRY``), as the reference's. The samples and the faces' planes are
tables of the uploaded scene (``LightTable``): a frame's direct light reads nothing from the
host.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from backends.torch import device_graphs
from backends.torch.device_graphs import addresses
from backends.torch.light import StatePool
from backends.torch.patch import dot
from backends.torch.scene import TorchScene, Tree, whole
from framework.toolkit import SceneGeometry

SHADOW_OFFSET = 1e-5       # m, along the receiver normal, so a segment never hits its own face
BLOCK_ELEMENTS = 1 << 22   # leaves x samples x faces per block: bounds the memory of the test


def plane_arrays(geometry: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """What the shadow test needs of the faces, float64 host arrays from the host's faces.

    With n = u x v, A = (v x n) / |n|^2 and B = (n x u) / |n|^2, a point x of a face's plane
    has parameters a = (x - o) . A and b = (x - o) . B (the triple products of
    ``framework.core.image.ray_parallelogram``), so a segment's crossing of every face comes
    from two small matrix products.

    Returns:
        (planes (3F, 3): the rows n, A, B of every face, the columns of the projection; offsets
        (3F,): o . n, o . A, o . B).
    """
    faces = geometry.faces
    normal = np.cross(faces.u, faces.v)
    norm2 = np.einsum("fi,fi->f", normal, normal)[:, None]
    columns = np.concatenate([normal, np.cross(faces.v, normal) / norm2,
                              np.cross(normal, faces.u) / norm2])
    offsets = np.einsum("fi,fi->f", np.tile(faces.origin, (3, 1)), columns)
    return columns, offsets


def segments_blocked(planes: tuple[torch.Tensor, torch.Tensor], start: torch.Tensor,
                     end: torch.Tensor) -> torch.Tensor:
    """Whether each segment from ``start[c]`` to ``end[s]`` ((C, 3) and (S, 3) GEOMETRY)
    crosses a face (closed parallelogram, ``plane_arrays``), from either side, within its open
    interior t in (0, 1). Returns (C, S) bool.

    Both ends are projected on the faces' planes once ((C, 3F) and (S, 3F) products); a
    segment's plane distances are their differences."""
    columns, offsets = planes
    faces = offsets.shape[0] // 3

    def projected(points: torch.Tensor) -> torch.Tensor:            # (3, N, F): n, A, B
        return (points @ columns).view(-1, 3, faces).transpose(0, 1)

    from_start = projected(start)
    at_start = (from_start - offsets.view(3, 1, faces)).unsqueeze(2)  # (3, C, 1, F)
    along = projected(end).unsqueeze(1) - from_start.unsqueeze(2)     # (3, C, S, F)
    denom = along[0]
    t = -at_start[0] / denom                                          # (C, S, F)
    a = at_start[1] + t * along[1]
    b = at_start[2] + t * along[2]
    crossing = (denom != 0.0) & (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0)
    return (crossing & (b >= 0.0) & (b <= 1.0)).any(dim=-1)


def _irradiance(scene: TorchScene, key: torch.Tensor, samples: tuple[torch.Tensor, ...],
                planes: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """E_direct at the centres of C leaves (TREE keys ``key``, (C,) int64) from S samples;
    (C, 3) float32. The light's geometry is float32, the shadow segments GEOMETRY."""
    point, light_normal, radiance, area, point64 = samples
    face = scene.nodes.face[key]
    centre, normal = scene.nodes.centre[key], scene.faces.normal[face]
    offset = point.unsqueeze(0) - centre.unsqueeze(1)                # (C, S, 3)
    dist2 = dot(offset, offset)
    w = offset / dist2.sqrt().unsqueeze(-1)
    cos_r = dot(w, normal.unsqueeze(1)).clamp(min=0.0)
    cos_l = (-dot(w, light_normal.unsqueeze(0))).clamp(min=0.0)
    geometric = cos_r * cos_l / dist2 * area
    start = scene.nodes.centre64[key] + SHADOW_OFFSET * scene.faces.normal64[face]
    return (geometric * ~segments_blocked(planes, start, point64)) @ radiance


def direct_light(pool: StatePool, scene: TorchScene, tree: Tree) -> torch.Tensor:
    """E_direct per compact patch (ALGORITHM.md 6), in blocks of leaves, into ``pool``'s array
    for ``tree``; on CUDA replayed from the pool's graphs where the same tensors come again
    (``direct_key``: the frames of a moving scene in fast mode bring the same ones).

    Returns:
        (C, 3) float32 irradiance per unit radiance, the first NP rows valid (the pool's room
        for the tree); zero at inner patches and when the scene has no lights.
    """
    direct, leaves = pool.direct(scene, tree), pool.walk(scene, tree).leaves
    if not device_graphs.captures_on(scene.device):
        return _fill(scene, tree.key, leaves, direct)
    key = whole(tree.key)  # a planned tree's keys are a cut of one buffer for every frame
    return pool.graphs.run(direct_key(scene, key, leaves, direct), scene.device,
                           functools.partial(_fill, scene, key, leaves, direct))


def direct_key(scene: TorchScene, key: torch.Tensor, leaves: torch.Tensor,
               direct: torch.Tensor) -> tuple:
    """Everything direct light reads and writes: (device, the layout's sizes, the address and
    shape of the posed buffer, the node faces, the compact keys, the leaves and E_direct)."""
    geometry = scene.geometry
    return ("direct", str(scene.device), geometry.faces.count, geometry.lights.count,
            addresses([scene.posed, scene.nodes.face, key, leaves, direct]))


def _fill(scene: TorchScene, key: torch.Tensor, leaves: torch.Tensor,
          direct: torch.Tensor) -> torch.Tensor:
    """``direct`` ((C, 3) float32) zeroed, then E_direct at ``leaves`` ((L,) int64 compact
    indices; ``key`` (C,) int64 their TREE keys by compact index). Returns ``direct``."""
    direct.zero_()
    if scene.geometry.lights.count == 0:
        return direct
    lights = scene.lights
    samples = (lights.sample_point, lights.sample_normal, lights.sample_radiance,
               lights.sample_area, lights.sample_point64)
    planes = (lights.face_planes.T, lights.face_offsets)
    leaf_key = key[leaves]
    block = max(1, BLOCK_ELEMENTS // (samples[0].shape[0] * scene.num_faces))
    for lo in range(0, int(leaves.shape[0]), block):
        part = slice(lo, lo + block)
        direct[leaves[part]] = _irradiance(scene, leaf_key[part], samples, planes)
    return direct
