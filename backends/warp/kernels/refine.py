"""Link refinement kernels: oracle -> scan -> refine (ALGORITHM.md section 4), one thread per
queued link.

Every kernel reads the number of valid entries from a one-element device array, so the same
kernels serve the staged path (launched with the exact length) and the fused path (launched with
a capacity, counts kept on the device). Capacities are checked on the device: a write that would
not fit is skipped and the one-element ``overflow`` flag is raised, never silently truncated.
"""

from __future__ import annotations

import warp as wp

from framework.toolkit import EPS_RELATIVE_TO_DIAGONAL

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.patch import (
    CULL,
    FINAL,
    METHOD_AR,
    SPLIT_BOTH,
    SPLIT_RECEIVER,
    SPLIT_SENDER,
    Face,
    Patch,
    SceneData,
    centre,
    child_index,
    corner,
    decode,
    patch_area,
    splittable,
)


@wp.func
def solid_angle(area: wp.float32, normal: wp.vec3, d: wp.vec3, dist2: wp.float32) -> wp.float32:
    """A |n . d^| / |d|^2, +inf for coincident centres."""
    if dist2 > 0.0:
        return area * wp.abs(wp.dot(normal, d / wp.sqrt(dist2))) / dist2
    return wp.inf


@wp.func
def max_height(scene: SceneData, p: Patch, origin: wp.vec3, normal: wp.vec3,
               absolute: wp.bool) -> wp.float32:
    """Largest height (or |height|) of p's corners over the plane (origin, normal)."""
    best = -wp.inf
    for q in range(4):
        h = wp.dot(normal, corner(scene, p, q) - origin)
        if absolute:
            h = wp.abs(h)
        best = wp.max(best, h)
    return best


EPS_RELATIVE = wp.constant(EPS_RELATIVE_TO_DIAGONAL)


@wp.func
def pair_eps(fs: Face, fr: Face) -> wp.float32:
    """The plane tolerance of a link between faces fs and fr: 1e-5 times the diagonal of the
    bounding box of the two faces (ALGORITHM.md 4)."""
    low = wp.min(fs.box_min, fr.box_min)
    high = wp.max(fs.box_max, fr.box_max)
    return wp.float32(EPS_RELATIVE) * wp.length(high - low)


@wp.func
def culled(scene: SceneData, s: Patch, r: Patch, fs: Face, fr: Face) -> wp.bool:
    """The oracle's two CULL tests for link s -> r between faces fs and fr (ALGORITHM.md 4,
    Oracle 1-2): the sender on or behind the receiver's plane, or the receiver in (AR) or
    behind (IV) the sender's. Shared by ``decide`` and the root round's ``root_flags_kernel``."""
    eps = pair_eps(fs, fr)
    if max_height(scene, s, fr.origin, fr.normal, False) <= eps:
        return True
    return max_height(scene, r, fs.origin, fs.normal, scene.method == METHOD_AR) <= eps


@wp.func
def decide(scene: SceneData, s: Patch, r: Patch) -> wp.int32:
    """The oracle's decision for link s -> r: CULL, FINAL or a split."""
    fs = scene.faces[s.face]
    fr = scene.faces[r.face]
    if culled(scene, s, r, fs, fr):
        return CULL
    d = centre(scene, s) - centre(scene, r)
    dist2 = wp.dot(d, d)
    split_s = splittable(scene, s) and solid_angle(patch_area(scene, s), fs.normal, d,
                                                   dist2) > scene.omega_bin
    split_r = splittable(scene, r) and solid_angle(patch_area(scene, r), fr.normal, d,
                                                   dist2) > scene.omega_bin
    if split_s and split_r:
        return SPLIT_BOTH
    if split_s:
        return SPLIT_SENDER
    if split_r:
        return SPLIT_RECEIVER
    return FINAL


