"""Implicit Visibility reduction kernels (ALGORITHM.md section 4): write minimum, mark longer
links, compact, one thread per recoded link.

Write minimum packs ``(float bits of dist) << 32 | sender compact index`` into one uint64 and
takes its atomic minimum per receiver bin: for non-negative floats the bits order like the
values, so the minimum is the nearest sender with ties to the smallest compact index, in one
pass.

A planned IV link creation reduces before it recodes: the bin search of each final link
writes its key's minimum at once and keeps its bins (``bin_search_minimum_kernel``, 8 bytes a
link), the links that hold their bin's minimum are compacted to a list of their indices
(``keep_shortest_kernel``, or ``mark_shortest_kernel``, a scan and ``compact_kept_kernel``),
and only those are recoded (``recode_kept_kernel``), so the records of the links the reduction
drops are never written (no array of them, no form factor for them). In one-pass form each
block of ``REDUCE_BLOCK`` links scans its kept flags in shared memory and claims its output
range with one atomic add, instead of a flag per link, a scan over all of them and a second
read. Across blocks the output order is the order of the claims (within a block the
input's); IV keeps one link per receiver bin, so nothing computed from the links depends on it.

A final link holds its bin's minimum where the sender index of the minimum's key is its own: a
receiver bin belongs to one receiver patch, and a sender links to a receiver once, so within a
bin the sender identifies the link (and the comparison does not depend on the distance being
computed to the same bit twice).
"""

from __future__ import annotations

import warp as wp

from backends.warp.kernels import BIN_SEARCH_REGISTERS, FORM_FACTOR_REGISTERS, capped_kernel
from backends.warp.kernels.recode import pair_bins, sender_bin_of, write_from_bins
from backends.warp.patch import SceneData, centre64, decode

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

NO_LINK = wp.constant(wp.uint64(0xFFFFFFFFFFFFFFFF))


@wp.func
def distance_key(dist: wp.float32, sender_index: wp.int32) -> wp.uint64:
    """(bits of dist) << 32 | sender compact index: orders by dist, then by sender."""
    bits = wp.uint64(wp.cast(dist, wp.uint32))
    return (bits << wp.uint64(32)) | wp.uint64(wp.uint32(sender_index))


@wp.kernel
def clear_minimum_kernel(minimum: wp.array(dtype=wp.uint64), count: wp.array(dtype=wp.int32),
                         half: wp.int32):
    """Per receiver bin of the first ``count[0]`` patches: no link yet."""
    tid = wp.tid()
    if tid < count[0] * half:
        minimum[tid] = NO_LINK


@wp.kernel
def write_minimum_kernel(dst: wp.array(dtype=wp.int32), dist: wp.array(dtype=wp.float32),
                         sender_index: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                         minimum: wp.array(dtype=wp.uint64)):
    """Per recoded link: atomic minimum of its (dist, sender) key into its receiver bin (bins
    past the array, possible only after a patch-capacity overflow, are skipped)."""
    tid = wp.tid()
    if tid >= count[0] or dst[tid] >= minimum.shape[0]:
        return
    wp.atomic_min(minimum, dst[tid], distance_key(dist[tid], sender_index[tid]))


@wp.kernel
def mark_longer_kernel(dst: wp.array(dtype=wp.int32), dist: wp.array(dtype=wp.float32),
                       sender_index: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                       minimum: wp.array(dtype=wp.uint64), keep: wp.array(dtype=wp.int32)):
    """Per recoded link: 1 if it holds its receiver bin's minimum, else 0 (0 past count)."""
    tid = wp.tid()
    keep[tid] = holds_minimum(dst, dist, sender_index, count, minimum, tid)


@wp.func
def copy_link(tid: wp.int32, at: wp.int32, src: wp.array(dtype=wp.int32),
              dst: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
              weight: wp.array(dtype=wp.float32), dist: wp.array(dtype=wp.float32),
              sender_index: wp.array(dtype=wp.int32), out_src: wp.array(dtype=wp.int32),
              out_dst: wp.array(dtype=wp.int32), out_kind: wp.array(dtype=wp.int32),
              out_weight: wp.array(dtype=wp.float32), out_dist: wp.array(dtype=wp.float32),
              out_sender_index: wp.array(dtype=wp.int32)):
    """Recoded link ``tid`` written at slot ``at`` of the output (nothing past its capacity)."""
    if at >= out_src.shape[0]:
        return
    out_src[at] = src[tid]
    out_dst[at] = dst[tid]
    out_kind[at] = kind[tid]
    out_weight[at] = weight[tid]
    out_dist[at] = dist[tid]
    out_sender_index[at] = sender_index[tid]


#: Links per block of the one-pass mark and compact.
REDUCE_BLOCK = 256


@wp.func
def holds_minimum(dst: wp.array(dtype=wp.int32), dist: wp.array(dtype=wp.float32),
                  sender_index: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  minimum: wp.array(dtype=wp.uint64), tid: wp.int32) -> wp.int32:
    """1 if link ``tid`` (below ``count[0]``) holds its receiver bin's minimum, else 0."""
    if tid < count[0] and dst[tid] < minimum.shape[0]:
        if minimum[dst[tid]] == distance_key(dist[tid], sender_index[tid]):
            return 1
    return 0


