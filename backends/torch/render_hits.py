"""Nearest hits of a pinhole camera's rays by screen tiles: each tile of TILE x TILE pixels tests
only the parallelograms that meet its frustum, so a frame's ray tests grow with the pixels a
face covers rather than with pixels times faces.

A tile's rays are the directions of a planar grid, so they lie in the convex cone of its four
corner rays; a parallelogram all of whose corners are outside one of that cone's four planes
(by more than ``FRUSTUM_MARGIN`` of their distance) cannot be hit by any of them. The tests of
the remaining (ray, parallelogram) pairs are ``render._nearest_chunk``'s float32 operations,
element by element, and each ray keeps its smallest ``(t, index)``: the same hit, bit for bit,
as the test of every ray against every parallelogram.
"""

from __future__ import annotations

import functools

import torch

from backends.torch.patch import dot
from backends.torch.scene import INDEX, gather

TILE = 16                  # pixels on a tile's side
FRUSTUM_MARGIN = 1e-4      # of a corner's distance: float32 rays and corners stay inside
PAIR_ELEMENTS = 1 << 20    # (ray, parallelogram) tests per block: bounds the temporaries
CULL_TILES = 64            # tiles per block of the frustum test
_NO_HIT = torch.iinfo(torch.int64).max


@functools.lru_cache(maxsize=4)
def tile_pixels(height: int, width: int, device: torch.device) -> torch.Tensor:
    """(tiles, TILE * TILE) int64 pixel indices (row-major image) of every tile, tiles
    row-major; a tile at the image's right or bottom edge repeats its last column or row."""
    local = torch.arange(TILE, dtype=INDEX, device=device)
    rows = (torch.arange(0, height, TILE, dtype=INDEX, device=device)[:, None] + local)
    cols = (torch.arange(0, width, TILE, dtype=INDEX, device=device)[:, None] + local)
    rows, cols = rows.clamp(max=height - 1), cols.clamp(max=width - 1)
    pixels = rows[:, None, :, None] * width + cols[None, :, None, :]   # (ty, tx, TILE, TILE)
    return pixels.reshape(-1, TILE * TILE)


def _frustum_planes(direction: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """(tiles, 4, 3) float64 unit normals of each tile's cone of rays, pointing inwards, from
    its corner rays ((N, 3) ``direction``, ``tile_pixels``); zero where two corners coincide."""
    corner = pixels[:, [0, TILE - 1, TILE * TILE - 1, TILE * (TILE - 1)]]
    ray = direction.to(torch.float64)[corner]                          # (tiles, 4, 3) cyclic
    normal = torch.linalg.cross(ray, ray.roll(-1, dims=1), dim=-1)
    inward = torch.sign(dot(normal, ray.sum(dim=1, keepdim=True)))
    length = torch.linalg.vector_norm(normal, dim=-1).clamp(min=1e-300)
    return normal * (inward / length).unsqueeze(-1)


def tile_candidates(start: torch.Tensor, direction: torch.Tensor, pixels: torch.Tensor,
                    origin: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """(P, 2) int64 (tile, parallelogram) pairs whose frustum test passes, tile-major.

    Args:
        start: (3,) float32 camera position; direction: (N, 3) float32 rays;
        pixels: ``tile_pixels``; origin, u, v: (M, 3) float32 parallelograms.
    """
    base = (origin - start).to(torch.float64)
    edge_u, edge_v = u.to(torch.float64), v.to(torch.float64)
    corners = torch.stack([base, base + edge_u, base + edge_v, base + edge_u + edge_v], dim=1)
    corners = corners.reshape(-1, 3).T                                 # (3, M * 4)
    slack = -FRUSTUM_MARGIN * torch.linalg.vector_norm(corners, dim=0).view(-1, 4)
    planes = _frustum_planes(direction, pixels)
    kept = []
    for lo in range(0, planes.shape[0], CULL_TILES):
        side = (planes[lo:lo + CULL_TILES] @ corners).view(-1, 4, base.shape[0], 4)
        outside = (side < slack).all(dim=-1).any(dim=1)                # (tiles, M)
        kept.append(~outside)
    return torch.nonzero(torch.cat(kept))


def _hit_terms(start, direction, origin, u, v, normal, norm2, numerator):
    """``render._nearest_chunk``'s t, a, b and inside test for K (ray, parallelogram) pairs:
    every argument but ``start`` (3,) gathered per pair, (K, 3) or (K,) float32."""
    denom = dot(direction, normal)
    t = numerator / denom
    hit = start + t.unsqueeze(-1) * direction - origin
    a = dot(torch.linalg.cross(hit, v, dim=-1), normal) / norm2
    b = dot(torch.linalg.cross(u, hit, dim=-1), normal) / norm2
    inside = (denom < 0.0) & (t > 0.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
    return t, a, b, inside


def tiled_nearest_hits(start: torch.Tensor, direction: torch.Tensor, pixels: torch.Tensor,
                       origin: torch.Tensor, u: torch.Tensor,
                       v: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``render.nearest_hits`` of a camera's N rays, testing each tile's candidates only.

    Args:
        start: (3,) float32; direction: (N, 3) float32 rays of an image; pixels:
            ``tile_pixels`` of that image; origin, u, v: (M, 3) float32, M >= 1.
    Returns:
        (index (N,) int64, -1 for none; t, a, b (N,) float32, t = +inf for none).
    """
    normal = torch.linalg.cross(u, v, dim=-1)
    table = (origin, u, v, normal)
    norm2, numerator = dot(normal, normal), ((origin - start) * normal).sum(dim=1)
    pairs = tile_candidates(start, direction, pixels, origin, u, v)
    best = torch.full((direction.shape[0],), _NO_HIT, dtype=INDEX, device=direction.device)
    block = max(1, PAIR_ELEMENTS // pixels.shape[1])
    for lo in range(0, pairs.shape[0], block):
        tile, target = pairs[lo:lo + block].unbind(1)
        ray = pixels[tile].reshape(-1)
        target = target.repeat_interleave(pixels.shape[1])
        t, _, _, inside = _hit_terms(start, gather(direction, ray),
                                     *(gather(c, target) for c in table),
                                     gather(norm2, target), gather(numerator, target))
        bits = t.view(torch.int32).to(INDEX) << 32 | target
        best.scatter_reduce_(0, ray, torch.where(inside, bits, _NO_HIT), "amin")
    found = best != _NO_HIT
    index = torch.where(found, best & 0xFFFFFFFF, 0)
    t, a, b, _ = _hit_terms(start, direction, *(gather(c, index) for c in table),
                            gather(norm2, index), gather(numerator, index))
    return (torch.where(found, index, -1), torch.where(found, t, torch.inf), a, b)