@wp.kernel
def oracle_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                  receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  decision: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.vec2i)):
    """Per queued link: decision and (child count, is FINAL); zeros past ``count[0]`` so that
    a scan over the launch's whole range gives the right totals."""
    tid = wp.tid()
    if tid >= count[0]:
        decision[tid] = CULL
        counts[tid] = wp.vec2i(0, 0)
        return
    code = decide(scene, decode(scene, sender[tid]), decode(scene, receiver[tid]))
    decision[tid] = code
    children = int(0)
    if code == SPLIT_BOTH:
        children = 16
    elif code == SPLIT_SENDER or code == SPLIT_RECEIVER:
        children = 4
    final = int(0)
    if code == FINAL:
        final = 1
    counts[tid] = wp.vec2i(children, final)


@wp.kernel
def totals_kernel(counts: wp.array(dtype=wp.vec2i), offsets: wp.array(dtype=wp.vec2i),
                  length: wp.int32, link_count: wp.array(dtype=wp.int32),
                  queue_capacity: wp.int32, link_capacity: wp.int32,
                  totals: wp.array(dtype=wp.vec2i), overflow: wp.array(dtype=wp.int32)):
    """One thread: totals (children, finals) of the exclusive scan over ``length`` entries, and
    the overflow flag if the next queue or the link list would not fit."""
    total = wp.vec2i(0, 0)
    if length > 0:
        total = offsets[length - 1] + counts[length - 1]
    totals[0] = total
    if total[0] > queue_capacity or link_count[0] + total[1] > link_capacity:
        overflow[0] = 1


@wp.func
def write_refined(scene: SceneData, code: wp.int32, s: wp.int32, r: wp.int32,
                  child_at: wp.int32, final_slot: wp.int32, next_sender: wp.array(dtype=wp.int32),
                  next_receiver: wp.array(dtype=wp.int32), link_sender: wp.array(dtype=wp.int32),
                  link_receiver: wp.array(dtype=wp.int32)):
    """Link s -> r refined by ``code``: its children at ``child_at`` (s-children major for 16),
    or itself at ``final_slot`` of the final list; writes past an array's end are skipped."""
    if code == FINAL:
        if final_slot < link_sender.shape[0]:
            link_sender[final_slot] = s
            link_receiver[final_slot] = r
        return
    if code == CULL:
        return
    ps = decode(scene, s)
    pr = decode(scene, r)
    for rank in range(16):
        q_s = rank
        q_r = rank
        if code == SPLIT_BOTH:
            q_s = rank / 4
            q_r = rank % 4
        elif rank >= 4:
            break
        slot = child_at + rank
        if slot < next_sender.shape[0]:
            child_s = s
            child_r = r
            if code != SPLIT_RECEIVER:
                child_s = child_index(scene, ps, q_s)
            if code != SPLIT_SENDER:
                child_r = child_index(scene, pr, q_r)
            next_sender[slot] = child_s
            next_receiver[slot] = child_r


