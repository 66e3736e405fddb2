"""Triton kernels of ``backends.torch.tree``'s marks in a planned link creation: the used patches
closed over ancestors and siblings in two launches, where the eager ``tree.close_marks`` makes
three launches and two gathers per level.

``occupy_kernel`` flags, per final link, every TREE node on the paths from its sender and its
receiver up to their roots (a walk stops at a node already flagged: whoever flagged it walks on
to the root). ``close_kernel`` then marks a node where its own subtree (a root) or a sibling's
holds a linked patch, which is ``close_marks``' result: a row of 4 siblings is marked wholly if
any of them is, and so is their parent.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    @triton.jit
    def _occupy_path(node, walking, parent_ptr, occupied_ptr, DEPTH: tl.constexpr):
        """Flags ``node`` and its ancestors where ``walking``, up to DEPTH + 1 nodes, stopping
        at a node already flagged or past a root."""
        walking = walking & (node >= 0)
        for _ in tl.static_range(DEPTH + 1):
            seen = tl.load(occupied_ptr + node, mask=walking, other=1)
            walking = walking & (seen == 0)
            tl.store(occupied_ptr + node, tl.full(node.shape, 1, tl.int8), mask=walking)
            node = tl.load(parent_ptr + node, mask=walking, other=-1)
            walking = walking & (node >= 0)


def occupy_kernel(sender_ptr, receiver_ptr, count_ptr, n, parent_ptr, occupied_ptr,
                  DEPTH: tl.constexpr, BLOCK: tl.constexpr):
    """Link slot i < ``count_ptr[0]`` (of n): ``occupied`` (int8) = 1 on the paths of its sender
    and receiver to their roots (``parent_ptr``: int64 parent per TREE node, -1 at roots);
    DEPTH bounds a path's length (the layout's deepest level)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    _occupy_path(tl.load(sender_ptr + i, mask=valid, other=-1), valid, parent_ptr,
                 occupied_ptr, DEPTH)
    _occupy_path(tl.load(receiver_ptr + i, mask=valid, other=-1), valid, parent_ptr,
                 occupied_ptr, DEPTH)


def close_kernel(occupied_ptr, parent_ptr, child0_ptr, n, marks_ptr, BLOCK: tl.constexpr):
    """TREE node x < n: ``marks`` (int8, 0 or 1) = occupied[x] at a root, else whether any of
    the 4 children of x's parent is occupied."""
    x = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = x < n
    parent = tl.load(parent_ptr + x, mask=live, other=-1)
    root = parent < 0
    first = tl.load(child0_ptr + parent, mask=live & ~root, other=0)
    mark = tl.load(occupied_ptr + x, mask=live & root, other=0)
    for k in tl.static_range(4):
        mark = mark | tl.load(occupied_ptr + first + k, mask=live & ~root, other=0)
    tl.store(marks_ptr + x, mark, mask=live)
