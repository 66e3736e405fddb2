"""Patch geometry, directional bins and the point-to-polygon form factor (float64, NumPy).

The living definition of ALGORITHM.md sections 2-4 formulas; every function is vectorised over a
leading axis of N patches or links.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from framework.toolkit import FaceArrays, PerfectTree, decode

# Corner order (i, j), (i+1, j), (i+1, j+1), (i, j+1), as offsets in units of the patch size.
CORNER_OFFSETS = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)


@dataclass(frozen=True)
class Patches:
    """Geometry of N patches (float64, host).

    Attributes:
        face, level: (N,) int64.
        corners: (N, 4, 3) in the order (i, j), (i+1, j), (i+1, j+1), (i, j+1).
        centre: (N, 3).
        area: (N,).
        normal, tangent, bitangent: (N, 3), the face's frame.
        splittable: (N,) bool, level < L_f.
    """

    face: np.ndarray
    level: np.ndarray
    corners: np.ndarray
    centre: np.ndarray
    area: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    bitangent: np.ndarray
    splittable: np.ndarray


def patches(faces: FaceArrays, tree: PerfectTree, index: np.ndarray) -> Patches:
    """Geometry of the patches at global TREE indices ``index`` ((N,) int64)."""
    face, level, i, j = decode(tree, index)
    size = 1.0 / (1 << level).astype(np.float64)
    a = (i[:, None] + CORNER_OFFSETS[None, :, 0]) * size[:, None]
    b = (j[:, None] + CORNER_OFFSETS[None, :, 1]) * size[:, None]
    origin, u, v = faces.origin[face], faces.u[face], faces.v[face]
    corners = origin[:, None, :] + a[..., None] * u[:, None, :] + b[..., None] * v[:, None, :]
    ac = ((i + 0.5) * size)[:, None]
    bc = ((j + 0.5) * size)[:, None]
    return Patches(face=face, level=level, corners=corners, centre=origin + ac * u + bc * v,
                   area=faces.area[face] * size * size, normal=faces.normal[face],
                   tangent=faces.tangent[face], bitangent=faces.bitangent[face],
                   splittable=level < tree.levels[face])


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product over the last axis."""
    return np.einsum("...i,...i->...", a, b)


def front_bin(direction: np.ndarray, tangent: np.ndarray, bitangent: np.ndarray,
              normal: np.ndarray, k: int) -> np.ndarray:
    """Front bin fb in [0, n/2) of unit directions in the frames (t, b, n); all (N, 3).

    z is clamped to >= 0 first; bands of z and sectors of phi are equal (ALGORITHM.md 3).
    Returns (N,) int64.
    """
    x = dot(direction, tangent)
    y = dot(direction, bitangent)
    z = np.maximum(dot(direction, normal), 0.0)
    iz = np.clip(np.floor((z + 1.0) * k), 0, 2 * k - 1).astype(np.int64)
    ip = np.clip(np.floor((np.arctan2(y, x) + np.pi) * k / np.pi), 0, 2 * k - 1).astype(np.int64)
    return (iz - k) * 2 * k + ip


def clip_to_front(polygon: np.ndarray, point: np.ndarray, normal: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Clips quads to the half-space ``normal . (p - point) >= 0`` (Sutherland-Hodgman).

    Args:
        polygon: (N, 4, 3) vertices in order.
        point, normal: (N, 3) the plane.
    Returns:
        (vertices (N, 8, 3) with the kept ones first, count (N,) int64 of kept vertices).
    """
    h = dot(polygon - point[:, None, :], normal[:, None, :])
    nxt = np.roll(polygon, -1, axis=1)
    h_next = np.roll(h, -1, axis=1)
    inside, inside_next = h >= 0.0, h_next >= 0.0
    crosses = inside != inside_next
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, h / (h - h_next), 0.0)
    cut = polygon + t[..., None] * (nxt - polygon)
    vertices = np.stack([polygon, cut], axis=2).reshape(-1, 8, 3)
    valid = np.stack([inside, crosses], axis=2).reshape(-1, 8)
    order = np.argsort(~valid, axis=1, kind="stable")
    vertices = np.take_along_axis(vertices, order[..., None], axis=1)
    return vertices, valid.sum(axis=1)


def form_factor(sender_corners: np.ndarray, receiver_centre: np.ndarray,
                receiver_normal: np.ndarray) -> np.ndarray:
    """Point-to-polygon form factor (Lambert), no visibility, sender clipped to the receiver's
    front half-space: ``F = |sum_i gamma_i n . normalize(R_i x R_i+1)| / (2 pi)``.

    Args:
        sender_corners: (N, 4, 3); receiver_centre, receiver_normal: (N, 3).
    Returns:
        (N,) float64; 0 where fewer than 3 vertices survive the clip.
    """
    vertices, count = clip_to_front(sender_corners, receiver_centre, receiver_normal)
    rel = vertices - receiver_centre[:, None, :]
    slot = np.arange(8)[None, :]
    following = np.where(slot + 1 < count[:, None], slot + 1, 0)
    rel_next = np.take_along_axis(rel, following[..., None], axis=1)
    cross = np.cross(rel, rel_next)
    length = np.linalg.norm(cross, axis=-1)
    gamma = np.arctan2(length, dot(rel, rel_next))
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.where(length > 0.0, gamma * dot(cross, receiver_normal[:, None, :]) / length, 0.0)
    term = np.where(slot < count[:, None], term, 0.0)
    total = np.abs(term.sum(axis=1)) / (2.0 * np.pi)
    return np.where(count >= 3, total, 0.0)
