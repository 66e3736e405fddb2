"""Link refinement on OpenCL (ALGORITHM.md section 4): oracle, scan and refine, host side of
``kernels/refine.cl``; the length and host copy of a link list. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan, scan_total
from backends.opencl.scene import INT32_LIMIT, DeviceScene, Links, check_int32, empty_links
from framework.toolkit import EPS_RELATIVE_TO_DIAGONAL, LinkSet, ScanResult

#: Initial capacity (links) of the growing list of final links.
MIN_LINK_CAPACITY = 1 << 12


@dataclass(frozen=True)
class Decisions:
    """Oracle output: ``decision`` char (count), CULL / FINAL / SPLIT_* codes."""

    decision: DeviceArray
    count: int


def oracle(runtime: Runtime, scene: DeviceScene, queue: Links) -> Decisions:
    """Decision per queued link (ALGORITHM.md 4, Oracle); each link's plane tolerance comes
    from the bounding boxes in its two faces' records."""
    decision = runtime.empty(queue.count, np.int8)
    bins = scene.geometry.bins
    runtime.launch("links", "oracle", queue.count, queue.data, queue.count, queue.count_at,
                   *scene.args,
                   EPS_RELATIVE_TO_DIAGONAL, float(bins.omega_bin), scene.method_iv,
                   decision)
    return Decisions(decision, queue.count)


def scan(runtime: Runtime, decisions: Decisions) -> ScanResult:
    """Exclusive scan of (children << 32 | final) per link; reads the two totals.

    Raises:
        IndexRangeError: the next queue would exceed int32 indices.
    """
    offsets = exclusive_scan(runtime, "decision", decisions.decision, decisions.count)
    total = scan_total(runtime, offsets)
    num_children, num_final = total >> 32, total & 0xFFFFFFFF
    check_int32("the next queue's length", num_children)
    return ScanResult(offsets=offsets, num_children=num_children, num_final=num_final)


def _grown(runtime: Runtime, links: Links | None, extra: int) -> Links:
    """``links`` with room for ``extra`` more (a copy into a larger buffer when needed; the
    capacity at least doubles, so appending is amortised linear)."""
    count = links.count if links is not None else 0
    needed = count + extra
    check_int32("the number of final links", needed)
    if links is not None and needed <= links.capacity:
        return links
    capacity = max(needed, MIN_LINK_CAPACITY, 2 * (links.capacity if links else 0))
    data = empty_links(runtime, min(capacity, INT32_LIMIT))
    if links is not None:
        runtime.copy(data, links.data, count)
    return Links(data, count)


def refine(runtime: Runtime, scene: DeviceScene, queue: Links, decisions: Decisions,
           scanned: ScanResult, links: Links | None) -> tuple[Links, Links]:
    """Children at their offsets (next queue) and FINAL links appended to ``links``.

    Raises:
        IndexRangeError: the final links would exceed int32 indices.
    """
    output = _grown(runtime, links, scanned.num_final)
    next_queue = empty_links(runtime, scanned.num_children)
    runtime.launch("links", "refine", queue.count, queue.data, queue.count, None,
                   decisions.decision, scanned.offsets, scene.tree_offset, scene.num_faces,
                   next_queue, output.data, output.count, None)
    return (Links(next_queue, scanned.num_children),
            Links(output.data, output.count + scanned.num_final))


def num_links(runtime: Runtime, links) -> int:
    """Length of a link list (``Links``) or of recoded links (``Recoded``); no device read."""
    return int(links.count)


def links_to_host(runtime: Runtime, links: Links) -> LinkSet:
    """Final links as int64 global TREE indices on the host (blocking read)."""
    pairs = runtime.to_host(links.data, links.count).astype(np.int64)
    return LinkSet(pairs[:, 0].copy(), pairs[:, 1].copy())
