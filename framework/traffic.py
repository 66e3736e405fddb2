"""The bytes one bounce must move: a model of the access patterns of gather, push, local, pull.

Backends lay light out as one RGB value per compact patch and front bin (``bin_bytes`` each:
12 for three float32, 16 for a float4) and links as int32 src / dst, float32 weight and, per
method, an int8 kind (AR) or a float32 distance (IV). Divided by the measured time and by the
device's copy bandwidth this gives the roofline ratio of a bounce. It is the traffic of the
kernels as ALGORITHM.md sections 5-7 describe them (one pass each, no temporaries), so for a
backend that materialises intermediates (tensor libraries) it is a floor, not what it moved.
"""

from __future__ import annotations

from framework.geometry import SceneGeometry
from framework.outputs import LinkCounts

INDEX_BYTES = 4
FLOAT_BYTES = 4
RGB_BYTES = 3 * FLOAT_BYTES


def bounce_bytes(num_links: int, num_patches: int, num_roots: int, nb: int, method_iv: bool,
                 bin_bytes: int = RGB_BYTES) -> int:
    """Bytes the kernels of one bounce read plus write.

    gather: the fill of Lin (and IV dmin), per link its src, dst, weight, (AR kind / IV dist),
    the source bin, and the write (AR: a read-modify-write of 3 floats; IV: the distance test and
    the write). push: per inner bin the parent's bin and 4 read-modify-writes of children's bins.
    local: per leaf bin Lin read and Lout written, plus C_b. pull: per inner bin 4 children read
    and the parent written (AR: Lout and Lin).

    Args:
        num_links, num_patches: the recoded links and compact patches (NL, NP).
        num_roots: patches without a parent (the faces present in the compact tree).
        nb: front bins per patch (n / 2).
        method_iv: Implicit Visibility (else Antiradiance).
        bin_bytes: bytes of one bin's light in the backend's layout.
    """
    inner = (num_patches - num_roots) // 4
    leaves = num_patches - inner
    bins, inner_bins, leaf_bins = num_patches * nb, inner * nb, leaves * nb
    link = 2 * INDEX_BYTES + FLOAT_BYTES
    if method_iv:
        gather = bins * (bin_bytes + FLOAT_BYTES) + num_links * (
            link + FLOAT_BYTES + 2 * bin_bytes + FLOAT_BYTES)
        push = inner_bins * (INDEX_BYTES + bin_bytes + FLOAT_BYTES
                             + 4 * (FLOAT_BYTES + bin_bytes + FLOAT_BYTES))
        pull = inner_bins * (INDEX_BYTES + 5 * bin_bytes)
    else:
        gather = bins * bin_bytes + num_links * (link + 1 + bin_bytes + 2 * RGB_BYTES)
        push = inner_bins * (INDEX_BYTES + bin_bytes + 4 * 2 * bin_bytes)
        pull = inner_bins * (INDEX_BYTES + 10 * bin_bytes)
    local = leaf_bins * (2 * bin_bytes + FLOAT_BYTES)
    return gather + push + local + pull


def bounce_bytes_of(geometry: SceneGeometry, counts: LinkCounts, bin_bytes: int = RGB_BYTES) -> int:
    """``bounce_bytes`` for a link-creation result of ``geometry`` with ``counts`` (the faces
    taken as the roots of the compact tree)."""
    config = geometry.config
    return bounce_bytes(counts.num_links, counts.num_patches, geometry.faces.count,
                        config.front_bins, config.method == "iv", bin_bytes)