@wp.kernel
def refine_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                  receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  decision: wp.array(dtype=wp.int32), offsets: wp.array(dtype=wp.vec2i),
                  link_count: wp.array(dtype=wp.int32), next_sender: wp.array(dtype=wp.int32),
                  next_receiver: wp.array(dtype=wp.int32), link_sender: wp.array(dtype=wp.int32),
                  link_receiver: wp.array(dtype=wp.int32)):
    """Per queued link: children at its child offset (s-children major for 16), or the link
    itself appended to the final list at ``link_count[0]`` + its final offset."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    at = offsets[tid]
    write_refined(scene, decision[tid], sender[tid], receiver[tid], at[0], link_count[0] + at[1],
                  next_sender, next_receiver, link_sender, link_receiver)


@wp.kernel
def advance_kernel(count: wp.array(dtype=wp.int32), totals: wp.array(dtype=wp.vec2i),
                   overflow: wp.array(dtype=wp.int32), next_count: wp.array(dtype=wp.int32),
                   link_count: wp.array(dtype=wp.int32), rounds: wp.array(dtype=wp.int32),
                   index: wp.int32):
    """One thread, after refine of round ``index``: the next queue's length, the link list's
    new length and the rounds with a non-empty queue, the most of any root chunk (the queue is
    emptied once a capacity overflowed, so later rounds do nothing)."""
    total = totals[0]
    link_count[0] = link_count[0] + total[1]
    if count[0] > 0:
        rounds[0] = wp.max(rounds[0], index + 1)
    if overflow[0] != 0:
        next_count[0] = 0
    else:
        next_count[0] = total[0]


@wp.kernel
def status_kernel(overflow: wp.array(dtype=wp.int32), links: wp.array(dtype=wp.int32),
                  rounds: wp.array(dtype=wp.int32), patches: wp.array(dtype=wp.int32),
                  recoded: wp.array(dtype=wp.int32), status: wp.array(dtype=wp.int32)):
    """One thread, at the end of a planned replay: its status words (``ReplayStatus``'s
    order: overflow, links, rounds, NP, recoded links), one launch for what five copies did."""
    status[0] = overflow[0]
    status[1] = links[0]
    status[2] = rounds[0]
    status[3] = patches[0]
    status[4] = recoded[0]


@wp.func
def root_faces(num_faces: wp.int32, pair: wp.int64) -> wp.vec2i:
    """(sender face, receiver face) of root pair ``pair`` of the ordered pairs of distinct
    faces (``framework.flow.roots``: sender face p / (F - 1), receiver face p % (F - 1), plus
    one from the sender on). int64 pair index (F (F - 1) passes 2^31 at 46,341 faces)."""
    others = wp.int64(num_faces - 1)
    s = int(pair / others)
    r = int(pair % others)
    if r >= s:
        r += 1
    return wp.vec2i(s, r)


@wp.func
def root_patch(face: wp.int32) -> Patch:
    """The root patch of ``face`` (level 0, cell (0, 0), local index 0): what ``decode`` gives
    for the face's first TREE index, without its search of the faces."""
    p = Patch()
    p.face = face
    p.level = 0
    p.i = 0
    p.j = 0
    p.t = 0
    return p


@wp.kernel
def root_flags_kernel(scene: SceneData, start: wp.int64, flags: wp.array(dtype=wp.int32)):
    """One thread per root pair ``p = start + tid``: 1 where the root oracle does not cull it
    (``culled`` on the two faces' root patches), else 0; (count,) int32."""
    tid = wp.tid()
    pair = root_faces(scene.num_faces, start + wp.int64(tid))
    s = root_patch(pair[0])
    r = root_patch(pair[1])
    keep = int(1)
    if culled(scene, s, r, scene.faces[pair[0]], scene.faces[pair[1]]):
        keep = 0
    flags[tid] = keep


@wp.kernel
def root_links_kernel(offset: wp.array(dtype=wp.int32), num_faces: wp.int32, start: wp.int64,
                      count: wp.int32, flags: wp.array(dtype=wp.int32),
                      slots: wp.array(dtype=wp.int32), sender: wp.array(dtype=wp.int32),
                      receiver: wp.array(dtype=wp.int32), queue_count: wp.array(dtype=wp.int32),
                      overflow: wp.array(dtype=wp.int32)):
    """One thread per root pair ``p = start + tid`` (``count`` pairs): a pair flagged by
    ``root_flags_kernel`` written as root link to its slot of the exclusive scan of the flags
    (``slots``, (count,) int32: pair order, no atomics). The last thread writes the number of
    root links to ``queue_count`` (0 and the ``overflow`` flag where they exceed the queue's
    slots, so that the rounds make nothing)."""
    tid = wp.tid()
    slot = slots[tid]
    capacity = sender.shape[0]
    if flags[tid] != 0 and slot < capacity:
        pair = root_faces(num_faces, start + wp.int64(tid))
        sender[slot] = offset[pair[0]]
        receiver[slot] = offset[pair[1]]
    if tid == count - 1:
        total = slot + flags[tid]
        if total > capacity:
            overflow[0] = 1
            total = 0
        queue_count[0] = total
