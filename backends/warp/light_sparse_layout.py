"""The sparse light storage's layout of one link set, resolved on the device
(``framework.flow.sparse_layout``'s arrays; kernels in ``kernels.sparse_layout``).

Both methods go through tables over the tree's bins, (C x n/2,) int32, which live only while
the layout is resolved (IV one, AR four). IV: three launches (the table filled, each link
written at its bin, one walk per link), nothing read to the host. AR: the received and sender
bins' marks and their scans, the relay's count pass, its scan and its write pass, the patches'
first received slots and the links' slots; one (3,) read of the sets' and the relay's lengths
sizes the layout's arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp.kernels import sparse_layout as kl
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree
from framework.toolkit import SparseLayout


@dataclass
class WarpSparseLayout:
    """A link set's layout on the device (int32 keys, slots and indices, float32 factors:
    ``framework.flow.sparse_layout``'s arrays, the relay in another order).

    Attributes:
        arrays: IV ``replaced`` (NL,); AR ``received`` (R,), ``link_received`` (NL,),
            ``senders`` (S,), ``link_sender`` (NL,), ``relay_received``, ``relay_sender``,
            ``relay_factor`` (P,), ``patch_received`` (C + 1,) each patch slot's first slot
            in ``received``.
        links: the threads launched over the links (``WarpRecoded.launch_dim``).
    """

    arrays: dict[str, wp.array]
    links: int

    def host(self, half: int) -> SparseLayout:
        """The host form ``dense_incident`` reads (the received bins; the rest empty)."""
        empty = np.zeros(0, np.int64)
        received = self.arrays.get("received")
        keys = empty if received is None else received.numpy().astype(np.int64)
        return SparseLayout(half, keys, empty, empty, empty, empty, empty, np.zeros(0), empty)


def iv_replaced(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded, bins: int
                ) -> wp.array:
    """(NL',) int32 on the device, NL' = ``recoded.launch_dim()``: the link each link replaces
    in its bin, NONE or LOSER (entries past the device length unwritten), on a tree of
    ``bins`` = C x n/2 bins."""
    device, links = scene.device, recoded.launch_dim()
    replaced = wp.empty(links, dtype=wp.int32, device=device)
    if links == 0:
        return replaced
    link_at = wp.full(bins, -1, dtype=wp.int32, device=device)
    wp.launch(kl.link_at_kernel, dim=links, device=device,
              inputs=[recoded.dst, recoded.count, link_at])
    wp.launch(kl.resolve_iv_kernel, dim=links, device=device,
              inputs=[recoded.dst, recoded.dist, recoded.count, tree.parent, link_at,
                      scene.data.half, replaced])
    return replaced


def _marked(scene: WarpScene, recoded: WarpRecoded, bins: int) -> tuple[wp.array, ...]:
    """The inclusive scans of the received and sender bins' marks, and the two marks' tables
    (free once scanned), (bins,) int32 each."""
    device, links = scene.device, recoded.launch_dim()
    marks = [wp.zeros(bins, dtype=wp.int32, device=device) for _ in range(2)]
    if links:
        wp.launch(kl.mark_bins_kernel, dim=links, device=device,
                  inputs=[recoded.src, recoded.dst, recoded.kind, recoded.count, *marks])
    scans = [wp.empty(bins, dtype=wp.int32, device=device) for _ in range(2)]
    for mark, scan in zip(marks, scans):
        wp.utils.array_scan(mark, scan, inclusive=True)
    return (*scans, *marks)


def ar_layout(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded, bins: int
              ) -> dict[str, wp.array]:
    """AR's layout on the device (``WarpSparseLayout.arrays``) on a tree of ``bins`` =
    C x n/2 bins (C >= 1); reads its three lengths to the host once."""
    device, half = scene.device, scene.data.half
    received, sender, counts, offsets = _marked(scene, recoded, bins)
    none = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(kl.relay_bins_kernel, dim=bins, device=device,
              inputs=[received, sender, tree.parent, half, 0, offsets, counts, none, none,
                      wp.zeros(1, dtype=wp.float32, device=device), none, none])
    wp.utils.array_scan(counts, offsets, inclusive=False)
    totals = wp.empty(3, dtype=wp.int32, device=device)
    wp.launch(kl.totals_kernel, dim=1, device=device,
              inputs=[received, sender, counts, offsets, totals])
    num_received, num_senders, num_relay = (int(v) for v in totals.numpy())
    out = {"received": wp.empty(num_received, dtype=wp.int32, device=device),
           "senders": wp.empty(num_senders, dtype=wp.int32, device=device),
           "relay_received": wp.empty(num_relay, dtype=wp.int32, device=device),
           "relay_sender": wp.empty(num_relay, dtype=wp.int32, device=device),
           "relay_factor": wp.empty(num_relay, dtype=wp.float32, device=device)}
    wp.launch(kl.relay_bins_kernel, dim=bins, device=device,
              inputs=[received, sender, tree.parent, half, 1, offsets, counts,
                      out["relay_received"], out["relay_sender"], out["relay_factor"],
                      out["received"], out["senders"]])
    out["patch_received"] = wp.empty(bins // half + 1, dtype=wp.int32, device=device)
    wp.launch(kl.patch_received_kernel, dim=bins // half + 1, device=device,
              inputs=[received, half, out["patch_received"]])
    links = recoded.launch_dim()
    out["link_received"], out["link_sender"] = (
        wp.empty(links, dtype=wp.int32, device=device) for _ in range(2))
    if links:
        wp.launch(kl.link_slots_kernel, dim=links, device=device,
                  inputs=[recoded.src, recoded.dst, recoded.kind, recoded.count, received,
                          sender, out["link_received"], out["link_sender"]])
    return out
