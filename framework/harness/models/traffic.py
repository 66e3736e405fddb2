"""The bytes one bounce must move: a model of the access patterns of gather, push, local, pull.

Backends lay light out as one RGB value per compact patch and front bin (``bin_bytes`` each:
12 for three float32, 16 for a float4) and links as int32 src / dst, float32 weight and, per
method, an int8 kind (AR) or a float32 distance (IV). Divided by the measured time and by the
device's copy bandwidth this gives the roofline ratio of a bounce. It is the traffic of the
kernels as ALGORITHM.md sections 5-7 describe them (one pass each, no temporaries), so for a
backend that materialises intermediates (tensor libraries) it is a floor, not what it moved.
"""

from __future__ import annotations

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LinkCounts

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
    Raises:
        ValueError: counts no compact tree has (more roots than patches, or inner patches
            that are not whole quads).
    """
    if not 0 <= num_roots <= num_patches or (num_patches - num_roots) % 4:
        raise ValueError(f"{num_patches} patches with {num_roots} roots: not a compact tree "
                         "(every inner patch has 4 children)")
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


def num_roots(tree: CompactTree) -> int:
    """Patches without a parent: the faces that are in the compact tree (a face without a link
    has no patch, so this may be fewer than the scene's faces, down to none)."""
    return int(np.count_nonzero(tree.parent < 0))


def bounce_bytes_of(geometry: SceneGeometry, counts: LinkCounts, tree: CompactTree,
                    bin_bytes: int = RGB_BYTES) -> int:
    """``bounce_bytes`` for a link-creation result of ``geometry`` with ``counts`` and the host
    compact ``tree`` (whose roots are counted, not the scene's faces)."""
    config = geometry.config
    return bounce_bytes(counts.num_links, counts.num_patches, num_roots(tree),
                        config.front_bins, config.method == "iv", bin_bytes)


# Bytes per item of the link-creation stages, one pass each (ALGORITHM.md sections 2-4): links
# are two int32 patch indices, a queued link's patch data (face, centre, split area) is 20 B an
# end, a recoded link is src, dst, weight, dist (4 B each) and a kind byte.
LINK_BYTES = 2 * INDEX_BYTES
NODE_BYTES = INDEX_BYTES + RGB_BYTES + FLOAT_BYTES
RECODED_BYTES = 4 * INDEX_BYTES + 1


def link_creation_bytes(queue_lengths: tuple[int, ...] | list[int], refined_links: int,
                        tree_size: int, num_patches: int, recoded_links: int,
                        method_iv: bool) -> dict[str, int]:
    """Bytes each link-creation stage must read plus write, summed over its calls.

    oracle: per queued link its two indices, both ends' patch data, the decision written.
    scan: the decision read, the child and final offsets written. refine: per queued link its
    indices, decision and offsets; each child and final link written. mark: per final link
    its indices and two marks; the TREE's marks cleared. topology: per TREE node its mark, the
    scan in and out and the compact index; per compact patch its key, level, parent and first
    child. bin search: per link its indices, both centres, the bin written. recode: per link
    its indices, bin and two compact indices read, the recoded link written. IV: write
    minimum reads dst and dist and updates the minimum; mark longer reads them and the minimum
    and writes a flag; compact reads the flags, scans them and copies the kept links (counted
    as all of them).

    Args:
        queue_lengths: links queued in each refinement round (the first is the root pairs:
            each is read and decided by the root round's face-level cull as by the oracle,
            though only the survivors are written as links, so round 0 is an upper bound).
        refined_links: final links of the refinement (before push-down).
        tree_size, num_patches: TREE nodes and compact patches (NP).
        recoded_links: recoded links before the IV reduction.
    Returns:
        stage name (``framework.core.stages.Stage`` values) -> bytes.
    """
    queued = sum(queue_lengths)
    children = sum(queue_lengths[1:])
    moved = {
        "oracle": queued * (LINK_BYTES + 2 * NODE_BYTES + INDEX_BYTES),
        "scan": queued * 3 * INDEX_BYTES,
        "refine": queued * (LINK_BYTES + 3 * INDEX_BYTES) + (children + refined_links) * LINK_BYTES,
        "mark_used_patches": refined_links * (LINK_BYTES + 2 * INDEX_BYTES) + tree_size * INDEX_BYTES,
        "compute_topology": tree_size * 4 * INDEX_BYTES + num_patches * 4 * INDEX_BYTES,
        "bin_search": recoded_links * (LINK_BYTES + 2 * RGB_BYTES + INDEX_BYTES),
        "recode_links": recoded_links * (LINK_BYTES + 3 * INDEX_BYTES + RECODED_BYTES),
    }
    if method_iv:
        moved["write_minimum"] = recoded_links * 3 * FLOAT_BYTES
        moved["mark_longer_links"] = recoded_links * 4 * FLOAT_BYTES
        moved["compact_links"] = recoded_links * (3 * INDEX_BYTES + 2 * RECODED_BYTES)
    return moved
