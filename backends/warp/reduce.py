"""Implicit Visibility reduction on Warp (ALGORITHM.md section 4): write minimum, mark longer
links, compact; one link is kept per receiver bin, the nearest sender (ties: the smallest sender
compact index)."""

from __future__ import annotations

import warp as wp

from backends.warp.kernels import reduce as kv
from backends.warp.scene import INT32_LIMIT, WarpRecoded, WarpScene, WarpTree, read_int
from backends.warp.tree import scan_total


def write_minimum(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded) -> wp.array:
    """Per receiver bin (NP * n/2,) uint64: minimum (dist bits << 32 | sender) key."""
    device, half = scene.device, scene.data.half
    num_bins = tree.length() * half
    minimum = wp.empty(num_bins, dtype=wp.uint64, device=device)
    wp.launch(kv.clear_minimum_kernel, dim=num_bins, device=device,
              inputs=[minimum, tree.count, half])
    wp.launch(kv.write_minimum_kernel, dim=recoded.launch_dim(), device=device,
              inputs=[recoded.dst, recoded.dist, recoded.sender, recoded.count, minimum])
    return minimum


def mark_longer_links(recoded: WarpRecoded, minimum: wp.array) -> wp.array:
    """Per recoded link (N,) int32: 1 for the link kept for its receiver bin."""
    n = recoded.launch_dim()
    keep = wp.empty(n, dtype=wp.int32, device=recoded.src.device)
    wp.launch(kv.mark_longer_kernel, dim=n, device=recoded.src.device,
              inputs=[recoded.dst, recoded.dist, recoded.sender, recoded.count, minimum, keep])
    return keep


def compact_links(recoded: WarpRecoded, keep: wp.array) -> WarpRecoded:
    """The kept links; reads their count to allocate the output exactly."""
    device, n = recoded.src.device, recoded.launch_dim()
    offsets, total, _ = scan_total(keep, n, INT32_LIMIT)
    size = read_int(total)
    ints = [wp.empty(size, dtype=wp.int32, device=device) for _ in range(4)]
    floats = [wp.empty(size, dtype=wp.float32, device=device) for _ in range(2)]
    out = WarpRecoded(ints[0], ints[1], ints[2], floats[0], floats[1], ints[3], total, size)
    wp.launch(kv.compact_links_kernel, dim=n, device=device,
              inputs=[keep, offsets, recoded.count, recoded.src, recoded.dst, recoded.kind,
                      recoded.weight, recoded.dist, recoded.sender, out.src, out.dst, out.kind,
                      out.weight, out.dist, out.sender])
    return out
