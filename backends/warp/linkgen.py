"""Link creation stages on Warp: each function launches the kernels of one stage.

Arrays are allocated on the scene's device; a size is read to the host only where an output
must be allocated to it (one int per stage), and the scan's totals once per round (the
framework's ScanResult carries them).
"""

from __future__ import annotations

import warp as wp

from backends.warp import kernels_recode as kr
from backends.warp import kernels_refine as kf
from backends.warp import kernels_tree as kt
from backends.warp.arrays import (
    INT32_LIMIT,
    WarpBins,
    WarpDecisions,
    WarpLinks,
    WarpRecoded,
    WarpScene,
    WarpTree,
    device_int,
    read_int,
)
from framework.core.stages import ScanResult


def empty_links(capacity: int, device: str) -> WarpLinks:
    """A link list of ``capacity`` slots and length 0."""
    return WarpLinks(wp.empty(capacity, dtype=wp.int32, device=device),
                     wp.empty(capacity, dtype=wp.int32, device=device),
                     device_int(0, device), 0)


def initial_links(scene: WarpScene) -> WarpLinks:
    """All ordered pairs of distinct faces as root patches, sender-major."""
    count = scene.num_faces * (scene.num_faces - 1)
    queue = empty_links(count, scene.device)
    wp.launch(kf.initial_links_kernel, dim=count, device=scene.device,
              inputs=[scene.data.offset, scene.num_faces, queue.sender, queue.receiver])
    queue.count.fill_(count)
    queue.size = count
    return queue


def oracle(scene: WarpScene, queue: WarpLinks) -> WarpDecisions:
    """Per queued link (N = launch_dim): decision (N,) int32 and counts (N,) vec2i."""
    n = queue.launch_dim()
    decision = wp.empty(n, dtype=wp.int32, device=scene.device)
    counts = wp.empty(n, dtype=wp.vec2i, device=scene.device)
    wp.launch(kf.oracle_kernel, dim=n, device=scene.device,
              inputs=[scene.data, queue.sender, queue.receiver, queue.count, decision, counts])
    return WarpDecisions(decision, counts, n)


def scan(decisions: WarpDecisions) -> ScanResult:
    """Exclusive scan of (children, is FINAL); offsets = (offsets (N,) vec2i, totals (1,) vec2i).
    Reads the two totals to the host."""
    device = decisions.counts.device
    offsets = wp.empty(decisions.length, dtype=wp.vec2i, device=device)
    wp.utils.array_scan(decisions.counts, offsets, inclusive=False)
    totals = wp.zeros(1, dtype=wp.vec2i, device=device)
    overflow = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(kf.totals_kernel, dim=1, device=device,
              inputs=[decisions.counts, offsets, decisions.length, wp.zeros(1, dtype=wp.int32,
                      device=device), INT32_LIMIT, INT32_LIMIT, totals, overflow])
    children, final = (int(x) for x in totals.numpy()[0])
    return ScanResult(offsets=(offsets, totals), num_children=children, num_final=final)


def _reserve(links: WarpLinks | None, extra: int, device: str) -> WarpLinks:
    """``links`` with room for ``extra`` more (capacity doubles; the valid part is copied)."""
    if links is None:
        return empty_links(max(extra, 1), device)
    needed = links.length() + extra
    if needed <= links.capacity:
        return links
    grown = empty_links(max(needed, 2 * links.capacity), device)
    if links.size:
        wp.copy(grown.sender, links.sender, count=links.size)
        wp.copy(grown.receiver, links.receiver, count=links.size)
    wp.copy(grown.count, links.count)
    grown.size = links.size
    return grown


def refine(scene: WarpScene, queue: WarpLinks, decisions: WarpDecisions, scanned: ScanResult,
           links: WarpLinks | None) -> tuple[WarpLinks, WarpLinks]:
    """Children of split links into a new queue of exactly ``num_children`` links; FINAL links
    appended to ``links``. Returns (next queue, links)."""
    device = scene.device
    offsets, totals = scanned.offsets
    links = _reserve(links, scanned.num_final, device)
    nxt = empty_links(scanned.num_children, device)
    wp.launch(kf.refine_kernel, dim=decisions.length, device=device,
              inputs=[scene.data, queue.sender, queue.receiver, queue.count, decisions.decision,
                      offsets, links.count, nxt.sender, nxt.receiver, links.sender,
                      links.receiver])
    wp.launch(kf.advance_kernel, dim=1, device=device,
              inputs=[queue.count, totals, wp.zeros(1, dtype=wp.int32, device=device),
                      nxt.count, links.count, wp.zeros(1, dtype=wp.int32, device=device)])
    nxt.size = scanned.num_children
    links.size += scanned.num_final
    return nxt, links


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


