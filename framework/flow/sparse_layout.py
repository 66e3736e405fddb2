"""The sparse light storage's layout of one link set (docs/spec-choices.md, "Sparse light
storage"), resolved on the host once per tree and recoded links.

A bin is named by its key ``patch x n/2 + front bin`` (the recoded links' ``dst`` and ``src``).

- AR: the sorted keys of the received bins (``G``'s slots) and of the bins antiradiance links
  read (Lin_prev's slots), each link's slot in them, and the relay: the (received slot, sender
  slot, factor) triples of the pull, ``Lin_prev[s] = sum factor G[r]``, factor 1 where the
  received patch is a strict ancestor of the sender's, ``4^-(l_r - l_s)`` where it is the
  sender's patch or below it.
- IV: per link the link it replaces in its bin on the way down the tree (``replaced``: its index,
  ``NONE`` where no link above it holds the bin, ``LOSER`` where a shorter link above it keeps
  the bin: such a link never carries light).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from framework.core.outputs import ANTIRADIANCE, CompactTree, RecodedLinks

NONE = -1
LOSER = -2


@dataclass(frozen=True)
class SparseLayout:
    """Host int64 / float64 arrays of one link set's sparse light storage (module docstring).

    Attributes:
        half: front bins per patch, n/2.
        received: (R,) sorted keys of the received bins (AR; IV: empty).
        link_received: (NL,) each link's slot in ``received`` (AR; IV: empty).
        senders: (S,) sorted keys of the bins ANTIRADIANCE links read (AR; IV: empty).
        link_sender: (NL,) each link's slot in ``senders``, -1 for RADIANCE links (AR).
        relay_received, relay_sender: (P,) slots of the relay's triples (AR).
        relay_factor: (P,) float64 factors of the relay (AR).
        replaced: (NL,) IV: index of the link each link replaces, NONE or LOSER (AR: empty).
    """

    half: int
    received: np.ndarray
    link_received: np.ndarray
    senders: np.ndarray
    link_sender: np.ndarray
    relay_received: np.ndarray
    relay_sender: np.ndarray
    relay_factor: np.ndarray
    replaced: np.ndarray


def find_keys(keys: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Slot of every ``query`` key ((M,) int64) in the sorted ``keys`` ((K,) int64), -1 where
    it is absent; (M,) int64."""
    if keys.size == 0:
        return np.full(query.shape, -1, dtype=np.int64)
    slot = np.minimum(np.searchsorted(keys, query), keys.size - 1)
    return np.where(keys[slot] == query, slot, -1).astype(np.int64)


def _ancestor_hits(tree: CompactTree, keys: np.ndarray, into: np.ndarray, half: int,
                   first: int) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """For k = ``first``, ``first`` + 1, ...: ``(k, index, slot)``, the entries of ``keys``
    ((M,) int64 bin keys) whose patch's ancestor k levels up (k = 0: the patch) has the same
    bin in the sorted ``into``, and that bin's slot there ((H,) int64 each). Entries leave the
    walk at their root."""
    parent = tree.parent.astype(np.int64)
    index, patch, bins = np.arange(keys.size), keys // half, keys % half
    for k in range(int(tree.level.max(initial=0)) + 1):
        if k >= first:
            slot = find_keys(into, patch * half + bins)
            hit = slot >= 0
            yield k, index[hit], slot[hit]
        patch = parent[patch]
        up = patch >= 0
        index, patch, bins = index[up], patch[up], bins[up]
        if not index.size:
            return


