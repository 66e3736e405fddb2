"""Bin encoding kernels (ALGORITHM.md section 4): bin search and recode, one thread per final
link; bin search and the form factor evaluate their geometry in float64."""

from __future__ import annotations

import warp as wp

from backends.warp.kernels import BIN_SEARCH_REGISTERS, FORM_FACTOR_REGISTERS, capped_kernel

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.patch import (
    ANTIRADIANCE,
    METHOD_AR,
    METHOD_IV,
    PI,
    RADIANCE,
    Face,
    Patch,
    SceneData,
    centre64,
    decode,
    form_factor,
    front_bin,
)


@wp.func
def link_bins(scene: SceneData, face_s: Face, face_r: Face, d: wp.vec3d) -> wp.vec3i:
    """(fb_s, fb_r, kind) of a link whose centres differ by d = c_s - c_r (float64): the
    receiver front bin of w^ = d / |d|, the kind, and the sender's front bin of -w^ (RADIANCE)
    or +w^ (ANTIRADIANCE)."""
    w = d / wp.length(d)
    code = RADIANCE
    if scene.method == METHOD_AR and not (wp.dot(face_s.normal64, -d) > wp.float64(0.0)):
        code = ANTIRADIANCE
    towards = -w
    if code == ANTIRADIANCE:
        towards = w
    return wp.vec3i(front_bin(scene, face_s, towards), front_bin(scene, face_r, w), code)


@wp.func
def link_weight(scene: SceneData, s: Patch, r: Patch, fb_r: wp.int32) -> wp.float32:
    """pi F / C_fb_r (IV: at least 1), F the clipped point-to-polygon form factor."""
    ratio = PI * form_factor(scene, s, r) / scene.cosine_weight[fb_r]
    if scene.method == METHOD_IV:
        ratio = wp.max(1.0, ratio)
    return ratio


@wp.func
def pair_bins(scene: SceneData, s: Patch, r: Patch) -> wp.vec3i:
    """``link_bins`` of the link from patch s to patch r, from their float64 centres."""
    face_s = scene.faces[s.face]
    face_r = scene.faces[r.face]
    return link_bins(scene, face_s, face_r, centre64(face_s, s) - centre64(face_r, r))


@wp.func
def write_recoded(scene: SceneData, s: Patch, r: Patch, s_idx: wp.int32, fb_s: wp.int32,
                  at: wp.int32, slot: wp.int32, src: wp.array(dtype=wp.int32),
                  dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                  dist: wp.array(dtype=wp.float32), sender_index: wp.array(dtype=wp.int32)):
    """The recoded record of the link s -> r at ``slot``: src bin of the compact sender
    ``s_idx``, dst bin ``at``, sender index, ``link_weight`` and the centre distance."""
    src[slot] = s_idx * scene.half + fb_s
    dst[slot] = at
    sender_index[slot] = s_idx
    weight[slot] = link_weight(scene, s, r, at % scene.half)
    d = centre64(scene.faces[s.face], s) - centre64(scene.faces[r.face], r)
    dist[slot] = wp.float32(wp.length(d))


@capped_kernel(BIN_SEARCH_REGISTERS)
def bin_search_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                      receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                      fb_s: wp.array(dtype=wp.int32), fb_r: wp.array(dtype=wp.int32),
                      kind: wp.array(dtype=wp.int32)):
    """Per final link: ``link_bins``; float64 geometry."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    bins = pair_bins(scene, decode(scene, sender[tid]), decode(scene, receiver[tid]))
    fb_s[tid] = bins[0]
    fb_r[tid] = bins[1]
    kind[tid] = bins[2]


@capped_kernel(FORM_FACTOR_REGISTERS)
def recode_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                  receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  compact: wp.array(dtype=wp.int32), fb_s: wp.array(dtype=wp.int32),
                  fb_r: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                  dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                  dist: wp.array(dtype=wp.float32), sender_index: wp.array(dtype=wp.int32)):
    """Per final link: its recoded record (``write_recoded``) from the bin search's bins."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    at = compact[receiver[tid]] * scene.half + fb_r[tid]
    write_recoded(scene, decode(scene, sender[tid]), decode(scene, receiver[tid]),
                  compact[sender[tid]], fb_s[tid], at, tid, src, dst, weight, dist,
                  sender_index)


