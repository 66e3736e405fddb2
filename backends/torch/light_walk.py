"""The tree walk of push and pull padded to its room (``light.Hierarchy``), and the same walk made
on the device from a planned link creation's buffers and counts.

``light.hierarchy`` builds a walk from a tree cut to its NP patches, with shapes from host
counts, and ``padded`` pads it to the pool's room. A frame of a moving scene on CUDA gets its
tree in a plan's buffers (``scene.PlannedTree``), whose NP and walk counts are on the device
too: ``fill_planned`` then writes the padded walk in place from those, in operations whose shapes
are the room's alone, so ``light.StatePool`` replays it from one CUDA graph per room instead of
issuing some 40 operations a frame (0.6 ms of the host's time per frame of the dynamic box on
an H100 in a cProfile run, not archived: the longest part of its direct-light phase).
"""

from __future__ import annotations

import torch

from backends.torch.scene import INDEX, PlannedTree
from backends.torch.scene import gather as rows
from framework.toolkit import STATUS_WORDS, ReplayStatus

#: The status word holding NP (``ReplayStatus`` field order).
PATCHES_WORD = list(ReplayStatus.__dataclass_fields__).index("patches")


def tensors(walk) -> tuple[torch.Tensor, ...]:
    """Every tensor of a Hierarchy ``walk``: face, leaves, the children, the parents."""
    return (walk.face, walk.leaves, *walk.children, *walk.parents)


def sizes(walk) -> tuple[int, ...]:
    """What a walk's room covers: its leaves and the inner patches of every level."""
    return (int(walk.leaves.shape[0]), *(int(p.shape[0]) for p in walk.parents))


def pad(index: torch.Tensor, size: int) -> torch.Tensor:
    """``index`` ((M, ...) int64) to ``size`` rows, the first row repeated (0 if M = 0)."""
    extra = size - index.shape[0]
    if extra == 0:
        return index
    first = index[:1] if index.shape[0] else index.new_zeros((1, *index.shape[1:]))
    return torch.cat([index, first.expand(extra, *index.shape[1:])])


def padded(walk, rows_: int, room: tuple[int, ...]):
    """``walk`` (a Hierarchy) padded to ``rows_`` faces, and to ``room``'s leaves and inner
    patches: a Hierarchy of new tensors where any is padded."""
    leaves, *levels = room
    return type(walk)(face=pad(walk.face, rows_), leaves=pad(walk.leaves, leaves),
                      children=tuple(map(pad, walk.children, levels)),
                      parents=tuple(map(pad, walk.parents, levels)))


def empty(kind: type, rows_: int, room: tuple[int, ...], device: torch.device):
    """A Hierarchy of class ``kind`` with uninitialised int64 tensors of ``rows_`` faces and
    ``room``'s leaves and inner patches per level."""
    leaves, *levels = room

    def new(*shape: int) -> torch.Tensor:
        return torch.empty(shape, dtype=INDEX, device=device)
    return kind(face=new(rows_), leaves=new(leaves), children=tuple(new(m, 4) for m in levels),
                parents=tuple(new(m) for m in levels))


def _first_or(index: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """``index`` where below ``count`` (0-dim), else 0: the rows of a padded list."""
    return torch.where(index < count, index, 0)


def fill_planned(walk, planned: PlannedTree, node_face: torch.Tensor) -> None:
    """Writes the padded walk of ``planned``'s NP patches into ``walk`` (a Hierarchy of the
    room's shapes, as many levels as the tree's walk has) from the counts on the device: the
    values ``padded(hierarchy(scene, tree), ...)`` gives, in operations of fixed shapes (no host
    read), so that a CUDA graph of it serves every frame whose sizes fit the room.

    Inner patches are ordered by level, then compact index, the leaves by compact index (one
    stable sort of every slot, those past NP after the leaves); each list is padded with its
    first entry, the faces with the first patch's. ``node_face``: (T,) int64 face of every TREE
    node.
    """
    status, device = planned.status, planned.status.device
    levels = len(walk.parents)
    count = status[PATCHES_WORD]
    counts = status[STATUS_WORDS:]
    inner = counts[1:1 + levels]
    slot = torch.arange(planned.level.shape[0], dtype=INDEX, device=device)
    rank = torch.where(planned.first_child >= 0, planned.level, levels)
    order = torch.argsort(torch.where(slot < count, rank, levels + 1), stable=True)
    ends = torch.cumsum(inner, 0)
    quad = torch.arange(4, dtype=INDEX, device=device)
    for level, (parents, children) in enumerate(zip(walk.parents, walk.children)):
        row = torch.arange(parents.shape[0], dtype=INDEX, device=device)
        parents.copy_(order[ends[level] - inner[level] + _first_or(row, inner[level])])
        children.copy_(rows(planned.first_child, parents).unsqueeze(1) + quad)
    row = torch.arange(walk.leaves.shape[0], dtype=INDEX, device=device)
    inner_total = ends[-1] if levels else torch.zeros((), dtype=INDEX, device=device)
    walk.leaves.copy_(order[inner_total + _first_or(row, counts[0])])
    row = torch.arange(walk.face.shape[0], dtype=INDEX, device=device)
    walk.face.copy_(rows(node_face, rows(planned.key, _first_or(row, count))))
