"""Direct light in torch, float32 (ALGORITHM.md section 6).

E_direct at the centre of every compact leaf from each area light, sampled on a 4 x 4 grid of
sample centres, with two-sided visibility of the segment to each sample against all faces.
"""

from __future__ import annotations

import numpy as np
import torch

from backends.torch.linkgen import Tree, dot
from backends.torch.scene import FLOAT, TorchScene

SAMPLES_PER_SIDE = 4
SHADOW_OFFSET = 1e-5       # m, along the receiver normal, so a segment never hits its own face
BLOCK_ELEMENTS = 1 << 22   # leaves x samples x faces per block: bounds the memory of the test


def light_samples(scene: TorchScene) -> tuple[torch.Tensor, ...]:
    """The 4 x 4 sample centres of every light, light-major (host float64, rounded once).

    Returns:
        (point (S, 3), normal (S, 3), radiance (S, 3), area dA (S,)), float32, S = 16 NLt.
    """
    lights = scene.geometry.lights
    centre = (np.arange(SAMPLES_PER_SIDE) + 0.5) / SAMPLES_PER_SIDE
    a, b = (g.reshape(-1) for g in np.meshgrid(centre, centre, indexing="ij"))
    point = (lights.origin[:, None] + a[None, :, None] * lights.u[:, None]
             + b[None, :, None] * lights.v[:, None]).reshape(-1, 3)
    per_light = SAMPLES_PER_SIDE ** 2
    arrays = (point, np.repeat(lights.normal, per_light, axis=0),
              np.repeat(lights.radiance, per_light, axis=0),
              np.repeat(lights.area / per_light, per_light))
    return tuple(torch.as_tensor(x).to(device=scene.device, dtype=FLOAT) for x in arrays)


def segments_blocked(scene: TorchScene, start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    """Whether each segment ``start -> end`` ((..., 3) float32 each) crosses a face, from either
    side (its open interior, t in (0, 1)). Returns (...) bool."""
    faces = scene.faces
    normal = torch.linalg.cross(faces.u, faces.v, dim=-1)           # (F, 3), unnormalised
    norm2 = dot(normal, normal)
    direction = (end - start).unsqueeze(-2)                          # (..., 1, 3)
    rel = faces.origin - start.unsqueeze(-2)                         # (..., F, 3)
    denom = dot(direction, normal)
    t = dot(rel, normal) / denom
    hit = -rel + t.unsqueeze(-1) * direction                         # hit - origin
    a = dot(torch.linalg.cross(hit, faces.v.expand_as(hit), dim=-1), normal) / norm2
    b = dot(torch.linalg.cross(faces.u.expand_as(hit), hit, dim=-1), normal) / norm2
    crossing = (denom != 0.0) & (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0)
    return (crossing & (b >= 0.0) & (b <= 1.0)).any(dim=-1)


def _irradiance(scene: TorchScene, centre: torch.Tensor, normal: torch.Tensor,
                samples: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """E_direct at C receiver points (centre, normal: (C, 3) float32) from S samples; (C, 3)."""
    point, light_normal, radiance, area = samples
    offset = point.unsqueeze(0) - centre.unsqueeze(1)                # (C, S, 3)
    dist2 = dot(offset, offset)
    w = offset / dist2.sqrt().unsqueeze(-1)
    cos_r = dot(w, normal.unsqueeze(1)).clamp(min=0.0)
    cos_l = (-dot(w, light_normal.unsqueeze(0))).clamp(min=0.0)
    geometric = cos_r * cos_l / dist2 * area
    start = (centre + SHADOW_OFFSET * normal).unsqueeze(1).expand_as(offset)
    visible = ~segments_blocked(scene, start, point.unsqueeze(0).expand_as(offset))
    return (geometric * visible) @ radiance


def direct_light(scene: TorchScene, tree: Tree) -> torch.Tensor:
    """E_direct per compact patch (ALGORITHM.md 6), in blocks of leaves.

    Returns:
        (NP, 3) float32 irradiance per unit radiance; zero at inner patches and when the scene
        has no lights.
    """
    direct = torch.zeros((tree.num_patches, 3), dtype=FLOAT, device=scene.device)
    if scene.geometry.lights.count == 0:
        return direct
    leaves = torch.nonzero(tree.first_child < 0).squeeze(1)
    samples = light_samples(scene)
    key = tree.key[leaves]
    centre, normal = scene.nodes.centre[key], scene.faces.normal[scene.nodes.face[key]]
    block = max(1, BLOCK_ELEMENTS // (samples[0].shape[0] * scene.num_faces))
    for lo in range(0, int(leaves.shape[0]), block):
        part = slice(lo, lo + block)
        direct[leaves[part]] = _irradiance(scene, centre[part], normal[part], samples)
    return direct
