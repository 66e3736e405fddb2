"""The Implicit Visibility reduction on OpenCL (ALGORITHM.md section 4): write minimum, mark
longer links, compact, host side of ``kernels/reduce.cl``. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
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
                       recoded.sender, n, recoded.count_at, key)
        return Minimum(key, None, None)
    dist_bits = runtime.full(num_bins, np.uint32, UINT32_MAX)
    sender = runtime.full(num_bins, np.int32, INT32_MAX)
    runtime.launch("links", "write_minimum_dist", n, recoded.dst, recoded.dist, n,
                   recoded.count_at, dist_bits)
    runtime.launch("links", "write_minimum_sender", n, recoded.dst, recoded.dist,
                   recoded.sender, n, recoded.count_at, dist_bits, sender)
    return Minimum(None, dist_bits, sender)


def mark_longer_links(runtime: Runtime, recoded: Recoded, minimum: Minimum) -> DeviceArray:
    """char (count): 1 for the one link kept per receiver bin."""
    n = recoded.count
    keep = runtime.empty(n, np.int8)
    if minimum.key is not None:
        runtime.launch("links", "mark_longer_key", n, recoded.dst, recoded.dist,
                       recoded.sender, n, recoded.count_at, minimum.key, keep)
    else:
        runtime.launch("links", "mark_longer_pair", n, recoded.dst, recoded.dist,
                       recoded.sender, n, recoded.count_at, minimum.dist_bits,
                       minimum.sender, keep)
    return keep


def compact_links(runtime: Runtime, recoded: Recoded, keep: DeviceArray) -> Recoded:
    """The kept recoded links, in their order (scan of ``keep``, then a scatter)."""
    offsets = exclusive_scan(runtime, "flag", keep, recoded.count)
    kept = scan_total(runtime, offsets)
    return compact_into(runtime, recoded, keep, offsets, kept)


def compact_into(runtime: Runtime, recoded: Recoded, keep: DeviceArray, offsets: DeviceArray,
                 capacity: int, guarded_at: DeviceArray | None = None,
                 kept_at: DeviceArray | None = None) -> Recoded:
    """Scatters the kept links to new arrays of ``capacity`` slots.

    Args:
        offsets: int32 (count + 1), the exclusive scan of ``keep``.
        capacity: the kept links (staged), or the planned slots (fast path).
        guarded_at, kept_at: fast path, int32 (1) each on the device: the input length, 0 where
            the kept links overflowed ``capacity``; and the kept length.
    """
    src, dst, sender = (runtime.empty(capacity, np.int32) for _ in range(3))
    kind = runtime.empty(capacity, np.int8)
    weight, dist = runtime.empty(capacity, np.float32), runtime.empty(capacity, np.float32)
    runtime.launch("links", "compact_links", recoded.count, keep, offsets, recoded.count,
                   guarded_at, recoded.src, recoded.dst, recoded.kind, recoded.sender,
                   recoded.weight, recoded.dist, src, dst, kind, sender, weight, dist)
    return Recoded(src, dst, kind, sender, weight, dist, capacity, kept_at)
