"""The compact tree and the Implicit Visibility reduction of a planned link creation
and its push-down (``fast_plan.LinkCreationPlan``), every length fixed by the plan and the counts
kept on the device: in tensor ops, or in Triton kernels where ``kernels.enabled``
(``kernels.tree``, ``kernels.reduce``; the same results, slot for slot, spare slots included).
The tensor-op push-down is the plan's own (it shares the refinement's slot expansion).
"""

from __future__ import annotations

import torch

from backends.torch import kernels, light, reduce, tree
from backends.torch.kernels.reduce import compact_kernel, keep_kernel, minimum_kernel
from backends.torch.kernels.tree import (close_kernel, occupy_kernel, push_count_kernel,
                                         push_kernel, topology_kernel)
from backends.torch.scene import INDEX, Links, Recoded, TorchScene, Tree, gather, slots_below


def planned_marks(scene: TorchScene, links: Links, count: torch.Tensor) -> torch.Tensor:
    """(T,) bool marks of the patches of the first ``count`` links (0-dim int64), closed over
    ancestors and siblings (``tree.close_marks``)."""
    if kernels.enabled(scene.device):
        return _kernel_marks(scene, links, count)
    size, device = scene.geometry.tree.size, scene.device
    valid = slots_below(links.sender.shape[0], count, device)
    marks = torch.zeros(size + 1, dtype=torch.bool, device=device)
    for chunk in (links.sender, links.receiver):
        marks.index_fill_(0, torch.where(valid, chunk, size), True)
    return tree.close_marks(scene, marks[:size])


def _kernel_marks(scene: TorchScene, links: Links, count: torch.Tensor) -> torch.Tensor:
    """``planned_marks`` in two kernels: the linked patches' paths to their roots flagged
    (``occupy_kernel``), then each node marked from its siblings' flags (``close_kernel``)."""
    size, device, nodes = scene.geometry.tree.size, scene.device, scene.nodes
    occupied = torch.zeros(size, dtype=torch.int8, device=device)
    marks = torch.empty(size, dtype=torch.int8, device=device)
    kernels.launch(occupy_kernel, links.sender.shape[0], links.sender, links.receiver, count,
                   links.sender.shape[0], nodes.parent, occupied,
                   DEPTH=scene.geometry.tree.depth)
    kernels.launch(close_kernel, size, occupied, nodes.parent, nodes.child0, size, marks)
    return marks.view(torch.bool)


def planned_tree(scene: TorchScene, marks: torch.Tensor,
                 capacity: int) -> tuple[Tree, torch.Tensor, torch.Tensor]:
    """The compact tree of ``marks`` ((T,) bool) in ``capacity`` slots.

    Returns:
        (tree, NP, walk): the tree's (capacity,) int64 columns (slots past NP hold node 0's
        entry), NP as a 0-dim int64 (it may pass ``capacity``: the caller raises the overflow
        flag), and the walk's counts among the slots below NP ((depth + 1,) int64,
        ``light.walk_counts``).
    """
    if kernels.enabled(scene.device):
        return _kernel_tree(scene, marks, capacity)
    size, device = scene.geometry.tree.size, scene.device
    compact = tree.compact_indices(marks)
    num_patches = marks.sum(dtype=INDEX)
    slot = torch.where(marks & (compact < capacity), compact, capacity)
    key = torch.zeros(capacity + 1, dtype=INDEX, device=device)
    key.index_copy_(0, slot, torch.arange(size, device=device))
    compact_tree = tree.tree_of(scene, compact, key[:capacity], capacity)
    walk = light.walk_counts(compact_tree.level, compact_tree.first_child,
                             slots_below(capacity, num_patches, device),
                             scene.geometry.tree.depth)
    return compact_tree, num_patches, walk


def _kernel_tree(scene: TorchScene, marks: torch.Tensor,
                 capacity: int) -> tuple[Tree, torch.Tensor, torch.Tensor]:
    """``planned_tree`` as a scan of the marks and ``topology_kernel``."""
    size, depth, device, nodes = (scene.geometry.tree.size, scene.geometry.tree.depth,
                                  scene.device, scene.nodes)
    flags = marks.view(torch.int8)
    ends = torch.cumsum(flags, 0, dtype=INDEX)
    compact = torch.empty(size, dtype=INDEX, device=device)
    key, level, parent, first_child = (torch.empty(capacity, dtype=INDEX, device=device)
                                       for _ in range(4))
    walk = torch.zeros(depth + 1, dtype=INDEX, device=device)
    kernels.launch(topology_kernel, max(size, capacity), flags, ends, nodes.level, nodes.parent,
                   nodes.child0, size, capacity, compact, key, level, parent, first_child, walk,
                   DEPTH=depth)
    compact_tree = Tree(compact=compact, key=key, level=level, parent=parent,
                        first_child=first_child, num_patches=capacity)
    return compact_tree, ends[-1], walk


