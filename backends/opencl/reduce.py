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


@dataclass(frozen=True)
class Nearest:
    """What the minimum per receiver bin orders links by, on the device: ``dst`` int32 (count),
    the receiver bin; ``dist`` float32 (count); ``sender`` int32 (count), the sender's compact
    index (ties); ``count`` the launch size and ``count_at`` as for ``Links``."""

    dst: DeviceArray
    dist: DeviceArray
    sender: DeviceArray
    count: int
    count_at: DeviceArray | None = None


def nearest_of(recoded: Recoded) -> Nearest:
    """The keys of recoded links."""
    return Nearest(recoded.dst, recoded.dist, recoded.sender, recoded.count, recoded.count_at)


def empty_minimum(runtime: Runtime, num_bins: int) -> Minimum:
    """An unfilled minimum of ``num_bins`` receiver bins in the runtime's form (one pass with
    int64 atomics, else two)."""
    if runtime.int64_atomics:
        return Minimum(runtime.empty(num_bins, np.uint64), None, None)
    return Minimum(None, runtime.empty(num_bins, np.uint32), runtime.empty(num_bins, np.int32))


def write_minimum_into(runtime: Runtime, minimum: Minimum, nearest: Nearest) -> None:
    """Clears ``minimum`` (every bin unlinked), then writes per receiver bin the smallest dist
    of ``nearest``, ties to the smallest sender: one pass of 64-bit atom_min of the key (dist
    bits << 32 | sender), or two passes of 32-bit atomic_min (dist bits, then sender among the
    links at that dist)."""
    clear_minimum(runtime, minimum)
    if minimum.key is not None:
        runtime.launch("links", "write_minimum_key", nearest.count, nearest.dst, nearest.dist,
                       nearest.sender, nearest.count, nearest.count_at, minimum.key)
        return
    write_minimum_passes(runtime, minimum, nearest)


def clear_minimum(runtime: Runtime, minimum: Minimum) -> None:
    """Every receiver bin of ``minimum`` unlinked (the largest key, or dist bits and sender)."""
    if minimum.key is not None:
        runtime.fill(minimum.key, UINT64_MAX)
        return
    runtime.fill(minimum.dist_bits, UINT32_MAX)
    runtime.fill(minimum.sender, INT32_MAX)


def write_minimum_passes(runtime: Runtime, minimum: Minimum, nearest: Nearest) -> None:
    """Without 64-bit atomics, into a cleared ``minimum``: the smallest dist bits per receiver
    bin, then the smallest sender among the links at that dist (two launches)."""
    n, count_at = nearest.count, nearest.count_at
    runtime.launch("links", "write_minimum_dist", n, nearest.dst, nearest.dist, n, count_at,
                   minimum.dist_bits)
    runtime.launch("links", "write_minimum_sender", n, nearest.dst, nearest.dist,
                   nearest.sender, n, count_at, minimum.dist_bits, minimum.sender)


def write_minimum(runtime: Runtime, scene: DeviceScene, tree: Tree, recoded: Recoded) -> Minimum:
    """Per receiver bin (NP * n/2) the smallest dist, ties to the smallest sender compact index
    (``write_minimum_into``)."""
    minimum = empty_minimum(runtime, tree.num_patches * scene.geometry.config.front_bins)
    write_minimum_into(runtime, minimum, nearest_of(recoded))
    return minimum


def mark_longer_into(runtime: Runtime, nearest: Nearest, minimum: Minimum,
                     keep: DeviceArray) -> None:
    """``keep`` char (count): 1 for the one link that holds its receiver bin's minimum."""
    n, count_at = nearest.count, nearest.count_at
    if minimum.key is not None:
        runtime.launch("links", "mark_longer_key", n, nearest.dst, nearest.dist,
                       nearest.sender, n, count_at, minimum.key, keep)
    else:
        runtime.launch("links", "mark_longer_pair", n, nearest.dst, nearest.dist,
                       nearest.sender, n, count_at, minimum.dist_bits, minimum.sender, keep)


def mark_longer_links(runtime: Runtime, recoded: Recoded, minimum: Minimum) -> DeviceArray:
    """char (count): 1 for the one link kept per receiver bin."""
    keep = runtime.empty(recoded.count, np.int8)
    mark_longer_into(runtime, nearest_of(recoded), minimum, keep)
    return keep


def compact_links(runtime: Runtime, recoded: Recoded, keep: DeviceArray) -> Recoded:
    """The kept recoded links, in their order (scan of ``keep``, then a scatter into new
    arrays of the kept length)."""
    offsets = exclusive_scan(runtime, "flag", keep, recoded.count)
    kept = scan_total(runtime, offsets)
    src, dst, sender = (runtime.empty(kept, np.int32) for _ in range(3))
    kind = runtime.empty(kept, np.int8)
    weight, dist = runtime.empty(kept, np.float32), runtime.empty(kept, np.float32)
    runtime.launch("links", "compact_links", recoded.count, keep, offsets, recoded.count,
                   None, recoded.src, recoded.dst, recoded.kind, recoded.sender,
                   recoded.weight, recoded.dist, src, dst, kind, sender, weight, dist)
    return Recoded(src, dst, kind, sender, weight, dist, kept)
