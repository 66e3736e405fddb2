"""Host-side results of link creation and light transport (NumPy), the same for every backend.

These are what the framework compares, counts and exports; a backend converts its own arrays to
them only at the end of a run (``Backend.*_to_host``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RADIANCE = 0
ANTIRADIANCE = 1


@dataclass(frozen=True)
class LinkSet:
    """Final links as global TREE indices: sender, receiver (NL,) int64. Order is arbitrary."""

    sender: np.ndarray
    receiver: np.ndarray

    def __len__(self) -> int:
        return int(self.sender.shape[0])

    def as_set(self) -> set[tuple[int, int]]:
        """The links as a Python set of (sender, receiver) pairs (for comparisons)."""
        return set(zip(self.sender.tolist(), self.receiver.tolist()))

    def keys(self) -> np.ndarray:
        """The links as sorted int64 keys ``sender << 32 | receiver`` (NL,), duplicates kept:
        two link sets are equal iff their keys are (TREE indices are below 2^31)."""
        return np.sort((self.sender.astype(np.int64) << 32) | self.receiver.astype(np.int64))

    def distinct_keys(self) -> np.ndarray:
        """``keys`` with each key once (sorted, (<= NL,) int64)."""
        keys = self.keys()
        return keys[np.concatenate(([True], keys[1:] != keys[:-1]))] if keys.size else keys

    def same_links(self, other: "LinkSet") -> bool:
        """Whether both hold the same links, each once: a comparison of sorted keys, without
        building Python sets (seconds at ten million links)."""
        if len(self) != len(other):
            return False
        mine = self.keys()
        return bool(np.array_equal(mine, other.keys())
                    and not np.any(mine[1:] == mine[:-1]))

    def sorted(self) -> "LinkSet":
        """The same links ordered by (sender, receiver)."""
        order = np.lexsort((self.receiver, self.sender))
        return LinkSet(self.sender[order], self.receiver[order])


@dataclass(frozen=True)
class CompactTree:
    """The compact patch tree, NP patches in TREE order (siblings contiguous).

    Attributes:
        key: (NP,) int64 global TREE index of each patch.
        level: (NP,) int64.
        parent: (NP,) int64 compact index of the parent, -1 for roots.
        first_child: (NP,) int64 compact index of child 0, -1 for leaves; children are
            first_child + q, q = 0..3.
    """

    key: np.ndarray
    level: np.ndarray
    parent: np.ndarray
    first_child: np.ndarray

    @property
    def num_patches(self) -> int:
        return int(self.key.shape[0])

    @property
    def leaves(self) -> np.ndarray:
        """Compact indices of the leaves, int64."""
        return np.flatnonzero(self.first_child < 0)


@dataclass(frozen=True)
class RecodedLinks:
    """Links between bins of the compact tree (NL links).

    Attributes:
        src: (NL,) int64 sender bin, ``s_idx * n/2 + fb_s``.
        dst: (NL,) int64 receiver bin, ``r_idx * n/2 + fb_r``.
        kind: (NL,) int8, RADIANCE (0) or ANTIRADIANCE (1).
        weight: (NL,) float64 (float32 backends widen).
        dist: (NL,) float64 distance between the patch centres (m).
    """

    src: np.ndarray
    dst: np.ndarray
    kind: np.ndarray
    weight: np.ndarray
    dist: np.ndarray

    def __len__(self) -> int:
        return int(self.src.shape[0])

    def order(self) -> np.ndarray:
        """Permutation sorting the links by (dst, src, kind): a canonical order."""
        return np.lexsort((self.kind, self.src, self.dst))

    def take(self, index: np.ndarray) -> "RecodedLinks":
        return RecodedLinks(self.src[index], self.dst[index], self.kind[index],
                            self.weight[index], self.dist[index])


@dataclass(frozen=True)
class LinkCounts:
    """Table 1's count columns for one configuration."""

    num_patches: int
    num_links: int
    megabytes: float
    rounds: int
    num_links_before_reduction: int
    queue_lengths: tuple[int, ...] = ()  # links queued per round, where the run saw them (staged)


def bins_megabytes(num_patches: int, bins: int) -> float:
    """The paper's memory column: NP * n * 16 B / 2^20 (a float4 per front bin for incident and
    one for exitant light)."""
    return num_patches * bins * 16 / 2 ** 20


@dataclass(frozen=True)
class LightField:
    """Light per compact patch and front bin (host, float64 or widened float32).

    Attributes:
        incident: (NP, n/2, 3) Lin.
        exitant: (NP, n/2, 3) Lout.
        direct: (NP, 3) E_direct irradiance (zero at inner patches).
    """

    incident: np.ndarray
    exitant: np.ndarray
    direct: np.ndarray
