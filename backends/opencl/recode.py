"""Bin encoding and the Implicit Visibility reduction on OpenCL (ALGORITHM.md section 4):
host side of kernels/recode.cl. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.linkgen import Bins, DeviceScene, Links, Recoded, Tree, check_int32
from backends.opencl.runtime import DeviceArray, Runtime
from backends.opencl.scan import exclusive_scan, scan_total

UINT64_MAX = np.iinfo(np.uint64).max
UINT32_MAX = np.iinfo(np.uint32).max
INT32_MAX = np.iinfo(np.int32).max


@dataclass(frozen=True)
class Minimum:
    """Write-minimum output per receiver bin (NP * n/2 bins).

    One-pass form (64-bit atomics): ``key`` uint64, (dist bits << 32 | sender), UINT64_MAX where
    unlinked; ``dist_bits`` and ``sender`` are None. Two-pass form: ``dist_bits`` uint32 (float
    bits of the smallest dist) and ``sender`` int32 (smallest sender compact index at that dist);
    ``key`` is None.
    """

    key: DeviceArray | None
    dist_bits: DeviceArray | None
    sender: DeviceArray | None


def bin_search(runtime: Runtime, scene: DeviceScene, links: Links) -> Bins:
    """fb_s, fb_r and kind per final link."""
    fb_s = runtime.empty(links.count, np.int32)
    fb_r = runtime.empty(links.count, np.int32)
    kind = runtime.empty(links.count, np.int8)
    runtime.launch("links", "bin_search", links.count, links.data, links.count, *scene.args,
                   scene.geometry.bins.k, scene.method_iv, scene.coordinate_scale, fb_s, fb_r,
                   kind)
    return Bins(fb_s, fb_r, kind, links.count)


def recode_links(runtime: Runtime, scene: DeviceScene, tree: Tree, links: Links,
                 bins: Bins) -> Recoded:
    """src, dst, weight (clipped-polygon form factor) and dist per final link.

    Raises:
        IndexRangeError: NP * n/2 bins exceed int32 indices.
    """
    front_bins = scene.geometry.config.front_bins
    check_int32("the number of bins NP * n/2", tree.num_patches * front_bins)
    n = links.count
    src, dst, sender = (runtime.empty(n, np.int32) for _ in range(3))
    weight, dist = runtime.empty(n, np.float32), runtime.empty(n, np.float32)
    runtime.launch("links", "recode_links", n, links.data, n, *scene.args, tree.compact,
                   front_bins, scene.cosine_weight, scene.method_iv, bins.fb_s, bins.fb_r,
                   src, dst, sender, weight, dist)
    return Recoded(src, dst, bins.kind, sender, weight, dist, n)


def write_minimum(runtime: Runtime, num_bins: int, recoded: Recoded) -> Minimum:
    """Per receiver bin the smallest dist, ties to the smallest sender compact index: one pass
    of 64-bit atom_min where the runtime uses int64 atomics, else two passes of 32-bit
    atomic_min (dist bits, then sender among the links at that dist)."""
    n = recoded.count
    if runtime.int64_atomics:
        key = runtime.full(num_bins, np.uint64, UINT64_MAX)
        runtime.launch("links", "write_minimum_key", n, recoded.dst, recoded.dist,
                       recoded.sender, n, key)
        return Minimum(key, None, None)
    dist_bits = runtime.full(num_bins, np.uint32, UINT32_MAX)
    sender = runtime.full(num_bins, np.int32, INT32_MAX)
    runtime.launch("links", "write_minimum_dist", n, recoded.dst, recoded.dist, n, dist_bits)
    runtime.launch("links", "write_minimum_sender", n, recoded.dst, recoded.dist,
                   recoded.sender, n, dist_bits, sender)
    return Minimum(None, dist_bits, sender)


def mark_longer_links(runtime: Runtime, recoded: Recoded, minimum: Minimum) -> DeviceArray:
    """char (count): 1 for the one link kept per receiver bin."""
    n = recoded.count
    keep = runtime.empty(n, np.int8)
    if minimum.key is not None:
        runtime.launch("links", "mark_longer_key", n, recoded.dst, recoded.dist,
                       recoded.sender, n, minimum.key, keep)
    else:
        runtime.launch("links", "mark_longer_pair", n, recoded.dst, recoded.dist,
                       recoded.sender, n, minimum.dist_bits, minimum.sender, keep)
    return keep


def compact_links(runtime: Runtime, recoded: Recoded, keep: DeviceArray) -> Recoded:
    """The kept recoded links, in their order (scan of ``keep``, then a scatter)."""
    n = recoded.count
    offsets = exclusive_scan(runtime, "flag", keep, n)
    kept = scan_total(runtime, offsets)
    src, dst, sender = (runtime.empty(kept, np.int32) for _ in range(3))
    kind = runtime.empty(kept, np.int8)
    weight, dist = runtime.empty(kept, np.float32), runtime.empty(kept, np.float32)
    runtime.launch("links", "compact_links", n, keep, offsets, n, recoded.src, recoded.dst,
                   recoded.kind, recoded.sender, recoded.weight, recoded.dist,
                   src, dst, kind, sender, weight, dist)
    return Recoded(src, dst, kind, sender, weight, dist, kept)