@wp.kernel
def compact_links_kernel(keep: wp.array(dtype=wp.int32), offsets: wp.array(dtype=wp.int32),
                         count: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                         dst: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                         weight: wp.array(dtype=wp.float32), dist: wp.array(dtype=wp.float32),
                         sender_index: wp.array(dtype=wp.int32),
                         out_src: wp.array(dtype=wp.int32), out_dst: wp.array(dtype=wp.int32),
                         out_kind: wp.array(dtype=wp.int32),
                         out_weight: wp.array(dtype=wp.float32),
                         out_dist: wp.array(dtype=wp.float32),
                         out_sender_index: wp.array(dtype=wp.int32)):
    """Per recoded link: kept links written at their scanned offsets."""
    tid = wp.tid()
    if tid < count[0] and keep[tid] != 0:
        copy_link(tid, offsets[tid], src, dst, kind, weight, dist, sender_index, out_src,
                  out_dst, out_kind, out_weight, out_dist, out_sender_index)


@capped_kernel(BIN_SEARCH_REGISTERS)
def bin_search_minimum_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                              receiver: wp.array(dtype=wp.int32),
                              count: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                              link_dst: wp.array(dtype=wp.int32),
                              sender_bin: wp.array(dtype=wp.int32),
                              minimum: wp.array(dtype=wp.uint64)):
    """Per final link: the bin search, its dst bin and ``fb_s << 1 | kind`` kept (for the
    recode of the kept links), and the atomic minimum of its (dist, sender) key in its dst bin
    (dist the recode's: the float64 centre distance rounded to float32). Bins past the array,
    possible only after a patch-capacity overflow, are skipped."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    s = decode(scene, sender[tid])
    r = decode(scene, receiver[tid])
    bins = pair_bins(scene, s, r)
    at = compact[receiver[tid]] * scene.half + bins[1]
    link_dst[tid] = at
    sender_bin[tid] = sender_bin_of(bins)
    if at < minimum.shape[0]:
        d = centre64(scene.faces[s.face], s) - centre64(scene.faces[r.face], r)
        key = distance_key(wp.float32(wp.length(d)), compact[sender[tid]])
        wp.atomic_min(minimum, at, key)


@wp.func
def holds_own_minimum(link_dst: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                      count: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                      minimum: wp.array(dtype=wp.uint64), tid: wp.int32) -> wp.int32:
    """1 if final link ``tid`` (below ``count[0]``) holds its dst bin's minimum: the minimum's
    sender index is its own; else 0."""
    if tid < count[0]:
        at = link_dst[tid]
        if at < minimum.shape[0]:
            if wp.int32(minimum[at] & wp.uint64(0xFFFFFFFF)) == compact[sender[tid]]:
                return 1
    return 0


@wp.kernel
def keep_shortest_kernel(link_dst: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                         count: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                         minimum: wp.array(dtype=wp.uint64), kept_links: wp.array(dtype=wp.int32),
                         kept: wp.array(dtype=wp.int32)):
    """Mark longer links and compact in one pass, one thread per final link, launched over a
    multiple of ``REDUCE_BLOCK`` (slots past ``count[0]`` keep nothing): the index of each
    kept link in the block's claimed range of ``kept_links``. ``kept`` (1,), zero before, ends
    as the number of kept links (the caller checks it against the capacity)."""
    tid = wp.tid()
    keep = holds_own_minimum(link_dst, sender, count, compact, minimum, tid)
    flags = wp.tile(keep)
    before = wp.untile(wp.tile_scan_exclusive(flags))
    claimed = wp.tile_atomic_add(kept, wp.tile_sum(flags))
    at = claimed[0] + before
    if keep == 1 and at < kept_links.shape[0]:
        kept_links[at] = tid


@wp.kernel
def mark_shortest_kernel(link_dst: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                         count: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                         minimum: wp.array(dtype=wp.uint64), keep: wp.array(dtype=wp.int32)):
    """Per final link: 1 if it holds its dst bin's minimum, else 0 (0 past count)."""
    tid = wp.tid()
    keep[tid] = holds_own_minimum(link_dst, sender, count, compact, minimum, tid)


@wp.kernel
def compact_kept_kernel(keep: wp.array(dtype=wp.int32), offsets: wp.array(dtype=wp.int32),
                        count: wp.array(dtype=wp.int32), kept_links: wp.array(dtype=wp.int32)):
    """Per final link: a kept link's index at its scanned offset (nothing past the
    capacity)."""
    tid = wp.tid()
    if tid < count[0] and keep[tid] != 0 and offsets[tid] < kept_links.shape[0]:
        kept_links[offsets[tid]] = tid


@capped_kernel(FORM_FACTOR_REGISTERS)
def recode_kept_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                       receiver: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                       link_dst: wp.array(dtype=wp.int32), sender_bin: wp.array(dtype=wp.int32),
                       kept_links: wp.array(dtype=wp.int32), kept: wp.array(dtype=wp.int32),
                       kind: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                       dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                       dist: wp.array(dtype=wp.float32), sender_index: wp.array(dtype=wp.int32)):
    """Per kept link (slot below ``kept[0]`` and the capacity): its recoded record from the
    bins its bin search kept. One thread per kept link: the form factor runs in full warps,
    not in the lanes a block pass over all links leaves to the kept ones."""
    slot = wp.tid()
    if slot >= kept[0] or slot >= src.shape[0]:
        return
    tid = kept_links[slot]
    write_from_bins(scene, sender[tid], receiver[tid], compact, link_dst[tid], sender_bin[tid],
                    slot, kind, src, dst, weight, dist, sender_index)
