"""The Implicit Visibility reduction of a planned link creation (``fast_plan.TorchLowering``),
before the recode, as the schedule orders it: write minimum (a bin search of the final links
that keeps each one's receiver bin and order key, and the minimum key per receiver bin), keep
shortest (the indices of the links that hold their bin's minimum, in link order) and the recode
of the kept links alone (``recode.recode_indexed``): the form factor of a dropped link is never
computed. Every length is fixed by the plan and the counts stay on the device; in tensor ops,
or in Triton kernels where ``kernels.enabled`` (``kernels.reduce``; the same dst, keys, minima
and kept indices, slot for slot).

Kept, among the first ``count`` final links: the link whose order key (``reduce.order_key``:
``dist bits << 32 | sender``) is its receiver bin's smallest, the staged reduction's choice.
"""

from __future__ import annotations

import torch

from backends.torch import kernels, recode, reduce
from backends.torch.kernels.reduce import (bin_search_minimum_kernel, keep_shortest_kernel,
                                           list_kept_kernel)
from backends.torch.scene import INDEX, Links, TorchScene, Tree, gather, slots_below


def planned_minimum(scene: TorchScene, tree: Tree, links: Links, count: torch.Tensor,
                    bins: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The bin search of the first ``count`` of the (N,) final ``links`` (0-dim int64) and the
    minimum order key per receiver bin; a bin at or past ``bins`` (the plan's NP x n/2) and
    the slots past ``count`` go to one spare bin, ``bins``.

    Returns:
        (dst, key, minimum): each link's receiver bin and order key ((N,) int64; NO_LINK past
        ``count``), and the minimum per bin ((bins + 1,) int64, NO_LINK where no link).
    """
    device, n = scene.device, links.sender.shape[0]
    minimum = torch.full((bins + 1,), reduce.NO_LINK, dtype=INDEX, device=device)
    if kernels.enabled(device):
        nodes, faces = scene.nodes, scene.faces
        dst, key = (torch.empty(n, dtype=INDEX, device=device) for _ in range(2))
        kernels.launch(bin_search_minimum_kernel, n, links.sender, links.receiver, count, n,
                       nodes.face, nodes.centre64, tree.compact, faces.tangent64,
                       faces.bitangent64, faces.normal64, scene.geometry.bins.k, scene.front_bins,
                       bins, dst, key, minimum)
        return dst, key, minimum
    valid = slots_below(n, count, device)
    fb_r, dist = recode.receiver_bins(scene, links)
    dst = gather(tree.compact, links.receiver) * scene.front_bins + fb_r
    dst = torch.where(valid & (dst < bins), dst, bins)
    key = reduce.key_of(dist, gather(tree.compact, links.sender))
    key = torch.where(valid, key, reduce.NO_LINK)
    return dst, key, minimum.scatter_reduce_(0, dst, key, reduce="amin")


def planned_keep(dst: torch.Tensor, key: torch.Tensor, minimum: torch.Tensor,
                 count: torch.Tensor, capacity: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The indices of the links among the first ``count`` (0-dim int64) whose ``key`` is their
    bin's ``minimum`` (``planned_minimum``'s), in link order, in ``capacity`` slots.

    Returns:
        ((capacity,) int64 indices, 0 in the slots past the kept links; the kept total, 0-dim
        int64, which may pass ``capacity``: the caller raises the overflow flag).
    """
    n, device = key.shape[0], key.device
    if kernels.enabled(device):
        keep = torch.empty(n, dtype=INDEX, device=device)
        kernels.launch(keep_shortest_kernel, n, key, dst, count, n, minimum, keep)
        ends = torch.cumsum(keep, 0)
        kept = torch.empty(capacity, dtype=INDEX, device=device)
        kernels.launch(list_kept_kernel, max(n, capacity), keep, ends, n, capacity, kept)
        return kept, ends[-1]
    keep = slots_below(n, count, device) & (key == gather(minimum, dst))
    ends = torch.cumsum(keep, 0)
    slot = torch.where(keep & (ends <= capacity), ends - 1, capacity)
    kept = torch.zeros(capacity + 1, dtype=INDEX, device=device)
    kept.index_copy_(0, slot, torch.arange(n, device=device))
    return kept[:capacity], ends[-1]
