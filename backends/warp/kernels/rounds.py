"""A planned refinement round in one pass: oracle, scan and refine fused (ALGORITHM.md section 4).

The three-pass round (``refine.oracle_kernel``, ``wp.utils.array_scan``, ``refine.refine_kernel``)
writes each link's decision and counts, scans them over the whole queue and reads the link
again to write its children. Here each block of ``ROUND_BLOCK`` links decides, scans its own
counts in shared memory (``wp.tile_scan_exclusive``) and claims its output ranges with one
64-bit atomic add on its round's cursor, ``finals << 32 | children``, then writes: the queue is
read once and no per-link counts reach global memory. A round takes its queue length and its
final links' offset from the earlier rounds' cursors (after the final links of the root
chunks before, ``link_base``), so nothing runs between rounds (``close_rounds_kernel`` adds
them to the final list once after a chunk's last round). In a planned link creation the round also flags
the subtrees of each final link (mark used patches' first pass), so the final links are not
read again for it.

The output order across blocks is the order in which blocks claim their ranges, so it varies
from run to run on a GPU; within a block it is the queue's order. Link sets, and everything
computed from them, are the same (the conformance tests compare link lists as sets). On the
CPU a block is one lane (Warp's CPU tile semantics) and the order is the queue's.
"""

from __future__ import annotations

import warp as wp

from backends.warp.kernels.refine import decide, write_refined
from backends.warp.kernels.tree import occupy
from backends.warp.patch import CULL, FINAL, SPLIT_BOTH, SPLIT_RECEIVER, SPLIT_SENDER, SceneData, decode

wp.set_module_options({"enable_backward": False})

#: Links per block: the children of a block (at most 16 each) and its finals must fit the 16
#: bits of a packed count.
ROUND_BLOCK = 256
FINAL_SHIFT = wp.constant(16)
CHILD_MASK = wp.constant(0xFFFF)


@wp.func
def packed_count(code: wp.int32) -> wp.int32:
    """A decision's (children, is FINAL) as ``final << 16 | children``."""
    if code == SPLIT_BOTH:
        return 16
    if code == SPLIT_SENDER or code == SPLIT_RECEIVER:
        return 4
    if code == FINAL:
        return 1 << FINAL_SHIFT
    return 0


@wp.func
def cursor_step(packed: wp.int32) -> wp.int64:
    """A block's packed totals as the cursor's ``finals << 32 | children``."""
    finals = wp.int64(packed >> FINAL_SHIFT)
    return (finals << wp.int64(32)) | wp.int64(packed & CHILD_MASK)


@wp.func
def round_count(first_count: wp.array(dtype=wp.int32), cursors: wp.array(dtype=wp.int64),
                overflow: wp.array(dtype=wp.int32), index: wp.int32) -> wp.int32:
    """The queue's length in round ``index``: the root links' in round 0, else the children
    the round before claimed, 0 once a capacity overflowed (the later rounds then do nothing)."""
    if index == 0:
        return first_count[0]
    if overflow[0] != 0:
        return 0
    return int(cursors[index - 1] & wp.int64(0xFFFFFFFF))


@wp.func
def links_before(cursors: wp.array(dtype=wp.int64), index: wp.int32) -> wp.int32:
    """The final links the rounds before ``index`` wrote (the high words of their cursors)."""
    links = int(0)
    for q in range(index):
        links += int(cursors[q] >> wp.int64(32))
    return links


@wp.kernel
def round_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                 receiver: wp.array(dtype=wp.int32), first_count: wp.array(dtype=wp.int32),
                 cursors: wp.array(dtype=wp.int64), index: wp.int32,
                 cursor: wp.array(dtype=wp.int64), queue_capacity: wp.int32,
                 link_capacity: wp.int32, next_sender: wp.array(dtype=wp.int32),
                 next_receiver: wp.array(dtype=wp.int32), link_sender: wp.array(dtype=wp.int32),
                 link_receiver: wp.array(dtype=wp.int32), overflow: wp.array(dtype=wp.int32),
                 mark: wp.int32, occupied: wp.array(dtype=wp.int32),
                 counts: wp.array(dtype=wp.int64), link_base: wp.array(dtype=wp.int32)):
    """Round ``index``, one thread per queue slot, launched over a multiple of ``ROUND_BLOCK``
    slots (slots past the queue's length take part in the block's scan with nothing to write).

    Each round has a cursor of its own, ``cursors[index]`` (int64, zero before the first
    round, as ``counts``; ``cursor`` is that element as a one-element array): blocks advance it by their
    packed totals, ``finals << 32 | children``. The round's queue length and the final list's
    length before it come from the earlier rounds' cursors (``round_count``,
    ``links_before``), so no bookkeeping launch runs between rounds; thread 0 records the
    length in ``counts[index]``. The final links follow the ``link_base[0]`` of the root chunks
    refined before. ``overflow`` is raised where the next queue would exceed
    ``queue_capacity`` or the final list ``link_capacity``. With ``mark`` 1, a final link also
    flags the subtrees of its sender and receiver in ``occupied`` (T,), as
    ``tree.occupy_kernel`` would after the last round (the first step of mark used patches).
    """
    tid = wp.tid()
    count = round_count(first_count, cursors, overflow, index)
    if tid == 0:
        counts[index] = wp.int64(count)
    code = int(CULL)
    s = int(0)
    r = int(0)
    if tid < count:
        s = sender[tid]
        r = receiver[tid]
        code = decide(scene, decode(scene, s), decode(scene, r))
    mine = packed_count(code)
    tile = wp.tile(mine)
    before = wp.untile(wp.tile_scan_exclusive(tile))
    claimed = wp.tile_atomic_add(cursor, wp.tile_map(cursor_step, wp.tile_sum(tile)))
    base = claimed[0]
    child_at = int(base & wp.int64(0xFFFFFFFF)) + (before & CHILD_MASK)
    final_slot = (link_base[0] + links_before(cursors, index) + int(base >> wp.int64(32))
                  + (before >> FINAL_SHIFT))
    if child_at + (mine & CHILD_MASK) > queue_capacity or (code == FINAL and final_slot >= link_capacity):
        overflow[0] = 1
    write_refined(scene, code, s, r, child_at, final_slot, next_sender, next_receiver,
                  link_sender, link_receiver)
    if mark != 0 and code == FINAL:
        occupy(scene, occupied, s)
        occupy(scene, occupied, r)


@wp.kernel
def close_rounds_kernel(cursors: wp.array(dtype=wp.int64), counts: wp.array(dtype=wp.int64),
                        num_rounds: wp.int32, link_count: wp.array(dtype=wp.int32),
                        rounds: wp.array(dtype=wp.int32)):
    """One thread, after the last of a root chunk's ``num_rounds`` rounds: its final links
    added to the final list's length, and the rounds with a non-empty queue, the most of any
    chunk (the cursors are zeroed after it for the next chunk)."""
    link_count[0] = link_count[0] + links_before(cursors, num_rounds)
    ran = int(0)
    for q in range(num_rounds):
        if counts[q] > wp.int64(0):
            ran += 1
    rounds[0] = wp.max(rounds[0], ran)
