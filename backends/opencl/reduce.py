"""The Implicit Visibility reduction on OpenCL (ALGORITHM.md section 4): write minimum, mark
longer links, compact, host side of ``kernels/reduce.cl``. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan, scan_total
from backends.opencl.scene import DeviceScene, Recoded, Tree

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


def write_minimum(runtime: Runtime, scene: DeviceScene, tree: Tree, recoded: Recoded) -> Minimum:
    """Per receiver bin (NP * n/2) the smallest dist, ties to the smallest sender compact index:
    one pass of 64-bit atom_min where the runtime uses int64 atomics, else two passes of 32-bit
    atomic_min (dist bits, then sender among the links at that dist)."""
    num_bins = tree.num_patches * scene.geometry.config.front_bins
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
