"""Link refinement on Warp: oracle -> scan -> refine, one round per call (ALGORITHM.md section
4); the length and host copy of a link list.

Arrays are allocated on the scene's device; the scan's totals are read to the host once per
round (the framework's ScanResult carries them), and the next queue is allocated to exactly the
number of children.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from backends.warp.kernels import refine as kf
from backends.warp.scene import (
    INT32_LIMIT,
    WarpDecisions,
    WarpLinks,
    WarpRecoded,
    WarpScene,
    empty_links,
)
from framework.toolkit import LinkSet, ScanResult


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


def refine(scene: WarpScene, queue: WarpLinks, decisions: WarpDecisions, scan: ScanResult,
           links: WarpLinks | None) -> tuple[WarpLinks, WarpLinks]:
    """Children of split links into a new queue of exactly ``num_children`` links; FINAL links
    appended to ``links``. Returns (next queue, links)."""
    device = scene.device
    offsets, totals = scan.offsets
    links = _reserve(links, scan.num_final, device)
    nxt = empty_links(scan.num_children, device)
    wp.launch(kf.refine_kernel, dim=decisions.length, device=device,
              inputs=[scene.data, queue.sender, queue.receiver, queue.count, decisions.decision,
                      offsets, links.count, nxt.sender, nxt.receiver, links.sender,
                      links.receiver])
    wp.launch(kf.advance_kernel, dim=1, device=device,
              inputs=[queue.count, totals, wp.zeros(1, dtype=wp.int32, device=device),
                      nxt.count, links.count, wp.zeros(1, dtype=wp.int32, device=device), 0])
    nxt.size = scan.num_children
    links.size += scan.num_final
    return nxt, links


def num_links(links: WarpLinks | WarpRecoded) -> int:
    """Length of a link list or recoded link list (reads its device count once)."""
    return links.length()


def links_to_host(links: WarpLinks) -> LinkSet:
    """Final links as global TREE indices, int64 on the host."""
    n = links.length()
    return LinkSet(links.sender.numpy()[:n].astype(np.int64),
                   links.receiver.numpy()[:n].astype(np.int64))
