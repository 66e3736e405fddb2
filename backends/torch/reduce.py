"""Implicit Visibility reduction in torch (ALGORITHM.md section 4): write minimum, mark longer
links, compact links; one link is kept per receiver bin, the shortest (ties: smallest sender)."""

from __future__ import annotations

import torch

from backends.torch.scene import INDEX, Recoded, TorchScene, Tree, gather

NO_LINK = torch.iinfo(torch.int64).max


def order_key(recoded: Recoded) -> torch.Tensor:
    """(NL,) int64 ``dist bits << 32 | sender``: ordered like (dist, sender), since the bits of a
    non-negative float32 order like its value (dist as stored, float32, as every backend
    compares it)."""
    return key_of(recoded.dist, recoded.sender)


def key_of(dist: torch.Tensor, sender: torch.Tensor) -> torch.Tensor:
    """``order_key`` of (NL,) float32 distances and (NL,) int64 sender compact indices."""
    bits = dist.contiguous().view(torch.int32).to(INDEX)
    return (bits << 32) | sender


def write_minimum(scene: TorchScene, tree: Tree, recoded: Recoded) -> torch.Tensor:
    """Per receiver bin the smallest order key (atomic minimum by scatter_reduce amin).

    Returns:
        (NP * n/2,) int64, NO_LINK where no link arrives.
    """
    minimum = torch.full((tree.num_patches * scene.front_bins,), NO_LINK, dtype=INDEX,
                         device=scene.device)
    return minimum.scatter_reduce_(0, recoded.dst, order_key(recoded), reduce="amin")


def mark_longer_links(recoded: Recoded, minimum: torch.Tensor) -> torch.Tensor:
    """(NL,) bool: True for the one link kept per receiver bin."""
    return order_key(recoded) == gather(minimum, recoded.dst)


def compact_links(recoded: Recoded, keep: torch.Tensor) -> Recoded:
    """The kept links (boolean compaction; one host read of their number)."""
    return recoded.take(torch.nonzero(keep).squeeze(1))
