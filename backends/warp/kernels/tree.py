"""Compact-tree kernels: mark used patches, compute topology, push down (ALGORITHM.md section 4).

The closure of the marks over ancestors and siblings is computed without iterating: a root
belongs to it iff its subtree holds a linked patch, any other node iff the subtree of one of its
siblings or of itself does. So one kernel per final link flags the linked patches and their
ancestors ("occupied" subtrees), and one kernel per TREE node reads the flags of its parent's
four children.
"""

from __future__ import annotations

import warp as wp

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.patch import SceneData, child_index, decode, parent_index


@wp.func
def occupy(scene: SceneData, occupied: wp.array(dtype=wp.int32), x: wp.int32):
    """Flags x and its ancestors; stops at a flagged node, whose writer flags the rest."""
    node = x
    while node >= 0:
        if occupied[node] != 0:
            node = -1
        else:
            occupied[node] = 1
            p = decode(scene, node)
            if p.t == 0:
                node = -1
            else:
                node = parent_index(scene, p)


@wp.kernel
def occupy_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                  receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  occupied: wp.array(dtype=wp.int32)):
    """Per final link: flags the subtrees holding its sender and its receiver."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    occupy(scene, occupied, sender[tid])
    occupy(scene, occupied, receiver[tid])


@wp.kernel
def close_marks_kernel(scene: SceneData, occupied: wp.array(dtype=wp.int32),
                       marks: wp.array(dtype=wp.int32)):
    """Per TREE node: marked iff it is a face's root or its own or a sibling's subtree holds a
    linked patch."""
    x = wp.tid()
    p = decode(scene, x)
    if p.t == 0:
        marks[x] = 1
    else:
        first = x - (p.t - 1) % 4
        marks[x] = wp.max(wp.max(occupied[first], occupied[first + 1]),
                          wp.max(occupied[first + 2], occupied[first + 3]))


@wp.kernel
def patch_count_kernel(marks: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                       num_patches: wp.array(dtype=wp.int32)):
    """One thread: NP from the exclusive scan of the marks."""
    num_patches[0] = patch_count(marks, compact)


@wp.func
def patch_count(marks: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32)) -> wp.int32:
    """NP: the exclusive scan of the marks at the last node, plus its mark."""
    last = marks.shape[0] - 1
    return compact[last] + marks[last]


@wp.kernel
def planned_patch_count_kernel(marks: wp.array(dtype=wp.int32),
                               compact: wp.array(dtype=wp.int32), capacity: wp.int32,
                               num_patches: wp.array(dtype=wp.int32),
                               overflow: wp.array(dtype=wp.int32)):
    """One thread: NP from the exclusive scan of the marks; the overflow flag raised where NP
    exceeds a plan's patch capacity."""
    count = patch_count(marks, compact)
    num_patches[0] = count
    if count > capacity:
        overflow[0] = 1


@wp.kernel
def topology_kernel(scene: SceneData, marks: wp.array(dtype=wp.int32),
                    scanned: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                    key: wp.array(dtype=wp.int32), level: wp.array(dtype=wp.int32),
                    parent: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32)):
    """Per TREE node: its compact index (-1 if unmarked) and, if marked, its key, level, parent
    and first child in the compact tree."""
    x = wp.tid()
    if marks[x] == 0:
        compact[x] = -1
        return
    c = scanned[x]
    compact[x] = c
    p = decode(scene, x)
    key[c] = x
    level[c] = p.level
    parent[c] = -1
    if p.t > 0:
        parent[c] = scanned[parent_index(scene, p)]
    first_child[c] = -1
    if p.level < scene.faces[p.face].levels:
        child = child_index(scene, p, 0)
        if marks[child] != 0:
            first_child[c] = scanned[child]


@wp.kernel
def push_down_count_kernel(receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                           compact: wp.array(dtype=wp.int32),
                           first_child: wp.array(dtype=wp.int32),
                           pushed: wp.array(dtype=wp.int32)):
    """Per final link: 4 if its receiver has children in the compact tree, else 1 (0 past
    ``count[0]``)."""
    tid = wp.tid()
    pushed[tid] = 0
    if tid < count[0]:
        pushed[tid] = 1
        if first_child[compact[receiver[tid]]] >= 0:
            pushed[tid] = 4


@wp.kernel
def push_down_kernel(sender: wp.array(dtype=wp.int32), receiver: wp.array(dtype=wp.int32),
                     count: wp.array(dtype=wp.int32), compact: wp.array(dtype=wp.int32),
                     first_child: wp.array(dtype=wp.int32), key: wp.array(dtype=wp.int32),
                     offsets: wp.array(dtype=wp.int32), out_sender: wp.array(dtype=wp.int32),
                     out_receiver: wp.array(dtype=wp.int32)):
    """Per final link: itself, or 4 links from its sender to its receiver's children, at its
    offset; writes that would not fit the output are skipped (the caller checks the total)."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    first = first_child[compact[receiver[tid]]]
    at = offsets[tid]
    if first < 0:
        if at < out_sender.shape[0]:
            out_sender[at] = sender[tid]
            out_receiver[at] = receiver[tid]
        return
    for q in range(4):
        if at + q < out_sender.shape[0]:
            out_sender[at + q] = sender[tid]
            out_receiver[at + q] = key[first + q]


@wp.kernel
def scan_total_kernel(values: wp.array(dtype=wp.int32), offsets: wp.array(dtype=wp.int32),
                      length: wp.int32, capacity: wp.int32, total: wp.array(dtype=wp.int32),
                      overflow: wp.array(dtype=wp.int32)):
    """One thread: the total of an exclusive scan over ``length`` entries, and the overflow flag
    if it exceeds ``capacity``."""
    value = int(0)
    if length > 0:
        value = offsets[length - 1] + values[length - 1]
    total[0] = value
    if value > capacity:
        overflow[0] = 1


@wp.kernel
def check_capacity_kernel(count: wp.array(dtype=wp.int32), capacity: wp.int32,
                          overflow: wp.array(dtype=wp.int32)):
    """One thread: raises the overflow flag if ``count[0]`` exceeds ``capacity``."""
    if count[0] > capacity:
        overflow[0] = 1