def kernel_push_down(compact_tree: Tree, links: Links, count: torch.Tensor,
                     capacity: int) -> tuple[Links, torch.Tensor]:
    """One planned push-down round of the first ``count`` links (0-dim int64) into
    ``capacity`` slots in Triton kernels: the repeats (``push_count_kernel``), their scan and
    the pushed links (``push_kernel``). Returns the (capacity,) int64 links, slots past the
    pushed ones holding slot 0's, and their total (0-dim int64; it may pass ``capacity``)."""
    n, device = links.sender.shape[0], links.sender.device
    repeats = torch.empty(n, dtype=INDEX, device=device)
    kernels.launch(push_count_kernel, n, links.receiver, count, n, compact_tree.compact,
                   compact_tree.first_child, repeats)
    ends = torch.cumsum(repeats, 0)
    pushed = Links.of(torch.empty(capacity, dtype=INDEX, device=device),
                      torch.empty(capacity, dtype=INDEX, device=device))
    kernels.launch(push_kernel, max(n, capacity), links.sender, links.receiver, count, n,
                   compact_tree.compact, compact_tree.first_child, compact_tree.key, ends,
                   capacity, pushed.sender, pushed.receiver)
    return pushed, ends[-1]


def planned_reduce(recoded: Recoded, count: torch.Tensor, bins: int,
                   capacity: int) -> tuple[Recoded, torch.Tensor]:
    """IV: the shortest link per receiver bin among the first ``count`` recoded links (0-dim
    int64), in ``capacity`` slots in link order; a bin at or past ``bins`` (the plan's NP
    times n/2) counts as one spare bin.

    Returns:
        (kept links, (capacity,) per column, slots past the kept ones holding slot 0's link;
        the kept total, 0-dim int64, which may pass ``capacity``).
    """
    if kernels.enabled(recoded.dst.device):
        return _kernel_reduce(recoded, count, bins, capacity)
    device = recoded.dst.device
    valid = slots_below(recoded.dst.shape[0], count, device)
    dst = torch.where(valid & (recoded.dst < bins), recoded.dst, bins)
    key = reduce.order_key(recoded)
    minimum = torch.full((bins + 1,), reduce.NO_LINK, dtype=INDEX, device=device)
    minimum.scatter_reduce_(0, dst, key, reduce="amin")
    keep = valid & (key == gather(minimum, dst))
    ends = torch.cumsum(keep, 0)
    slot = torch.where(keep & (ends <= capacity), ends - 1, capacity)
    index = torch.zeros(capacity + 1, dtype=INDEX, device=device)
    index.index_copy_(0, slot, torch.arange(slot.shape[0], device=device))
    return recoded.take(index[:capacity]), ends[-1]


def _kernel_reduce(recoded: Recoded, count: torch.Tensor, bins: int,
                   capacity: int) -> tuple[Recoded, torch.Tensor]:
    """``planned_reduce`` as ``minimum_kernel``, ``keep_kernel``, a scan and
    ``compact_kernel``."""
    n, device = recoded.dst.shape[0], recoded.dst.device
    keyed = (recoded.dist2, recoded.sender, recoded.dst, count, n, bins)
    minimum = torch.full((bins + 1,), reduce.NO_LINK, dtype=INDEX, device=device)
    kernels.launch(minimum_kernel, n, *keyed, minimum)
    keep = torch.empty(n, dtype=INDEX, device=device)
    kernels.launch(keep_kernel, n, *keyed, minimum, keep)
    ends = torch.cumsum(keep, 0)
    columns = [getattr(recoded, name) for name in Recoded.COLUMNS]
    kept = Recoded(*(torch.empty(capacity, dtype=c.dtype, device=device) for c in columns))
    kernels.launch(compact_kernel, max(n, capacity), keep, ends, n, capacity, *columns,
                   *(getattr(kept, name) for name in Recoded.COLUMNS))
    return kept, ends[-1]
