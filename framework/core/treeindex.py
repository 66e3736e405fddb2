"""Perfect-tree indices: ``t(l, i, j) = (4^l - 1)/3 + morton(i, j)`` within a face, and the global
TREE index ``offset[f] + t``. Children of t are ``4t + 1 + q`` (q = qa + 2 qb), its parent
``(t - 1) // 4``. All functions are vectorised over int64 NumPy arrays on the host."""

from __future__ import annotations

import numpy as np

from framework.core.geometry import PerfectTree, level_start

MAX_LEVEL = 30


def morton(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Interleaves bits: bit k of i goes to bit 2k, bit k of j to bit 2k + 1 (int64)."""
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    code = np.zeros(np.broadcast(i, j).shape, dtype=np.int64)
    for bit in range(MAX_LEVEL):
        code |= ((i >> bit) & 1) << (2 * bit)
        code |= ((j >> bit) & 1) << (2 * bit + 1)
    return code


def demorton(code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``morton``: returns (i, j), int64."""
    code = np.asarray(code, dtype=np.int64)
    i = np.zeros_like(code)
    j = np.zeros_like(code)
    for bit in range(MAX_LEVEL):
        i |= ((code >> (2 * bit)) & 1) << bit
        j |= ((code >> (2 * bit + 1)) & 1) << bit
    return i, j


def level_of(t: np.ndarray) -> np.ndarray:
    """Level l of local perfect-tree index t: the largest l with (4^l - 1)/3 <= t (int64)."""
    starts = level_start(np.arange(MAX_LEVEL + 1))
    return np.searchsorted(starts, np.asarray(t, dtype=np.int64), side="right").astype(np.int64) - 1


def local_index(level: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """t(l, i, j) within a face (int64)."""
    return level_start(level) + morton(i, j)


def encode(tree: PerfectTree, face: np.ndarray, level: np.ndarray, i: np.ndarray,
           j: np.ndarray) -> np.ndarray:
    """Global TREE index of patches (f, l, i, j) (int64)."""
    return tree.offset[np.asarray(face, dtype=np.int64)] + local_index(level, i, j)


def decode(tree: PerfectTree, index: np.ndarray) -> tuple[np.ndarray, ...]:
    """Patches (face, level, i, j) of global TREE indices, each int64 of index's shape.

    Raises:
        IndexError: an index lies outside ``[0, tree.size)``.
    """
    index = np.asarray(index, dtype=np.int64)
    if index.size and (index.min() < 0 or index.max() >= tree.size):
        raise IndexError(f"TREE index out of range [0, {tree.size}): "
                         f"{index.min()}..{index.max()}")
    face = np.searchsorted(tree.offset, index, side="right").astype(np.int64) - 1
    t = index - tree.offset[face]
    level = level_of(t)
    i, j = demorton(t - level_start(level))
    return face, level, i, j
