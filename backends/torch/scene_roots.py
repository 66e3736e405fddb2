"""The root round on torch (``framework.flow.roots``): a chunk's root links, only the pairs that
the root oracle does not cull (``refine.culled``, the oracle's own test), in pair order.

``root_links`` (staged) keeps them by a mask; ``planned_root_links`` (the fast path's ``root``
step) compacts them into a fixed number of slots by an inclusive scan of the kept flags and a
scatter, their count left on the device (no host read: a CUDA graph can hold it).
"""

from __future__ import annotations

import torch

from backends.torch.fast_rounds import root_pair
from backends.torch.refine import culled
from backends.torch.scene import Links, TorchScene, root_candidates
from framework.toolkit import num_root_pairs


def kept_candidates(scene: TorchScene, start: int, count: int) -> tuple[Links, torch.Tensor]:
    """Pairs ``start .. start + count - 1`` as root links ((count,) int64 each) and which the
    oracle keeps ((count,) bool: not CULL)."""
    roots = root_candidates(scene, start, count)
    return roots, ~culled(scene, roots)


def initial_links(scene: TorchScene) -> Links:
    """The root links of all ordered pairs of distinct faces that the root oracle does not
    cull, (N,) int64 each, N <= F (F - 1)."""
    return root_links(scene, 0, num_root_pairs(scene.num_faces))


def root_links(scene: TorchScene, start: int, count: int) -> Links:
    """The root links of pairs ``start .. start + count - 1`` that the root oracle does not
    cull, in pair order, (N,) int64 each (``Backend.root_links``; a mask: reads N on CUDA)."""
    roots, keep = kept_candidates(scene, start, count)
    return Links.of(roots.sender[keep], roots.receiver[keep])


def planned_root_links(scene: TorchScene, start: int, count: int,
                       slots: int) -> tuple[Links, torch.Tensor]:
    """The fast path's root links of pairs ``start .. start + count - 1``: the kept ones at
    their ranks (inclusive scan of the kept flags, minus one) of ``slots`` slots, the rest of
    the slots a real root link (``fast_rounds.root_pair``, so that every gather of the padding
    stays in range); kept pairs past the slots are dropped (the caller raises the overflow
    flag). Returns the links ((slots,) int64 each) and the kept count (0-dim int64)."""
    roots, keep = kept_candidates(scene, start, count)
    rank = torch.cumsum(keep, 0) - 1
    at = torch.where(keep & (rank < slots), rank, slots)   # slot ``slots``: a spare
    out = root_pair(scene).unsqueeze(1).repeat(1, slots + 1)
    out[0].scatter_(0, at, roots.sender)
    out[1].scatter_(0, at, roots.receiver)
    return Links.of(out[0, :slots], out[1, :slots]), keep.sum()
