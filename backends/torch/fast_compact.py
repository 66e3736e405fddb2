"""The compact tree of a planned link creation and its push-down (the ``mark``, ``topology``
and ``push_down`` steps of ``fast_plan.TorchLowering``), every length fixed by the plan and the
counts kept on the device: in tensor ops, or in Triton kernels where ``kernels.enabled``
(``kernels.tree``; the same results, slot for slot, spare slots included). The tensor-op
push-down shares the refinement rounds' slot expansion (``fast_rounds.expand``).
"""

from __future__ import annotations

import torch

from backends.torch import kernels, light, tree
from backends.torch.fast_rounds import expand, placeholder
from backends.torch.kernels.tree import (close_kernel, occupy_kernel, push_count_kernel,
                                         push_kernel, topology_kernel)
from backends.torch.scene import INDEX, Links, TorchScene, Tree, slots_below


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


def _kernel_push_down(compact_tree: Tree, links: Links, count: torch.Tensor,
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


def planned_push_down(compact_tree: Tree, links: Links, count: torch.Tensor,
                      capacity: int) -> tuple[Links, torch.Tensor]:
    """One push-down round of the first ``count`` links (0-dim int64) into ``capacity`` slots,
    in Triton kernels where ``kernels.enabled`` (``_kernel_push_down``). Returns the
    (capacity,) int64 links, slots past the pushed ones holding slot 0's, and their total
    (0-dim int64; it may pass ``capacity``)."""
    device = links.sender.device
    if kernels.enabled(device):
        return _kernel_push_down(compact_tree, links, count, capacity)
    valid = slots_below(links.sender.shape[0], count, device)
    first, repeats = tree.push_repeats(compact_tree, links.receiver)
    repeats = torch.where(valid, repeats, 0)
    ends = torch.cumsum(repeats, 0)
    parent, rank = expand(repeats, ends, capacity)
    pushed = tree.pushed_links(compact_tree, links, first, parent, rank.clamp(0, 3))
    total = ends[-1]
    return placeholder(pushed, slots_below(capacity, total, device)), total
