"""IV link reduction on NumPy (ALGORITHM.md section 4): write minimum, mark longer links,
compact; one link is kept per receiver bin."""

from __future__ import annotations

import numpy as np

from backends.reference.scene import Recoded, ReferenceScene, Tree


def write_minimum(scene: ReferenceScene, tree: Tree, recoded: Recoded
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per receiver bin the smallest dist (alpha, (NP n/2,) float64, +inf where unlinked) and,
    among the links at that distance, the smallest sender compact index (int64)."""
    num_bins = tree.key.shape[0] * scene.geometry.config.front_bins
    alpha = np.full(num_bins, np.inf)
    np.minimum.at(alpha, recoded.dst, recoded.dist)
    nearest = recoded.dist == alpha[recoded.dst]
    sender = np.full(num_bins, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(sender, recoded.dst[nearest], recoded.sender[nearest])
    return alpha, sender


def mark_longer_links(recoded: Recoded, minimum: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """True for the one link kept per receiver bin, (NL,) bool."""
    alpha, sender = minimum
    return (recoded.dist == alpha[recoded.dst]) & (recoded.sender == sender[recoded.dst])


def compact_links(recoded: Recoded, keep: np.ndarray) -> Recoded:
    """The recoded links where ``keep`` ((NL,) bool) is True."""
    return recoded.take(keep)
