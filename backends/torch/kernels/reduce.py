"""Triton kernels of ``backends.torch.reduce`` in a planned link creation: the Implicit
Visibility reduction in three launches and a scan, where the eager code makes about 25.

``minimum_kernel`` writes each receiver bin's smallest order key (``reduce.order_key``:
``dist2 bits << 32 | sender``) by an atomic minimum; ``keep_kernel`` flags the link that holds
it; after ``torch.cumsum`` of the flags, ``compact_kernel`` writes every kept link's columns to
its slot, in link order, and fills the spare slots with slot 0's link, as the eager gather of a
zero index does.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    @triton.jit
    def _keyed(dist2_ptr, sender_ptr, dst_ptr, count_ptr, i, n, bins):
        """(order key, receiver bin, valid) of link slot i: valid below ``count_ptr[0]`` and n;
        a bin at or past ``bins`` (a patch past the plan's NP) goes to the spare bin ``bins``."""
        valid = (i < n) & (i < tl.load(count_ptr))
        bits = tl.load(dist2_ptr + i, mask=valid, other=0.0).to(tl.int32, bitcast=True)
        key = (bits.to(tl.int64) << 32) | tl.load(sender_ptr + i, mask=valid, other=0)
        dst = tl.load(dst_ptr + i, mask=valid, other=0)
        return key, tl.where(dst < bins, dst, bins), valid

    @triton.jit
    def _move(column_ptr, out_ptr, source, slot, mask):
        tl.store(out_ptr + slot, tl.load(column_ptr + source, mask=mask), mask=mask)

    @triton.jit
    def _move_links(source, slot, mask, src_ptr, dst_ptr, kind_ptr, weight_ptr, dist_ptr,
                    dist2_ptr, sender_ptr, src_out, dst_out, kind_out, weight_out, dist_out,
                    dist2_out, sender_out):
        """Every column of links ``source`` to slots ``slot`` where ``mask``."""
        _move(src_ptr, src_out, source, slot, mask)
        _move(dst_ptr, dst_out, source, slot, mask)
        _move(kind_ptr, kind_out, source, slot, mask)
        _move(weight_ptr, weight_out, source, slot, mask)
        _move(dist_ptr, dist_out, source, slot, mask)
        _move(dist2_ptr, dist2_out, source, slot, mask)
        _move(sender_ptr, sender_out, source, slot, mask)


def minimum_kernel(dist2_ptr, sender_ptr, dst_ptr, count_ptr, n, bins, minimum_ptr,
                   BLOCK: tl.constexpr):
    """Link slot i (of n): ``minimum[bin]`` (int64, bins + 1, NO_LINK at first) lowered to its
    order key."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    key, dst, valid = _keyed(dist2_ptr, sender_ptr, dst_ptr, count_ptr, i, n, bins)
    tl.atomic_min(minimum_ptr + dst, key, mask=valid)


def keep_kernel(dist2_ptr, sender_ptr, dst_ptr, count_ptr, n, bins, minimum_ptr, keep_ptr,
                BLOCK: tl.constexpr):
    """Link slot i < n: ``keep[i]`` (int64) = 1 where the link holds its bin's minimum, else 0."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    key, dst, valid = _keyed(dist2_ptr, sender_ptr, dst_ptr, count_ptr, i, n, bins)
    kept = valid & (key == tl.load(minimum_ptr + dst, mask=valid, other=0))
    tl.store(keep_ptr + i, kept.to(tl.int64), mask=i < n)


def compact_kernel(keep_ptr, ends_ptr, n, capacity, src_ptr, dst_ptr, kind_ptr, weight_ptr,
                   dist_ptr, dist2_ptr, sender_ptr, src_out, dst_out, kind_out, weight_out,
                   dist_out, dist2_out, sender_out, BLOCK: tl.constexpr):
    """Item i < max(n, capacity): kept link i goes to slot ``ends[i] - 1`` where below
    ``capacity`` (``ends``: the inclusive scan of ``keep``, int64); slot i below ``capacity``
    and past the kept total ``ends[n - 1]`` gets link 0. Columns as ``Recoded.COLUMNS``."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    link = i < n
    slot = tl.load(ends_ptr + i, mask=link, other=0) - 1
    move = link & (tl.load(keep_ptr + i, mask=link, other=0) != 0) & (slot < capacity)
    spare = (i < capacity) & (i >= tl.load(ends_ptr + n - 1))
    _move_links(i, slot, move, src_ptr, dst_ptr, kind_ptr, weight_ptr, dist_ptr, dist2_ptr,
                sender_ptr, src_out, dst_out, kind_out, weight_out, dist_out, dist2_out,
                sender_out)
    _move_links(i * 0, i, spare, src_ptr, dst_ptr, kind_ptr, weight_ptr, dist_ptr, dist2_ptr,
                sender_ptr, src_out, dst_out, kind_out, weight_out, dist_out, dist2_out,
                sender_out)
