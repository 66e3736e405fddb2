"""One planned refinement round's writes as one Triton kernel: each queued link writes itself
to the final list if FINAL and its 4 or 16 children to the next queue if split (s-children
major, as ``refine.children_at``), at the offsets of the scan of the oracle's packed counts
(``children << 32 | final``). It replaces the eager round's slot expansion (a binary search
of every child slot), the children's gathers and the final list's scatter."""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl


def refine_kernel(sender_ptr, receiver_ptr, decision_ptr, ends_ptr, count_ptr, n,
                  num_final_ptr, capacity, child0_ptr, final_s_ptr, final_r_ptr, next_s_ptr,
                  next_r_ptr, following, BLOCK: tl.constexpr):
    """Queued link i < ``count_ptr[0]`` (of a launch of n): ``ends`` is the inclusive scan of
    the packed counts (int64); finals go to slot ``num_final_ptr[0]`` + their offset when below
    ``capacity``, children to their offset when below ``following`` (more raise the plan's
    overflow flag, which the caller takes from the scan's total)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    s = tl.load(sender_ptr + i, mask=valid, other=0)
    r = tl.load(receiver_ptr + i, mask=valid, other=0)
    decision = tl.load(decision_ptr + i, mask=valid, other=0)
    children = tl.where(decision == 4, 16, tl.where(decision >= 2, 4, 0)).to(tl.int64)
    is_final = decision == 1
    start = tl.load(ends_ptr + i, mask=valid, other=0) - ((children << 32)
                                                         | is_final.to(tl.int64))
    final_slot = tl.load(num_final_ptr) + (start & 0xFFFFFFFF)
    keep = valid & is_final & (final_slot < capacity)
    tl.store(final_s_ptr + final_slot, s, mask=keep)
    tl.store(final_r_ptr + final_slot, r, mask=keep)
    split_s = (decision == 2) | (decision == 4)
    split_r = (decision == 3) | (decision == 4)
    s_base = tl.where(split_s, tl.load(child0_ptr + s, mask=valid & split_s, other=0), s)
    r_base = tl.where(split_r, tl.load(child0_ptr + r, mask=valid & split_r, other=0), r)
    first = start >> 32
    for rank in tl.static_range(16):
        slot = first + rank
        write = valid & (rank < children) & (slot < following)
        q_s = tl.where(decision == 4, rank >> 2, tl.where(decision == 2, rank, 0))
        q_r = tl.where(decision == 4, rank & 3, tl.where(decision == 3, rank, 0))
        tl.store(next_s_ptr + slot, s_base + q_s, mask=write)
        tl.store(next_r_ptr + slot, r_base + q_r, mask=write)