def _scan_total(values: wp.array, length: int, capacity: int) -> tuple[wp.array, wp.array,
                                                                       wp.array]:
    """Exclusive scan of ``values`` (int32); returns (offsets, total (1,), overflow (1,))."""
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
    offsets, total, _ = _scan_total(pushed, n, INT32_LIMIT)
    size = read_int(total)
    out = WarpLinks(wp.empty(size, dtype=wp.int32, device=device),
                    wp.empty(size, dtype=wp.int32, device=device), total, size)
    wp.launch(kt.push_down_kernel, dim=n, device=device,
              inputs=[links.sender, links.receiver, links.count, tree.compact, tree.first_child,
                      tree.key, offsets, out.sender, out.receiver])
    return out


def bin_search(scene: WarpScene, links: WarpLinks) -> WarpBins:
    """fb_s, fb_r, kind per final link, (N,) int32 each."""
    n = links.launch_dim()
    bins = WarpBins(*(wp.empty(n, dtype=wp.int32, device=scene.device) for _ in range(3)))
    wp.launch(kr.bin_search_kernel, dim=n, device=scene.device,
              inputs=[scene.data, links.sender, links.receiver, links.count, bins.fb_s,
                      bins.fb_r, bins.kind])
    return bins


def recode_links(scene: WarpScene, tree: WarpTree, links: WarpLinks,
                 bins: WarpBins) -> WarpRecoded:
    """src, dst, weight, dist and sender index per final link; kind from the bin search."""
    device, n = scene.device, links.launch_dim()
    ints = [wp.empty(n, dtype=wp.int32, device=device) for _ in range(3)]
    floats = [wp.empty(n, dtype=wp.float32, device=device) for _ in range(2)]
    recoded = WarpRecoded(src=ints[0], dst=ints[1], kind=bins.kind, weight=floats[0],
                          dist=floats[1], sender=ints[2], count=links.count, size=links.size)
    wp.launch(kr.recode_kernel, dim=n, device=device,
              inputs=[scene.data, links.sender, links.receiver, links.count, tree.compact,
                      bins.fb_s, bins.fb_r, recoded.src, recoded.dst, recoded.weight,
                      recoded.dist, recoded.sender])
    return recoded


def write_minimum(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded) -> wp.array:
    """Per receiver bin (NP * n/2,) uint64: minimum (dist bits << 32 | sender) key."""
    device, half = scene.device, scene.data.half
    num_bins = tree.length() * half
    minimum = wp.empty(num_bins, dtype=wp.uint64, device=device)
    wp.launch(kr.clear_minimum_kernel, dim=num_bins, device=device,
              inputs=[minimum, tree.count, half])
    wp.launch(kr.write_minimum_kernel, dim=recoded.launch_dim(), device=device,
              inputs=[recoded.dst, recoded.dist, recoded.sender, recoded.count, minimum])
    return minimum


def mark_longer_links(recoded: WarpRecoded, minimum: wp.array) -> wp.array:
    """Per recoded link (N,) int32: 1 for the link kept for its receiver bin."""
    n = recoded.launch_dim()
    keep = wp.empty(n, dtype=wp.int32, device=recoded.src.device)
    wp.launch(kr.mark_longer_kernel, dim=n, device=recoded.src.device,
              inputs=[recoded.dst, recoded.dist, recoded.sender, recoded.count, minimum, keep])
    return keep


def compact_links(recoded: WarpRecoded, keep: wp.array) -> WarpRecoded:
    """The kept links; reads their count to allocate the output exactly."""
    device, n = recoded.src.device, recoded.launch_dim()
    offsets, total, _ = _scan_total(keep, n, INT32_LIMIT)
    size = read_int(total)
    ints = [wp.empty(size, dtype=wp.int32, device=device) for _ in range(4)]
    floats = [wp.empty(size, dtype=wp.float32, device=device) for _ in range(2)]
    out = WarpRecoded(ints[0], ints[1], ints[2], floats[0], floats[1], ints[3], total, size)
    wp.launch(kr.compact_links_kernel, dim=n, device=device,
              inputs=[keep, offsets, recoded.count, recoded.src, recoded.dst, recoded.kind,
                      recoded.weight, recoded.dist, recoded.sender, out.src, out.dst, out.kind,
                      out.weight, out.dist, out.sender])
    return out
