"""IV link reduction on NumPy (ALGORITHM.md section 4): write minimum, mark longer links,
compact; one link is kept per receiver bin."""

from __future__ import annotations

import numpy as np

from backends.reference.scene import Recoded, ReferenceScene, Tree


def write_minimum(scene: ReferenceScene, tree: Tree, recoded: Recoded
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per receiver bin the smallest dist rounded to float32 (alpha, (NP n/2,) float32, +inf
    where unlinked) and, among the links at that distance, the smallest sender compact index
    (int64). The distances are compared as every backend stores them, in float32
    (docs/spec-choices.md, "The IV reduction's distances"): two senders at distances that
    float32 cannot tell apart tie, and the smaller sender index wins everywhere."""
    num_bins = tree.key.shape[0] * scene.geometry.config.front_bins
    dist = recoded.dist.astype(np.float32)
    alpha = np.full(num_bins, np.inf, dtype=np.float32)
    np.minimum.at(alpha, recoded.dst, dist)
    nearest = dist == alpha[recoded.dst]
    sender = np.full(num_bins, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(sender, recoded.dst[nearest], recoded.sender[nearest])
    return alpha, sender


def mark_longer_links(recoded: Recoded, minimum: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """True for the one link kept per receiver bin, (NL,) bool."""
    alpha, sender = minimum
    return ((recoded.dist.astype(np.float32) == alpha[recoded.dst])
            & (recoded.sender == sender[recoded.dst]))


def compact_links(recoded: Recoded, keep: np.ndarray) -> Recoded:
    """The recoded links where ``keep`` ((NL,) bool) is True."""
    return recoded.take(keep)
