"""Push and pull over lists of the inner patches of each tree level (ALGORITHM.md section 5).

``level_list`` sorts the inner patches of a compact tree by level, on the device: a count per
level, their exclusive scan, then each inner patch claims a slot of its level with one atomic
(the order within a level does not matter: its patches are independent). A push or pull of
level l then runs one thread per (inner patch of l, front bin), launched over a bound on the
level's inner patches known from the TREE layout, each thread reading the level's count on the
device. Before, each level's launch covered every (patch, bin) of the state and most threads
only found that their patch was of another level.

A thread reads its parent's bin once and updates the same bin of the 4 children, which are
consecutive compact patches: the bins of a warp are side by side.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def level_count_kernel(level: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                       num_patches: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32)):
    """Per compact patch below ``num_patches[0]``: counts an inner patch in ``counts[level]``
    ((depth,) int32, zeroed before)."""
    p = wp.tid()
    if p < num_patches[0] and first_child[p] >= 0:
        wp.atomic_add(counts, level[p], 1)


@wp.kernel
def level_start_kernel(counts: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                       cursor: wp.array(dtype=wp.int32)):
    """One thread: ``starts`` the exclusive scan of ``counts`` ((depth,) int32), ``cursor`` a
    copy of it for the scatter."""
    total = int(0)
    for l in range(counts.shape[0]):
        starts[l] = total
        cursor[l] = total
        total += counts[l]


@wp.kernel
def level_scatter_kernel(level: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                         num_patches: wp.array(dtype=wp.int32), cursor: wp.array(dtype=wp.int32),
                         inner: wp.array(dtype=wp.int32)):
    """Per compact patch below ``num_patches[0]``: an inner patch takes the next slot of its
    level in ``inner``."""
    p = wp.tid()
    if p < num_patches[0] and first_child[p] >= 0:
        inner[wp.atomic_add(cursor, level[p], 1)] = p


@wp.func
def level_patch(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                counts: wp.array(dtype=wp.int32), l: wp.int32, i: wp.int32) -> wp.int32:
    """The i-th inner patch of level l, or -1 past the level's count."""
    if i >= counts[l]:
        return -1
    return inner[starts[l] + i]


@wp.func
def children_mean(values: wp.array(dtype=wp.vec3), child: wp.int32, half: wp.int32,
                  b: wp.int32) -> wp.vec3:
    """The mean of bin b over the 4 children starting at compact index ``child``."""
    total = (values[child * half + b] + values[(child + 1) * half + b]
             + values[(child + 2) * half + b] + values[(child + 3) * half + b])
    return total * 0.25


@wp.kernel
def push_ar_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                   counts: wp.array(dtype=wp.int32), l: wp.int32,
                   first_child: wp.array(dtype=wp.int32), half: wp.int32,
                   incident: wp.array(dtype=wp.vec3)):
    """Per (inner patch of level l, bin): ``Lin[child] += Lin[parent]`` for its 4 children
    (the parent's Lin is final: levels are pushed from the roots down)."""
    tid = wp.tid()
    p = level_patch(inner, starts, counts, l, tid / half)
    if p < 0:
        return
    b = tid % half
    value = incident[p * half + b]
    child = first_child[p]
    for q in range(4):
        at = (child + q) * half + b
        incident[at] = incident[at] + value


@wp.kernel
def push_iv_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                   counts: wp.array(dtype=wp.int32), l: wp.int32,
                   first_child: wp.array(dtype=wp.int32), half: wp.int32,
                   incident: wp.array(dtype=wp.vec3), dmin: wp.array(dtype=wp.float32)):
    """Per (inner patch of level l, bin): each of its 4 children takes the parent's Lin and
    dmin where the parent's link is strictly shorter."""
    tid = wp.tid()
    p = level_patch(inner, starts, counts, l, tid / half)
    if p < 0:
        return
    b = tid % half
    up = p * half + b
    child = first_child[p]
    for q in range(4):
        at = (child + q) * half + b
        if dmin[up] < dmin[at]:
            incident[at] = incident[up]
            dmin[at] = dmin[up]


@wp.kernel
def pull_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                counts: wp.array(dtype=wp.int32), l: wp.int32,
                first_child: wp.array(dtype=wp.int32), half: wp.int32,
                values: wp.array(dtype=wp.vec3)):
    """Per (inner patch of level l, bin): the mean of its 4 children."""
    tid = wp.tid()
    p = level_patch(inner, starts, counts, l, tid / half)
    if p < 0:
        return
    values[tid % half + p * half] = children_mean(values, first_child[p], half, tid % half)


@wp.kernel
def pull_ar_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                   counts: wp.array(dtype=wp.int32), l: wp.int32,
                   first_child: wp.array(dtype=wp.int32), half: wp.int32,
                   exitant: wp.array(dtype=wp.vec3), incident: wp.array(dtype=wp.vec3),
                   previous: wp.array(dtype=wp.vec3)):
    """AR, per (inner patch of level l, bin): Lout and Lin the means of its 4 children's, and
    Lin_prev = Lin (the inner patches' share of the copy after pull)."""
    tid = wp.tid()
    p = level_patch(inner, starts, counts, l, tid / half)
    if p < 0:
        return
    b = tid % half
    child = first_child[p]
    exitant[p * half + b] = children_mean(exitant, child, half, b)
    mean = children_mean(incident, child, half, b)
    incident[p * half + b] = mean
    previous[p * half + b] = mean
