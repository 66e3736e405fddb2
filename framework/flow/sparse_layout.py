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


def _marks(keys: np.ndarray, num_bins: int) -> np.ndarray:
    """(num_bins,) bool: the bins in ``keys`` ((M,) int64 in [0, num_bins))."""
    used = np.zeros(num_bins, dtype=bool)
    used[keys] = True
    return used


def _bins_used(keys: np.ndarray, num_bins: int) -> np.ndarray:
    """The sorted distinct bin keys of ``keys`` ((M,) int64 in [0, num_bins)), (K,) int64 (a
    mark per bin: faster than a sort for the links of a tree)."""
    return np.flatnonzero(_marks(keys, num_bins)).astype(np.int64, copy=False)


@dataclass(frozen=True)
class _BinSet:
    """Distinct bin keys of a tree's NP patches, with dense lookups over the bins of the NP
    patches and of a sentinel patch NP that holds none (``_ancestors``' "no ancestor").

    Attributes:
        keys: (K,) int64 sorted bin keys; a key's slot is its index here.
        slot: ((NP + 1) x n/2,) int32 each bin's slot, -1 where the bin is not in the set
            (a dense lookup over the bins instead of ``find_keys``; int32 halves its memory).
        start: (NP + 2,) int64 each patch's first slot: patch p's keys are
            ``keys[start[p]:start[p + 1]]``.
    """

    keys: np.ndarray
    slot: np.ndarray
    start: np.ndarray

    @staticmethod
    def of(keys: np.ndarray, num_patches: int, half: int) -> _BinSet:
        """The set of ``keys`` ((K,) int64, sorted and distinct)."""
        slot = np.full((num_patches + 1) * half, -1, dtype=np.int32)
        slot[keys] = np.arange(keys.size, dtype=np.int32)
        return _BinSet(keys, slot, np.searchsorted(keys, np.arange(num_patches + 2) * half))

    def lookup(self, query: np.ndarray) -> np.ndarray:
        """(M,) int64 slot of each ``query`` bin key ((M,) int64 in [0, (NP + 1) x n/2)), -1
        where absent (``find_keys``'s result)."""
        return self.slot[query].astype(np.int64)

    def slots_of(self, patches: np.ndarray) -> np.ndarray:
        """(M,) int64 ascending: the slots of the keys of ``patches`` ((P,) int64 ascending)."""
        count = self.start[patches + 1] - self.start[patches]
        first = np.repeat(self.start[patches] - (np.cumsum(count) - count), count)
        return first + np.arange(first.size)


def _ancestors(tree: CompactTree) -> np.ndarray:
    """(D + 1, NP + 1) int64, D the tree's depth: row k the compact index of each patch's
    ancestor k levels up (row 0: the patch itself), NP where it has none; column NP is that
    sentinel patch, NP in every row."""
    num = tree.num_patches
    up = np.full((int(tree.level.max(initial=0)) + 1, num + 1), num, dtype=np.int64)
    up[0, :num] = np.arange(num)
    parent = np.append(np.where(tree.parent >= 0, tree.parent, num), num).astype(np.int64)
    for k in range(1, up.shape[0]):
        up[k] = parent[up[k - 1]]
    return up