def _relay(tree: CompactTree, half: int, received: np.ndarray, senders: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pull's (received slot, sender slot, factor) triples (module docstring)."""
    parts = [(slot, index, np.ones(index.size))
             for _, index, slot in _ancestor_hits(tree, senders, received, half, 1)]
    parts += [(index, slot, np.full(index.size, 0.25 ** k))
              for k, index, slot in _ancestor_hits(tree, received, senders, half, 0)]
    if not parts:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _bins_used(keys: np.ndarray, num_bins: int) -> np.ndarray:
    """The sorted distinct bin keys of ``keys`` ((M,) int64 in [0, num_bins)), (K,) int64 (a
    count per bin: faster than a sort for the links of a tree)."""
    return np.flatnonzero(np.bincount(keys, minlength=num_bins)).astype(np.int64)


def _ar_layout(tree: CompactTree, recoded: RecodedLinks, half: int) -> SparseLayout:
    dst, src = recoded.dst.astype(np.int64), recoded.src.astype(np.int64)
    anti = recoded.kind == ANTIRADIANCE
    bins = tree.num_patches * half
    received, senders = _bins_used(dst, bins), _bins_used(src[anti], bins)
    link_sender = np.where(anti, find_keys(senders, src), -1)
    empty = np.zeros(0, np.int64)
    return SparseLayout(half, received, find_keys(received, dst), senders, link_sender,
                        *_relay(tree, half, received, senders), replaced=empty)


def _nearest_above(tree: CompactTree, dst: np.ndarray, half: int) -> np.ndarray:
    """(NL,) int64: per link the link received in the same bin at the nearest strict ancestor
    of its receiver, -1 where none (IV: one link a receiver bin)."""
    order = np.argsort(dst, kind="stable")
    above = np.full(dst.shape, -1, dtype=np.int64)
    for _, index, slot in _ancestor_hits(tree, dst, dst[order], half, 1):
        first = above[index] < 0
        above[index[first]] = order[slot[first]]
    return above


def _iv_layout(tree: CompactTree, recoded: RecodedLinks, half: int) -> SparseLayout:
    dst = recoded.dst.astype(np.int64)
    shared = int(np.count_nonzero(np.bincount(dst, minlength=tree.num_patches * half) > 1))
    if shared:
        raise ValueError(f"IV sparse light: {shared} receiver bins hold more than one link; "
                         "expected the reduced links (one a bin)")
    above = _nearest_above(tree, dst, half)
    holder = np.full(dst.shape, NONE, dtype=np.int64)   # the link that holds the bin at dst
    replaced = np.full(dst.shape, NONE, dtype=np.int64)
    level = tree.level[dst // half]
    for at in (np.flatnonzero(level == lv) for lv in range(int(level.max(initial=-1)) + 1)):
        before = np.where(above[at] >= 0, holder[np.maximum(above[at], 0)], NONE)
        wins = (before < 0) | (recoded.dist[at] <= recoded.dist[np.maximum(before, 0)])
        holder[at] = np.where(wins, at, before)
        replaced[at] = np.where(wins, before, LOSER)
    empty = np.zeros(0, np.int64)
    return SparseLayout(half, empty, empty, empty, empty, empty, empty, np.zeros(0), replaced)


def sparse_layout(tree: CompactTree, recoded: RecodedLinks, half: int, method: str
                  ) -> SparseLayout:
    """The sparse layout of ``recoded`` (host copies) on ``tree`` for ``method`` (``ar``/``iv``).

    Raises:
        ValueError: IV links with two links in one receiver bin (not reduced).
    """
    if method == "iv":
        return _iv_layout(tree, recoded, half)
    return _ar_layout(tree, recoded, half)


def _levels_down(tree: CompactTree) -> list[np.ndarray]:
    """Compact indices of the inner patches, one (M_l,) int64 array per level, roots first."""
    inner = np.flatnonzero(tree.first_child >= 0)
    return [inner[tree.level[inner] == level] for level in range(int(tree.level.max(initial=0)))]


def dense_incident(tree: CompactTree, layout: SparseLayout, recoded: RecodedLinks,
                   gathered: np.ndarray | None, gathered_from: np.ndarray | None) -> np.ndarray:
    """The dense form's Lin after a bounce, rebuilt on the host from a sparse light (for
    inspection: ``light_to_host``), (NP, n/2, 3) float64.

    Args:
        gathered: AR: (R, 3) G at ``layout.received`` (pushed and pulled here, as the dense
            push and pull would); None for IV.
        gathered_from: IV: (NP, 3) the Lout the gather read (the links' values are pushed
            with the consistency rule); None for AR.
    """
    num, half = tree.num_patches, layout.half
    incident = np.zeros((num * half, 3))
    dmin = np.full(num * half, np.inf)
    if gathered is not None:
        incident[layout.received] = gathered
    else:
        incident[recoded.dst] = recoded.weight[:, None] * gathered_from[recoded.src // half]
        dmin[recoded.dst] = recoded.dist
    incident, dmin = incident.reshape(num, half, 3), dmin.reshape(num, half)
    levels = _levels_down(tree)
    for parents in levels:
        kids = tree.first_child[parents][:, None] + np.arange(4)[None, :]
        take = dmin[parents][:, None] < dmin[kids]
        if gathered is not None:
            incident[kids] += incident[parents][:, None]
            continue
        incident[kids] = np.where(take[..., None], incident[parents][:, None], incident[kids])
        dmin[kids] = np.where(take, dmin[parents][:, None], dmin[kids])
    for parents in reversed(levels if gathered is not None else []):
        kids = tree.first_child[parents][:, None] + np.arange(4)[None, :]
        incident[parents] = incident[kids].mean(axis=1)
    return incident
