"""The compact tree on OpenCL (ALGORITHM.md section 4): used patches, topology and push-down,
host side of ``kernels/tree.cl``; NP and the host copy of a tree. Arrays live on the device."""

from __future__ import annotations

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan, scan_total
from backends.opencl.scene import DeviceScene, Links, Tree, check_int32, empty_links
from framework.toolkit import CompactTree


def mark_used_patches(runtime: Runtime, scene: DeviceScene, links: Links,
                      marks: DeviceArray | None = None,
                      occupied: DeviceArray | None = None) -> DeviceArray:
    """TREE marks, char (T): the subtrees that hold a linked patch flagged into cleared int
    flags (``occupied``, int (T), where given), then each node marked from its parent's four
    children, every face's root marked (``kernels/tree.cl`` ``occupy_linked``,
    ``close_marks``); into ``marks`` (char (T)) where given. Three commands, whatever T."""
    size = scene.tree_size
    if marks is None:
        marks = runtime.empty(size, np.int8)
    if occupied is None:
        occupied = runtime.empty(size, np.int32)
    runtime.fill(occupied, 0)
    runtime.launch("links", "occupy_linked", links.count, links.data, links.count,
                   links.count_at, scene.tree_offset, scene.num_faces, occupied)
    runtime.launch("links", "close_marks", size, occupied, size, scene.tree_offset,
                   scene.num_faces, marks)
    return marks


def compute_topology(runtime: Runtime, scene: DeviceScene, marks: DeviceArray) -> Tree:
    """Compact indices by an exclusive scan of the marks, then per patch key, level, parent,
    first child."""
    size = scene.tree_size
    offsets = exclusive_scan(runtime, "flag", marks, size)
    num_patches = scan_total(runtime, offsets)
    compact = runtime.empty(size, np.int32)
    key, level, parent, first_child = (runtime.empty(num_patches, np.int32) for _ in range(4))
    runtime.launch("links", "topology", size, marks, offsets, size, scene.tree_offset,
                   scene.face_levels, scene.num_faces, compact, key, level, parent, first_child)
    return Tree(compact, key, level, parent, first_child, num_patches)


def push_down(runtime: Runtime, scene: DeviceScene, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them.

    Raises:
        IndexRangeError: the pushed-down links would exceed int32 indices.
    """
    counts = runtime.empty(links.count, np.int32)
    runtime.launch("links", "push_count", links.count, links.data, links.count, None,
                   tree.compact, tree.first_child, counts)
    offsets = exclusive_scan(runtime, "count", counts, links.count)
    total = scan_total(runtime, offsets)
    check_int32("the number of pushed-down links", total)
    out = empty_links(runtime, total)
    runtime.launch("links", "push_write", links.count, links.data, links.count, None,
                   tree.compact, tree.first_child, tree.key, offsets, out)
    return Links(out, total)


def num_patches(runtime: Runtime, tree: Tree) -> int:
    """NP, known on the host since ``compute_topology``."""
    return tree.num_patches


def tree_to_host(runtime: Runtime, tree: Tree) -> CompactTree:
    """Key, level, parent, first child per compact patch, int64 (NP) on the host."""
    def host(array):
        return runtime.to_host(array, tree.num_patches).astype(np.int64)
    return CompactTree(host(tree.key), host(tree.level), host(tree.parent),
                       host(tree.first_child))