@capped_kernel(FORM_FACTOR_REGISTERS)
def bin_search_recode_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                             receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                             compact: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                             src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                             weight: wp.array(dtype=wp.float32),
                             dist: wp.array(dtype=wp.float32),
                             sender_index: wp.array(dtype=wp.int32)):
    """Per final link, bin search and recode in one pass (a planned link creation): what the
    two kernels write, without the front bins going through memory between them."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    s = decode(scene, sender[tid])
    r = decode(scene, receiver[tid])
    bins = pair_bins(scene, s, r)
    kind[tid] = bins[2]
    write_recoded(scene, s, r, compact[sender[tid]], bins[0],
                  compact[receiver[tid]] * scene.half + bins[1], tid, src, dst, weight, dist,
                  sender_index)


@wp.func
def sender_bin_of(bins: wp.vec3i) -> wp.int32:
    """``fb_s << 1 | kind`` of ``link_bins``' (fb_s, fb_r, kind): what a link's bin search keeps
    for a later recode (``write_from_bins``)."""
    return (bins[0] << 1) | bins[2]


@wp.func
def write_from_bins(scene: SceneData, sender: wp.int32, receiver: wp.int32,
                    compact: wp.array(dtype=wp.int32), at: wp.int32, sender_bin: wp.int32,
                    slot: wp.int32, kind: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                    dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                    dist: wp.array(dtype=wp.float32), sender_index: wp.array(dtype=wp.int32)):
    """The recoded record at ``slot`` of the final link between TREE patches sender -> receiver
    whose bin search gave dst bin ``at`` and ``sender_bin_of`` ``sender_bin``."""
    kind[slot] = sender_bin & 1
    write_recoded(scene, decode(scene, sender), decode(scene, receiver), compact[sender],
                  sender_bin >> 1, at, slot, src, dst, weight, dist, sender_index)


@capped_kernel(BIN_SEARCH_REGISTERS)
def bin_count_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                     receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     compact: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                     sender_bin: wp.array(dtype=wp.int32), bin_counts: wp.array(dtype=wp.int32),
                     overflow: wp.array(dtype=wp.int32)):
    """Per final link, the first pass of recoding links sorted by receiver bin: its dst bin
    and ``fb_s << 1 | kind`` (kept for ``recode_at_slot_kernel``), and one more link in
    ``bin_counts[dst]``. A dst past the counts' length raises ``overflow`` (NP outgrew the
    plan's patches)."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    bins = pair_bins(scene, decode(scene, sender[tid]), decode(scene, receiver[tid]))
    at = compact[receiver[tid]] * scene.half + bins[1]
    dst[tid] = at
    sender_bin[tid] = sender_bin_of(bins)
    if at < bin_counts.shape[0]:
        wp.atomic_add(bin_counts, at, 1)
    else:
        overflow[0] = 1


@capped_kernel(FORM_FACTOR_REGISTERS)
def recode_at_slot_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                          receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                          compact: wp.array(dtype=wp.int32), link_dst: wp.array(dtype=wp.int32),
                          sender_bin: wp.array(dtype=wp.int32), ends: wp.array(dtype=wp.int32),
                          kind: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                          dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                          dist: wp.array(dtype=wp.float32),
                          sender_index: wp.array(dtype=wp.int32)):
    """Per final link, the second pass: its recoded record written at the next slot of its
    receiver bin. ``ends`` holds each bin's first slot (the exclusive scan of the counts) and
    each claim advances it, so afterwards ``ends[i]`` is where bin i's links end (and bin
    i + 1's begin)."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    at = link_dst[tid]
    if at >= ends.shape[0]:
        return
    slot = wp.atomic_add(ends, at, 1)
    write_from_bins(scene, sender[tid], receiver[tid], compact, at, sender_bin[tid], slot, kind,
                    src, dst, weight, dist, sender_index)
