"""The compact tree in torch (ALGORITHM.md section 4): mark used patches, compute topology,
push-down; NP and the host copy of the tree.

The only loop runs over tree levels (mark used patches). Host reads: NP once in
compute_topology, the output length once per push-down.
"""

from __future__ import annotations

import numpy as np
import torch

from backends.torch.scene import INDEX, Links, TorchScene, Tree, gather, host_array
from framework.toolkit import CompactTree


def close_marks(scene: TorchScene, marks: torch.Tensor) -> torch.Tensor:
    """Closes TREE marks ((T,) bool, in place) over ancestors and siblings: from the deepest
    level up, a row of 4 siblings is marked wholly if any of them is, and then marks its parent,
    which the next level's pass closes over its own siblings; every face's root is marked too
    (a face no link names is still lit and drawn). Returns ``marks``."""
    for nodes, parents in zip(reversed(scene.level_nodes), reversed(scene.level_parents)):
        row = gather(marks, nodes).view(-1, 4).any(dim=1)
        marks.index_copy_(0, nodes, row.unsqueeze(1).expand(-1, 4).reshape(-1))
        marks.index_copy_(0, parents, gather(marks, parents) | row)
    return marks.logical_or_(scene.nodes.parent < 0)


def mark_used_patches(scene: TorchScene, links: Links) -> torch.Tensor:
    """TREE marks: linked patches and every face's root, closed over ancestors and siblings
    (``close_marks``).

    Returns:
        (T,) bool marks on the scene's device.
    """
    marks = torch.zeros(scene.geometry.tree.size, dtype=torch.bool, device=scene.device)
    for chunk in links.senders + links.receivers:
        marks.index_fill_(0, chunk, True)
    return close_marks(scene, marks)


def compact_indices(marks: torch.Tensor) -> torch.Tensor:
    """(T,) int64 compact index of each marked TREE node (exclusive scan of ``marks``), -1
    where unmarked."""
    compact = torch.cumsum(marks, 0, dtype=INDEX) - 1
    return torch.where(marks, compact, -1)


def tree_of(scene: TorchScene, compact: torch.Tensor, key: torch.Tensor, num_patches: int) -> Tree:
    """The Tree of compact indices ``compact`` ((T,) int64) and ``key`` ((P,) int64 TREE index
    per compact slot; P may exceed NP, any valid node in the spare slots)."""
    nodes = scene.nodes
    parent, child0 = gather(nodes.parent, key), gather(nodes.child0, key)
    parent = torch.where(parent >= 0, gather(compact, parent.clamp(min=0)), -1)
    first_child = torch.where(child0 >= 0, gather(compact, child0.clamp(min=0)), -1)
    return Tree(compact=compact, key=key, level=gather(nodes.level, key), parent=parent,
                first_child=first_child, num_patches=num_patches)


def compute_topology(scene: TorchScene, marks: torch.Tensor) -> Tree:
    """Compact indices by an exclusive scan of the marks in TREE order, and per compact patch its
    key, level, parent and first child (one host read: NP, through nonzero)."""
    key = torch.nonzero(marks).squeeze(1)
    return tree_of(scene, compact_indices(marks), key, int(key.shape[0]))


def push_repeats(tree: Tree, receiver: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per link ((N,) int64 receivers): the compact first child of its receiver (-1 for a leaf)
    and how many links it becomes (4 or 1), (N,) int64 each."""
    first = gather(tree.first_child, gather(tree.compact, receiver))
    return first, torch.where(first >= 0, 4, 1)


def pushed_links(tree: Tree, links: Links, first: torch.Tensor, parent: torch.Tensor,
                 rank: torch.Tensor) -> Links:
    """Slot j of the pushed list: link ``parent[j]`` ((M,) int64) to the ``rank[j]``-th child
    of its receiver (rank in [0, 4)), or the link itself where the receiver is a leaf."""
    first = gather(first, parent)
    pushed = gather(tree.key, (first + rank).clamp(min=0))
    receiver = torch.where(first >= 0, pushed, gather(links.receiver, parent))
    return Links.of(gather(links.sender, parent), receiver)


def push_down(scene: TorchScene, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them, same
    sender (one host read: the new length)."""
    first, repeats = push_repeats(tree, links.receiver)
    end = torch.cumsum(repeats, 0)
    total = int(end[-1]) if end.shape[0] else 0
    parent = torch.repeat_interleave(torch.arange(end.shape[0], device=scene.device), repeats,
                                     output_size=total)
    rank = torch.arange(total, device=scene.device) - gather(end - repeats, parent)
    return pushed_links(tree, links, first, parent, rank)


def num_patches(tree: Tree) -> int:
    """NP of the compact tree (host int, no host read)."""
    return tree.num_patches


def tree_to_host(tree: Tree) -> CompactTree:
    """key, level, parent, first child as (NP,) int64 host arrays."""
    return CompactTree(*(host_array(getattr(tree, name), np.int64)
                         for name in ("key", "level", "parent", "first_child")))
