"""The oracle's two CULL tests (ALGORITHM.md 4, Oracle steps 1-2), shared by the oracle
(``refine.oracle``) and the face-level cull of the root round (``scene.root_links``).

For a root link the patches are the faces, so the two tests decide the face pair alone; the
root round evaluates them here, with the oracle's own arithmetic, before any root link exists.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference.patch import Patches, dot
from framework.toolkit import FaceArrays


@dataclass(frozen=True)
class CullTerms:
    """What the two CULL tests compare, per link (N links, float64, m).

    Attributes:
        height_s: max over the sender's corners of ``n_r . (corner - o_r)``.
        height_r: the receiver's side: AR ``max |n_s . (corner - o_s)|``, IV the max without
            the absolute value.
        eps: the pair's plane tolerance; CULL where a height is <= eps.
    """

    height_s: np.ndarray
    height_r: np.ndarray
    eps: np.ndarray

    def culled(self) -> np.ndarray:
        """(N,) bool: the oracle CULLs the link (test 1 or test 2)."""
        return (self.height_s <= self.eps) | (self.height_r <= self.eps)


def cull_terms(faces: FaceArrays, s: Patches, r: Patches, method: str) -> CullTerms:
    """The heights and tolerance of links s -> r (N patches each; ``method`` ``ar`` or
    ``iv``)."""
    h_s = dot(s.corners - faces.origin[r.face][:, None, :], r.normal[:, None, :])
    h_r = dot(r.corners - faces.origin[s.face][:, None, :], s.normal[:, None, :])
    if method == "ar":
        h_r = np.abs(h_r)
    return CullTerms(height_s=h_s.max(axis=1), height_r=h_r.max(axis=1),
                     eps=faces.pair_eps(s.face, r.face))