def _ancestor_hits(up: np.ndarray, keys: _BinSet, into: _BinSet, half: int, first: int
                   ) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """For k = ``first`` .. D: ``(k, index, slot)``, the slots of ``keys`` whose patch's
    ancestor k levels up (k = 0: the patch; ``up``: ``_ancestors``) has the same bin in
    ``into``, and that bin's slot there ((H,) int64 each, ``index`` ascending). Only the keys
    of the patches whose ancestor holds a key of ``into`` are looked up."""
    holds, into_holds = np.diff(keys.start) > 0, np.diff(into.start) > 0   # (NP + 1,) bool
    for k in range(first, up.shape[0]):
        index = keys.slots_of(np.flatnonzero(holds & into_holds[up[k]]))
        key = keys.keys[index]
        slot = into.lookup(up[k][key // half] * half + key % half)
        hit = np.flatnonzero(slot >= 0)
        yield k, index[hit], slot[hit]


def _relay(up: np.ndarray, half: int, received: _BinSet, senders: _BinSet
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pull's (received slot, sender slot, factor) triples (module docstring), (P,) int64,
    int64, float64: the senders' strict ancestors by k, then the received bins' ancestors or
    self by k."""
    parts = [(slot, index, np.ones(index.size))
             for _, index, slot in _ancestor_hits(up, senders, received, half, 1)]
    parts += [(index, slot, np.full(index.size, 0.25 ** k))
              for k, index, slot in _ancestor_hits(up, received, senders, half, 0)]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _ar_layout(tree: CompactTree, recoded: RecodedLinks, half: int) -> SparseLayout:
    dst, src = (keys.astype(np.int64, copy=False) for keys in (recoded.dst, recoded.src))
    anti = recoded.kind == ANTIRADIANCE
    num, read = tree.num_patches, src[anti]
    received, senders = (_BinSet.of(_bins_used(keys, num * half), num, half)
                         for keys in (dst, read))
    link_sender = np.full(src.shape, -1, dtype=np.int64)
    link_sender[anti] = senders.lookup(read)
    empty = np.zeros(0, np.int64)
    return SparseLayout(half, received.keys, received.lookup(dst), senders.keys, link_sender,
                        *_relay(_ancestors(tree), half, received, senders), replaced=empty)


def _holder_rows(tree: CompactTree) -> tuple[np.ndarray, np.ndarray, int]:
    """IV's holder table: a row of n/2 bins for each inner patch (the bins its children read),
    then a row NONE for the roots' parent, then one the leaves write to and nothing reads.
    Returns ``(row, parent_row, rows)``: (NP,) int64 each patch's row and its parent's, and
    the number of rows."""
    num, inner = tree.num_patches, np.flatnonzero(tree.first_child >= 0)
    row = np.full(num + 1, inner.size + 1, dtype=np.int64)
    row[inner], row[num] = np.arange(inner.size), inner.size
    return row[:num], row[np.where(tree.parent >= 0, tree.parent, num)], inner.size + 2


def _replaced(tree: CompactTree, dst: np.ndarray, dist: np.ndarray, half: int) -> np.ndarray:
    """(NL,) int64 IV ``replaced`` of the links at ``dst`` ((NL,) int64, one a bin; ``dist``
    (NL,) float64): the consistency rule walked from the roots down, one level at a time. An
    inner patch's bins start from its parent's holders; a link keeps its bin where it is no
    longer than the holder there (ties to the deepest) and replaces it, else it is a LOSER."""
    row, parent_row, rows = _holder_rows(tree)
    holder = np.full((rows, half), NONE, dtype=np.int32)   # link indices
    flat = holder.reshape(-1)   # a view: the bin at row r, bin b is flat[r x n/2 + b]
    patch, bins = dst // half, dst % half
    link_level, inner = tree.level[patch], tree.first_child >= 0
    replaced = np.full(dst.shape, NONE, dtype=np.int64)
    for level in range(int(tree.level.max(initial=-1)) + 1):
        starting = np.flatnonzero(inner & (tree.level == level))
        holder[row[starting]] = holder[parent_row[starting]]
        at = np.flatnonzero(link_level == level)
        at_patch, at_bins = patch[at], bins[at]
        above = flat[parent_row[at_patch] * half + at_bins]
        wins = (above < 0) | (dist[at] <= dist[np.maximum(above, 0)])
        replaced[at] = np.where(wins, above, LOSER)
        flat[row[at_patch] * half + at_bins] = np.where(wins, at, above)
    return replaced


def _iv_layout(tree: CompactTree, recoded: RecodedLinks, half: int) -> SparseLayout:
    dst = recoded.dst.astype(np.int64, copy=False)
    bins = tree.num_patches * half
    if np.count_nonzero(_marks(dst, bins)) < dst.size:
        shared = int(np.count_nonzero(np.bincount(dst, minlength=bins) > 1))
        raise ValueError(f"IV sparse light: {shared} receiver bins hold more than one link; "
                         "expected the reduced links (one a bin)")
    replaced = _replaced(tree, dst, recoded.dist, half)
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
