"""Bin encoding on OpenCL (ALGORITHM.md section 4): bin search and recode, host side of
``kernels/recode.cl``; the host copy of recoded links. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.scene import DeviceScene, Links, Recoded, Tree, check_int32
from framework.toolkit import RecodedLinks


@dataclass(frozen=True)
class Bins:
    """Bin search output: fb_s, fb_r int32 (count), kind char (count)."""

    fb_s: DeviceArray
    fb_r: DeviceArray
    kind: DeviceArray
    count: int


def empty_bins(runtime: Runtime, count: int) -> Bins:
    """Uninitialised bins for ``count`` links."""
    return Bins(runtime.empty(count, np.int32), runtime.empty(count, np.int32),
                runtime.empty(count, np.int8), count)


def bin_search(runtime: Runtime, scene: DeviceScene, links: Links,
               out: Bins | None = None) -> Bins:
    """fb_s, fb_r and kind per final link (in double where ``runtime.bin_search_double``),
    into ``out`` where given (the fast path's own arrays, at least ``links.count`` each)."""
    bins = empty_bins(runtime, links.count) if out is None else out
    runtime.launch("links", "bin_search", links.count, links.data, links.count, links.count_at,
                   *scene.args,
                   scene.faces64, scene.geometry.bins.k, scene.method_iv, bins.fb_s, bins.fb_r,
                   bins.kind)
    return Bins(bins.fb_s, bins.fb_r, bins.kind, links.count)


def empty_recoded(runtime: Runtime, count: int, kind: DeviceArray | None = None,
                  count_at: DeviceArray | None = None) -> Recoded:
    """Uninitialised recoded links of ``count`` slots; ``kind`` the bin search's where given
    (AR's recode keeps it), else a new char array."""
    src, dst, sender = (runtime.empty(count, np.int32) for _ in range(3))
    kind = runtime.empty(count, np.int8) if kind is None else kind
    weight, dist = runtime.empty(count, np.float32), runtime.empty(count, np.float32)
    return Recoded(src, dst, kind, sender, weight, dist, count, count_at)


def recode_links(runtime: Runtime, scene: DeviceScene, tree: Tree, links: Links,
                 bins: Bins, out: Recoded | None = None) -> Recoded:
    """src, dst, weight (clipped-polygon form factor) and dist per final link from ``bins``,
    into ``out`` where given (at least ``links.count`` slots each; its kind is not written: the
    recoded links' kind is the bin search's).

    Raises:
        IndexRangeError: NP * n/2 bins exceed int32 indices.
    """
    n = links.count
    out = empty_recoded(runtime, n, bins.kind) if out is None else out
    _recode(runtime, scene, tree, links, bins.fb_s, bins.fb_r, bins.kind, out)
    return Recoded(out.src, out.dst, bins.kind, out.sender, out.weight, out.dist, n,
                   links.count_at)


def search_and_recode(runtime: Runtime, scene: DeviceScene, tree: Tree, links: Links,
                      out: Recoded) -> Recoded:
    """AR's fused path: the bin search and recode of every final link in one launch
    (``recode_links`` searching its own bins), kind included, into ``out`` (at least
    ``links.count`` slots each); the bins never go through memory.

    Raises:
        IndexRangeError: NP * n/2 bins exceed int32 indices.
    """
    _recode(runtime, scene, tree, links, None, None, out.kind, out)
    return Recoded(out.src, out.dst, out.kind, out.sender, out.weight, out.dist, links.count,
                   links.count_at)


def _recode(runtime: Runtime, scene: DeviceScene, tree: Tree, links: Links,
            fb_s: DeviceArray | None, fb_r: DeviceArray | None, kind: DeviceArray,
            out: Recoded) -> None:
    front_bins = scene.geometry.config.front_bins
    check_int32("the number of bins NP * n/2", tree.num_patches * front_bins)
    n = links.count
    runtime.launch("links", "recode_links", n, links.data, n, links.count_at, *scene.args,
                   scene.faces64, tree.compact, front_bins, scene.cosine_weight, scene.method_iv,
                   scene.geometry.bins.k, fb_s, fb_r, kind, out.src, out.dst, out.sender,
                   out.weight, out.dist)


def recoded_to_host(runtime: Runtime, recoded: Recoded) -> RecodedLinks:
    """src, dst int64, kind int8, weight and dist float64, all (count) on the host."""
    def host(array, dtype):
        return runtime.to_host(array, recoded.count).astype(dtype)
    return RecodedLinks(host(recoded.src, np.int64), host(recoded.dst, np.int64),
                        host(recoded.kind, np.int8), host(recoded.weight, np.float64),
                        host(recoded.dist, np.float64))
