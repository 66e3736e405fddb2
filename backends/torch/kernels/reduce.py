"""Triton kernels of the Implicit Visibility reduction in a planned link creation
(``fast_reduce``), which reduces before it recodes: three launches and a scan, where the eager
code makes about 25, and the recode of the kept links only (``kernels.recode``, INDEXED).

``bin_search_minimum_kernel`` is the bin search of every final link reduced to what the
reduction needs: the receiver bin ``dst`` (``patch.front_bin`` of ``w^`` in the receiver's
frame, the same float32 operations as ``kernels.recode``) and the order key
(``reduce.order_key``: ``dist bits << 32 | sender``, dist the float64 ``|d|`` rounded to
float32, the sender's compact index), kept per link, and each bin's smallest key by an atomic
minimum; no sender bin, no form factor. ``keep_shortest_kernel`` flags the link that holds its
bin's minimum; after ``torch.cumsum`` of the flags, ``list_kept_kernel`` writes every kept
link's index to its slot, in link order, and 0 (the first final link) to the spare slots.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    from backends.torch.kernels.recode import _frame, _front_bin, _in_frame, _offset

    _NO_LINK: tl.constexpr = tl.constexpr(2 ** 63 - 1)


def bin_search_minimum_kernel(sender_ptr, receiver_ptr, count_ptr, n, node_face, centre64,
                              compact, tangent64, bitangent64, normal64, k, front_bins, bins,
                              dst_ptr, key_ptr, minimum_ptr, BLOCK: tl.constexpr):
    """Final link slot i < n, from its sender and receiver TREE nodes (int64): ``dst[i]``, its
    receiver bin (``bins``, the spare bin, at or past ``bins`` = the plan's NP x n/2 and past
    the count ``count_ptr[0]``), ``key[i]``, its order key (NO_LINK past the count), both
    int64, and ``minimum[dst]`` (int64, bins + 1, NO_LINK at first) lowered to the key.
    Tables as ``kernels.recode.bin_search_recode_kernel``'s (the frame in float64)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    store = i < n
    live = store & (i < tl.load(count_ptr))
    s = tl.load(sender_ptr + i, mask=live, other=0)
    r = tl.load(receiver_ptr + i, mask=live, other=0)
    fr = tl.load(node_face + r, mask=live, other=0)
    dx, dy, dz, dist2, length, wx, wy, wz = _offset(centre64, s, r, live)
    tx, ty, tz, bx, by, bz, nx, ny, nz = _frame(tangent64, bitangent64, normal64, fr, live)
    x, y, z = _in_frame(wx, wy, wz, tx, ty, tz, bx, by, bz, nx, ny, nz)
    fb_r = _front_bin(x, y, z, 1.0, k)
    s_idx = tl.load(compact + s, mask=live, other=0)
    dst = tl.load(compact + r, mask=live, other=0) * front_bins + fb_r
    dst = tl.where(live & (dst < bins), dst, bins)
    bits = length.to(tl.float32).to(tl.int32, bitcast=True)
    key = tl.where(live, (bits.to(tl.int64) << 32) | s_idx, _NO_LINK)
    tl.store(dst_ptr + i, dst, mask=store)
    tl.store(key_ptr + i, key, mask=store)
    tl.atomic_min(minimum_ptr + dst, key, mask=live)


def keep_shortest_kernel(key_ptr, dst_ptr, count_ptr, n, minimum_ptr, keep_ptr,
                         BLOCK: tl.constexpr):
    """Final link slot i < n: ``keep[i]`` (int64) = 1 where the link, below the count
    ``count_ptr[0]``, holds its bin's minimum, else 0."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    valid = (i < n) & (i < tl.load(count_ptr))
    dst = tl.load(dst_ptr + i, mask=valid, other=0)
    key = tl.load(key_ptr + i, mask=valid, other=0)
    kept = valid & (key == tl.load(minimum_ptr + dst, mask=valid, other=0))
    tl.store(keep_ptr + i, kept.to(tl.int64), mask=i < n)


def list_kept_kernel(keep_ptr, ends_ptr, n, capacity, kept_ptr, BLOCK: tl.constexpr):
    """Item i < max(n, capacity): kept link i goes to slot ``ends[i] - 1`` of ``kept`` (int64,
    capacity) where below ``capacity`` (``ends``: the inclusive scan of ``keep``, int64); slot
    i below ``capacity`` and past the kept total ``ends[n - 1]`` gets 0."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    link = i < n
    slot = tl.load(ends_ptr + i, mask=link, other=0) - 1
    move = link & (tl.load(keep_ptr + i, mask=link, other=0) != 0) & (slot < capacity)
    tl.store(kept_ptr + slot, i.to(tl.int64), mask=move)
    spare = (i < capacity) & (i >= tl.load(ends_ptr + n - 1))
    tl.store(kept_ptr + i, i.to(tl.int64) * 0, mask=spare)
