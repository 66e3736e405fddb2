"""Bin encoding on OpenCL (ALGORITHM.md section 4): bin search and recode, host side of
``kernels/recode.cl``; the host copy of recoded links. Arrays live on the device."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.scene import DeviceScene, Links, Recoded, Tree, check_int32
from framework.core.outputs import RecodedLinks


@dataclass(frozen=True)
class Bins:
    """Bin search output: fb_s, fb_r int32 (count), kind char (count)."""

    fb_s: DeviceArray
    fb_r: DeviceArray
    kind: DeviceArray
    count: int


def bin_search(runtime: Runtime, scene: DeviceScene, links: Links) -> Bins:
    """fb_s, fb_r and kind per final link (in double where ``runtime.bin_search_double``)."""
    fb_s = runtime.empty(links.count, np.int32)
    fb_r = runtime.empty(links.count, np.int32)
    kind = runtime.empty(links.count, np.int8)
    runtime.launch("links", "bin_search", links.count, links.data, links.count, links.count_at,
                   *scene.args,
                   scene.faces64, scene.geometry.bins.k, scene.method_iv, fb_s, fb_r, kind)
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
    runtime.launch("links", "recode_links", n, links.data, n, links.count_at, *scene.args,
                   scene.faces64, tree.compact, front_bins, scene.cosine_weight, scene.method_iv,
                   bins.fb_s, bins.fb_r, src, dst, sender, weight, dist)
    return Recoded(src, dst, bins.kind, sender, weight, dist, n, links.count_at)


def recoded_to_host(runtime: Runtime, recoded: Recoded) -> RecodedLinks:
    """src, dst int64, kind int8, weight and dist float64, all (count) on the host."""
    def host(array, dtype):
        return runtime.to_host(array, recoded.count).astype(dtype)
    return RecodedLinks(host(recoded.src, np.int64), host(recoded.dst, np.int64),
                        host(recoded.kind, np.int8), host(recoded.weight, np.float64),
                        host(recoded.dist, np.float64))
