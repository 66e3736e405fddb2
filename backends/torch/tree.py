"""The compact tree in torch (ALGORITHM.md section 4): mark used patches, compute topology,
push-down; NP and the host copy of the tree.

The only loop runs over tree levels (mark used patches). Host reads: NP once in
compute_topology, the output length once per push-down.
"""

from __future__ import annotations

import numpy as np
import torch

from backends.torch.scene import INDEX, Links, TorchScene, Tree, gather, host_array
from framework.core.outputs import CompactTree


def mark_used_patches(scene: TorchScene, links: Links) -> torch.Tensor:
    """TREE marks: linked patches, closed over ancestors and siblings.

    One pass from the deepest level up: a row of 4 siblings is marked wholly if any of them is,
    and then marks its parent, which the next level's pass closes over its own siblings.

    Returns:
        (T,) bool marks on the scene's device.
    """
    marks = torch.zeros(scene.geometry.tree.size, dtype=torch.bool, device=scene.device)
    for chunk in links.senders + links.receivers:
        marks.index_fill_(0, chunk, True)
    for nodes, parents in zip(reversed(scene.level_nodes), reversed(scene.level_parents)):
        row = gather(marks, nodes).view(-1, 4).any(dim=1)
        marks.index_copy_(0, nodes, row.repeat_interleave(4))
        marks.index_copy_(0, parents, gather(marks, parents) | row)
    return marks


def compute_topology(scene: TorchScene, marks: torch.Tensor) -> Tree:
    """Compact indices by an exclusive scan of the marks in TREE order, and per compact patch its
    key, level, parent and first child (one host read: NP, through nonzero)."""
    nodes = scene.nodes
    compact = torch.cumsum(marks, 0, dtype=INDEX) - 1
    compact = torch.where(marks, compact, -1)
    key = torch.nonzero(marks).squeeze(1)
    parent, child0 = gather(nodes.parent, key), gather(nodes.child0, key)
    parent = torch.where(parent >= 0, gather(compact, parent.clamp(min=0)), -1)
    first_child = torch.where(child0 >= 0, gather(compact, child0.clamp(min=0)), -1)
    return Tree(compact=compact, key=key, level=gather(nodes.level, key), parent=parent,
                first_child=first_child, num_patches=int(key.shape[0]))


def push_down(scene: TorchScene, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them, same
    sender (one host read: the new length)."""
    sender, receiver = links.sender, links.receiver
    first = gather(tree.first_child, gather(tree.compact, receiver))
    repeats = torch.where(first >= 0, 4, 1)
    end = torch.cumsum(repeats, 0)
    total = int(end[-1]) if end.shape[0] else 0
    parent = torch.repeat_interleave(torch.arange(sender.shape[0], device=scene.device), repeats,
                                     output_size=total)
    rank = torch.arange(total, device=scene.device) - gather(end - repeats, parent)
    first = gather(first, parent)
    pushed = gather(tree.key, (first + rank).clamp(min=0))
    receiver = torch.where(first >= 0, pushed, gather(receiver, parent))
    return Links.of(gather(sender, parent), receiver)


def num_patches(tree: Tree) -> int:
    """NP of the compact tree (host int, no host read)."""
    return tree.num_patches


def tree_to_host(tree: Tree) -> CompactTree:
    """key, level, parent, first child as (NP,) int64 host arrays."""
    return CompactTree(*(host_array(getattr(tree, name), np.int64)
                         for name in ("key", "level", "parent", "first_child")))
