"""Triton kernels of ``backends.torch.tree`` in a planned link creation: the used patches closed
over ancestors and siblings in two launches, where the eager ``tree.close_marks`` makes three
launches and two gathers per level, and compute topology in one launch after a scan of the
marks, where the eager code makes about 25.

``occupy_kernel`` flags, per final link, every TREE node on the paths from its sender and its
receiver up to their roots (a walk stops at a node already flagged: whoever flagged it walks on
to the root). ``close_kernel`` then marks a node where its own subtree (a root) or a sibling's
holds a linked patch, which is ``close_marks``' result: a row of 4 siblings is marked wholly if
any of them is, and so is their parent. ``topology_kernel`` writes each marked node's compact
index and its compact slot's key, level, parent and first child, and counts the tree walk's
shapes (``light.walk_counts``) per program, one atomic add per level.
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

    @triton.jit
    def _compact_of(node, marks_ptr, ends_ptr):
        """The compact index of TREE node ``node`` (-1 for -1 or an unmarked node)."""
        some = node >= 0
        marked = tl.load(marks_ptr + node, mask=some, other=0) != 0
        return tl.where(some & marked, tl.load(ends_ptr + node, mask=some, other=0) - 1, -1)

    @triton.jit
    def _entry(x, slot, live, marks_ptr, ends_ptr, level_ptr, parent_ptr, child0_ptr, key_ptr,
               level_out, parent_out, first_child_out):
        """Writes compact slot ``slot``'s entry of TREE node ``x`` where ``live``: key, level,
        compact parent and compact first child; returns the walk's bin of each (the leaves 0,
        an inner patch its level + 1)."""
        level = tl.load(level_ptr + x, mask=live, other=0)
        parent = _compact_of(tl.load(parent_ptr + x, mask=live, other=-1), marks_ptr, ends_ptr)
        first = _compact_of(tl.load(child0_ptr + x, mask=live, other=-1), marks_ptr, ends_ptr)
        tl.store(key_ptr + slot, x, mask=live)
        tl.store(level_out + slot, level, mask=live)
        tl.store(parent_out + slot, parent, mask=live)
        tl.store(first_child_out + slot, first, mask=live)
        return tl.where(first >= 0, level + 1, 0)

    @triton.jit
    def _first_child(receiver_ptr, i, valid, compact_ptr, first_child_ptr):
        """The compact first child of link slot i's receiver where ``valid`` (-1: a leaf)."""
        receiver = tl.load(receiver_ptr + i, mask=valid, other=0)
        compact = tl.load(compact_ptr + receiver, mask=valid, other=0)
        return tl.load(first_child_ptr + compact, mask=valid, other=-1)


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
    """TREE node x < n: ``marks`` (int8, 0 or 1) = 1 at a face's root (a face no link names
    is still lit and drawn), else whether any of the 4 children of x's parent is occupied."""
    x = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = x < n
    parent = tl.load(parent_ptr + x, mask=live, other=-1)
    root = parent < 0
    first = tl.load(child0_ptr + parent, mask=live & ~root, other=0)
    mark = tl.load(occupied_ptr + x, mask=live & root, other=0)
    for k in tl.static_range(4):
        mark = mark | tl.load(occupied_ptr + first + k, mask=live & ~root, other=0)
    tl.store(marks_ptr + x, tl.where(root, 1, mark).to(tl.int8), mask=live)



