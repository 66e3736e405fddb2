"""The compact tree on Warp: mark used patches, compute topology, push down (ALGORITHM.md
section 4); NP and the host copy of a compact tree.

The tree's arrays keep TREE size with NP on the device, so topology needs no host read; push-down
reads its new link count once, to allocate the output exactly.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from backends.warp.kernels import tree as kt
from backends.warp.scene import INT32_LIMIT, WarpLinks, WarpScene, WarpTree, read_int
from framework.toolkit import CompactTree


def mark_used_patches(scene: WarpScene, links: WarpLinks) -> wp.array:
    """TREE marks, (T,) int32 0/1 on the device."""
    occupied = wp.zeros(scene.tree_size, dtype=wp.int32, device=scene.device)
    wp.launch(kt.occupy_kernel, dim=links.launch_dim(), device=scene.device,
              inputs=[scene.data, links.sender, links.receiver, links.count, occupied])
    marks = wp.empty(scene.tree_size, dtype=wp.int32, device=scene.device)
    wp.launch(kt.close_marks_kernel, dim=scene.tree_size, device=scene.device,
              inputs=[scene.data, occupied, marks])
    return marks


def compute_topology(scene: WarpScene, marks: wp.array) -> WarpTree:
    """Compact tree from the marks; arrays sized T, NP kept on the device (no host read)."""
    device, size = scene.device, scene.tree_size
    scanned = wp.empty(size, dtype=wp.int32, device=device)
    wp.utils.array_scan(marks, scanned, inclusive=False)
    tree = WarpTree(*(wp.empty(size, dtype=wp.int32, device=device) for _ in range(5)),
                    count=wp.zeros(1, dtype=wp.int32, device=device))
    wp.launch(kt.patch_count_kernel, dim=1, device=device, inputs=[marks, scanned, tree.count])
    wp.launch(kt.topology_kernel, dim=size, device=device,
              inputs=[scene.data, marks, scanned, tree.compact, tree.key, tree.level, tree.parent,
                      tree.first_child])
    return tree


def scan_total(values: wp.array, length: int, capacity: int) -> tuple[wp.array, wp.array,
                                                                      wp.array]:
    """Exclusive scan of ``values`` (int32); returns (offsets, total (1,), overflow (1,)).
    Push-down and the IV compaction allocate their outputs to the total."""
    device = values.device
    offsets = wp.empty(length, dtype=wp.int32, device=device)
    wp.utils.array_scan(values, offsets, inclusive=False)
    total = wp.zeros(1, dtype=wp.int32, device=device)
    overflow = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(kt.scan_total_kernel, dim=1, device=device,
              inputs=[values, offsets, length, capacity, total, overflow])
    return offsets, total, overflow


def push_down(scene: WarpScene, tree: WarpTree, links: WarpLinks) -> WarpLinks:
    """One push-down round; reads the new link count to allocate the output exactly."""
    device, n = scene.device, links.launch_dim()
    pushed = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(kt.push_down_count_kernel, dim=n, device=device,
              inputs=[links.receiver, links.count, tree.compact, tree.first_child, pushed])
    offsets, total, _ = scan_total(pushed, n, INT32_LIMIT)
    size = read_int(total)
    out = WarpLinks(wp.empty(size, dtype=wp.int32, device=device),
                    wp.empty(size, dtype=wp.int32, device=device), total, size)
    wp.launch(kt.push_down_kernel, dim=n, device=device,
              inputs=[links.sender, links.receiver, links.count, tree.compact, tree.first_child,
                      tree.key, offsets, out.sender, out.receiver])
    return out


def num_patches(tree: WarpTree) -> int:
    """NP of a compact tree (reads its device count once)."""
    return tree.length()


def tree_to_host(tree: WarpTree) -> CompactTree:
    """Key, level, parent and first child of the NP compact patches, int64 on the host."""
    n = tree.length()
    return CompactTree(*(getattr(tree, name).numpy()[:n].astype(np.int64)
                         for name in ("key", "level", "parent", "first_child")))
