"""The bin search re-evaluated in float64: which of a link's bins and kind lie within float32
rounding of a boundary, where another compiler's rounding may put them on the other side.

A backend's bin search (ALGORITHM.md 4) decides each bin by where the direction
``w^ = (c_s - c_r) / |c_s - c_r|`` falls in the receiver's (and the sender's) frame: the band of
``z`` and the sector of ``phi = atan2(y, x)``; and, for AR, the kind by the sign of
``n_s . (-d)``. A direction exactly on a boundary is common in architectural models (faces
aligned with the axes put ``x`` or ``y`` at exactly 0), and there the bin is decided by the last
bits of the arithmetic: the same kernel in double gives the reference's bins on one compiler and
the neighbouring bins on another that fuses multiplies and adds (on an H100, Warp's CUDA and
NVIDIA's OpenCL gave the same 31 of the building floor's 10.9 M AR links sector 1 where the
reference gives 0, while PoCL gave the reference's bins exactly). Such a difference is accepted
where the reference's float64 value lies within the float32 rounding bound of the boundary,
as the oracle's near-ties are (``near_ties``, docs/spec-choices.md "Near-ties"):

- a band, ``(z + 1) k``: within ``k delta`` of an integer, or ``z`` within ``delta`` of 0;
- a sector, ``(phi + pi) k / pi``: within ``(k / pi) delta / rho`` of an integer
  (``rho = |(x, y)|``), or ``rho <= delta`` (the pole, where phi is undefined);
- the kind: ``|n_s . w^| <= delta``; the sender's bins then follow either direction.

``delta = K u (1 + 4 M / |d|)`` is the direction's rounding bound: ``K u`` of its own, and the
centres' rounding (a few ``u M``, M the largest coordinate magnitude of the two faces' boxes)
over the distance, as in the oracle's solid-angle bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference.patch import dot, patches
from backends.reference.scene import ReferenceScene
from framework.harness.gate.near_ties import NEAR_TIE_ULPS, ROUNDING_UNIT


@dataclass(frozen=True)
class BinTies:
    """Per link (N,) bool: whether its receiver bin, sender bin and kind are near-ties."""

    receiver: np.ndarray
    sender: np.ndarray
    kind: np.ndarray


def _near_integer(value: np.ndarray, bound: np.ndarray) -> np.ndarray:
    return np.abs(value - np.rint(value)) <= bound


def _near_boundary(direction: np.ndarray, frame, k: int, delta: np.ndarray) -> np.ndarray:
    """(N,) bool: the front bin of unit ``direction`` (N, 3) in ``frame`` (t, b, n; (N, 3)
    each) lies within ``delta`` (N,) of a band or sector boundary."""
    tangent, bitangent, normal = frame
    x, y, z = dot(direction, tangent), dot(direction, bitangent), dot(direction, normal)
    rho = np.hypot(x, y)
    band = (np.maximum(z, 0.0) + 1.0) * k
    sector = (np.arctan2(y, x) + np.pi) * k / np.pi
    with np.errstate(divide="ignore"):
        sector_bound = k / np.pi * delta / rho
    return (_near_integer(band, k * delta) | (np.abs(z) <= delta) | (rho <= delta)
            | _near_integer(sector, sector_bound))


def bin_ties(scene: ReferenceScene, sender: np.ndarray, receiver: np.ndarray) -> BinTies:
    """Which bins and kinds of the final links ``sender -> receiver`` ((N,) int64 global TREE
    indices each) are within float32 rounding of a boundary (module docstring)."""
    geometry = scene.geometry
    s = patches(geometry.faces, geometry.tree, sender)
    r = patches(geometry.faces, geometry.tree, receiver)
    d = s.centre - r.centre
    dist = np.linalg.norm(d, axis=1)
    w_hat = d / dist[:, None]
    faces = geometry.faces
    corners = np.stack([faces.box_min[s.face], faces.box_max[s.face],
                        faces.box_min[r.face], faces.box_max[r.face]], axis=1)
    scale = np.max(np.abs(corners), axis=(1, 2))
    delta = NEAR_TIE_ULPS * ROUNDING_UNIT * (1.0 + 4.0 * scale / dist)
    k = geometry.bins.k
    kind = np.abs(dot(s.normal, w_hat)) <= delta
    if geometry.config.method == "iv":
        kind = np.zeros_like(kind)
    radiance = dot(s.normal, -d) > 0.0
    sender_direction = np.where((radiance | (geometry.config.method == "iv"))[:, None],
                                -w_hat, w_hat)
    return BinTies(
        receiver=_near_boundary(w_hat, (r.tangent, r.bitangent, r.normal), k, delta),
        sender=_near_boundary(sender_direction, (s.tangent, s.bitangent, s.normal), k, delta),
        kind=kind)