def topology_kernel(marks_ptr, ends_ptr, level_ptr, parent_ptr, child0_ptr, n, capacity,
                    compact_ptr, key_ptr, level_out, parent_out, first_child_out, walk_ptr,
                    DEPTH: tl.constexpr, BLOCK: tl.constexpr):
    """Compute topology of a planned link creation, item i < max(n, capacity); n TREE nodes,
    ``ends`` the inclusive scan (int64) of the marks (int8, 0 or 1). Node i < n: its compact
    index ``compact[i]`` (-1 unmarked) and, marked with a slot below ``capacity``, that slot's
    entry (``_entry``), counted into ``walk`` ((DEPTH + 1,) int64, by the walk's bin). Slot
    i below ``capacity`` and past NP (``ends[n - 1]``): node 0's entry, uncounted, as
    ``tree.tree_of`` gives a spare slot's key 0."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    node = i < n
    marked = tl.load(marks_ptr + i, mask=node, other=0) != 0
    slot = tl.load(ends_ptr + i, mask=node, other=0) - 1
    tl.store(compact_ptr + i, tl.where(marked, slot, -1), mask=node)
    write = marked & (slot < capacity)
    walk = _entry(i, slot, write, marks_ptr, ends_ptr, level_ptr, parent_ptr, child0_ptr,
                  key_ptr, level_out, parent_out, first_child_out)
    for k in tl.static_range(DEPTH + 1):
        tl.atomic_add(walk_ptr + k, tl.sum((write & (walk == k)).to(tl.int64)))
    spare = (i < capacity) & (i >= tl.load(ends_ptr + n - 1))
    _entry(i * 0, i, spare, marks_ptr, ends_ptr, level_ptr, parent_ptr, child0_ptr, key_ptr,
           level_out, parent_out, first_child_out)


def push_count_kernel(receiver_ptr, count_ptr, n, compact_ptr, first_child_ptr, repeats_ptr,
                      BLOCK: tl.constexpr):
    """Link slot i < n: ``repeats[i]`` (int64) = 4 where the receiver has children in the
    compact tree, 1 where it is a leaf, 0 at or past ``count_ptr[0]``."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    first = _first_child(receiver_ptr, i, valid, compact_ptr, first_child_ptr)
    tl.store(repeats_ptr + i, tl.where(valid, tl.where(first >= 0, 4, 1), 0).to(tl.int64),
             mask=i < n)


def push_kernel(sender_ptr, receiver_ptr, count_ptr, n, compact_ptr, first_child_ptr, key_ptr,
                ends_ptr, capacity, sender_out, receiver_out, BLOCK: tl.constexpr):
    """Push-down of link slot i < ``count_ptr[0]`` (of n): its 4 links to the receiver's
    children, or itself where the receiver is a leaf, at the slots from its offset (``ends``:
    the inclusive scan of ``push_count_kernel``'s repeats) below ``capacity``. Slot i below
    ``capacity`` past the total ``ends[n - 1]``: slot 0's pushed link (link 0 to its
    receiver's first child, or link 0), as ``tree.pushed_links`` and the plan's placeholders
    give."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    first = _first_child(receiver_ptr, i, valid, compact_ptr, first_child_ptr)
    s = tl.load(sender_ptr + i, mask=valid, other=0)
    r = tl.load(receiver_ptr + i, mask=valid, other=0)
    start = tl.load(ends_ptr + i, mask=valid, other=0) - tl.where(first >= 0, 4, 1)
    for rank in tl.static_range(4):
        slot = start + rank
        write = valid & ((first >= 0) | (rank == 0)) & (slot < capacity)
        child = tl.load(key_ptr + first + rank, mask=write & (first >= 0), other=0)
        tl.store(sender_out + slot, s, mask=write)
        tl.store(receiver_out + slot, tl.where(first >= 0, child, r), mask=write)
    spare = (i < capacity) & (i >= tl.load(ends_ptr + n - 1))
    zero = i * 0
    first = _first_child(receiver_ptr, zero, spare, compact_ptr, first_child_ptr)
    child = tl.load(key_ptr + first, mask=spare & (first >= 0), other=0)
    tl.store(sender_out + i, tl.load(sender_ptr + zero, mask=spare, other=0), mask=spare)
    tl.store(receiver_out + i, tl.where(first >= 0, child,
                                        tl.load(receiver_ptr + zero, mask=spare, other=0)),
             mask=spare)
