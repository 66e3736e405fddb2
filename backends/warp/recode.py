"""Bin encoding on Warp (ALGORITHM.md section 4): bin search and recode, one thread per final
link; the host copy of recoded links.

The recoded links share the final links' device count (and host length): recode writes one
entry per final link.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from backends.warp.kernels import recode as kr
from backends.warp.scene import WarpBins, WarpLinks, WarpRecoded, WarpScene, WarpTree
from framework.toolkit import RecodedLinks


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


def recoded_to_host(recoded: WarpRecoded) -> RecodedLinks:
    """src, dst (int64), kind (int8), weight and dist (float64) of the recoded links, on the
    host."""
    n = recoded.length()
    return RecodedLinks(recoded.src.numpy()[:n].astype(np.int64),
                        recoded.dst.numpy()[:n].astype(np.int64),
                        recoded.kind.numpy()[:n].astype(np.int8),
                        recoded.weight.numpy()[:n].astype(np.float64),
                        recoded.dist.numpy()[:n].astype(np.float64))
