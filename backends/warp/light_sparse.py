"""Light transport on Warp in the sparse light storage (docs/spec-choices.md, "Sparse light
storage"): the stages of ``backends.warp.light`` with Lout and the irradiance one vec3 a patch,
and AR's G and Lin_prev only at the received and sender bins.

A link set's layout (``framework.flow.sparse_layout``'s arrays) is resolved on the device once,
at its first gather: the links' bins radix-sorted, one thread per link or bin walking its
patch's ancestors with a binary search; IV's rule then one launch per level, AR's distinct bins
by a scan of the sorted keys' heads and its relay by a count pass, a scan and a write pass.
``init_light`` reads the tree to the host (its inner patches by level, for push and pull), the
layout reads its sizes (the distinct bins, the relay's length), the launches are sized by host
counts, and the fused bounce runs its four steps without a graph capture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp.kernels import sparse as ks
from backends.warp.recode import recoded_to_host
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree
from backends.warp.tree import tree_to_host
from framework.toolkit import CompactTree, LightField, SparseLayout, dense_incident


@dataclass
class WarpSparseLayout:
    """A link set's layout on the device (int32 keys, slots and indices, float32 factors:
    ``framework.flow.sparse_layout``'s arrays, the relay in another order) and its NL."""

    arrays: dict[str, wp.array]
    links: int

    def host(self, half: int) -> SparseLayout:
        """The host form ``dense_incident`` reads (the received bins; the rest empty)."""
        empty = np.zeros(0, np.int64)
        received = self.arrays.get("received")
        keys = empty if received is None else received.numpy().astype(np.int64)
        return SparseLayout(half, keys, empty, empty, empty, empty, empty, np.zeros(0), empty)


@dataclass
class WarpSparseLight:
    """The sparse light of NP compact patches, on the device.

    Attributes:
        half: n/2; tree, device_tree: the compact tree on the host and the backend's (whose
            parent and level IV's layout walks); face, first_child: (NP,) int32 the face and
            the first child (-1: a leaf) of every patch.
        levels: per level, roots first, (M_l,) int32 the inner patches.
        exitant, irradiance: (NP,) vec3 Lout and e / d / E (``backends.reference.light_sparse``).
        direct: (C,) vec3 E_direct, the first NP entries valid.
        gathered, antiradiance: AR (R,) and (S,) vec3 G and Lin_prev; None for IV or before
            the first gather.
        layout: the last gather's link set's layout; links: those links.
        gathered_from: (NP,) vec3 the Lout the last IV gather read, for ``light_to_host``.
    """

    half: int
    tree: CompactTree
    device_tree: WarpTree
    face: wp.array
    first_child: wp.array
    levels: list[wp.array]
    exitant: wp.array
    irradiance: wp.array
    direct: wp.array
    gathered: wp.array | None = None
    antiradiance: wp.array | None = None
    layout: WarpSparseLayout | None = None
    links: WarpRecoded | None = None
    gathered_from: wp.array | None = None

    def graph_key(self) -> tuple:
        """The state's identity: its arrays are its own (the fused bounce runs it directly)."""
        return ("sparse", id(self), id(self.layout))


def _int32(values: np.ndarray, device: str) -> wp.array:
    return wp.array(np.ascontiguousarray(values, dtype=np.int32), dtype=wp.int32, device=device)


def _pull(scene: WarpScene, state: WarpSparseLight) -> None:
    for parents in reversed(state.levels):
        wp.launch(ks.pull_sparse_kernel, dim=parents.shape[0], device=scene.device,
                  inputs=[parents, state.first_child, state.exitant])


def _leaves(scene: WarpScene, state: WarpSparseLight, irradiance: wp.array) -> None:
    wp.launch(ks.leaf_sparse_kernel, dim=state.tree.num_patches, device=scene.device,
              inputs=[state.face, state.first_child, scene.albedo, scene.emission,
                      state.direct, irradiance, state.exitant])


def init_light(scene: WarpScene, tree: WarpTree, direct: wp.array) -> WarpSparseLight:
    """Lout at leaves from emission and E_direct, pulled to the parents; no irradiance yet."""
    host = tree_to_host(tree)
    device, num = scene.device, host.num_patches
    offset = scene.geometry.tree.offset
    face = np.searchsorted(offset, host.key, side="right") - 1
    inner = np.flatnonzero(host.first_child >= 0)
    levels = [_int32(inner[host.level[inner] == level], device)
              for level in range(int(host.level.max(initial=0)))]
    state = WarpSparseLight(half=scene.data.half, tree=host, device_tree=tree,
                            face=_int32(face, device),
                            first_child=_int32(host.first_child, device),
                            levels=[lv for lv in levels if lv.shape[0]],
                            exitant=wp.zeros(num, dtype=wp.vec3, device=device),
                            irradiance=wp.zeros(num, dtype=wp.vec3, device=device),
                            direct=direct)
    _leaves(scene, state, wp.zeros(num, dtype=wp.vec3, device=device))
    _pull(scene, state)
    return state


def _iv_replaced(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded, links: int,
                 half: int, levels: int) -> wp.array:
    """(NL,) int32 on the device: the link each link replaces in its bin, NONE or LOSER, for
    a tree of ``levels`` levels
    (``framework.flow.sparse_layout``'s rule: the links' bins sorted, one thread per link
    walking its receiver's ancestors, then the receivers' levels from the roots down)."""
    device = scene.device
    keys = wp.empty(2 * max(links, 1), dtype=wp.int32, device=device)
    order = wp.empty(2 * max(links, 1), dtype=wp.int32, device=device)
    above, holder, replaced = (wp.empty(links, dtype=wp.int32, device=device) for _ in range(3))
    if links == 0:
        return replaced
    wp.copy(keys, recoded.dst, count=links)
    wp.launch(ks.iota_kernel, dim=links, device=device, inputs=[order])
    wp.utils.radix_sort_pairs(keys, order, links)
    wp.launch(ks.nearest_above_kernel, dim=links, device=device,
              inputs=[recoded.dst, tree.parent, keys, order, links, half, above])
    for level in range(levels):
        wp.launch(ks.replaced_kernel, dim=links, device=device,
                  inputs=[recoded.dst, recoded.dist, tree.level, above, level, half, holder,
                          replaced])
    return replaced


def _sorted_pairs(device: str, source: wp.array, links: int) -> tuple[wp.array, wp.array]:
    """``source[:links]`` sorted, and the link index of each sorted entry ((2 NL,) int32 each,
    the radix sort's room)."""
    keys = wp.empty(2 * max(links, 1), dtype=wp.int32, device=device)
    order = wp.empty(2 * max(links, 1), dtype=wp.int32, device=device)
    if links:
        wp.copy(keys, source, count=links)
        wp.launch(ks.iota_kernel, dim=links, device=device, inputs=[order])
        wp.utils.radix_sort_pairs(keys, order, links)
    return keys, order


def _distinct(device: str, keys: wp.array, order: wp.array, links: int
              ) -> tuple[wp.array, wp.array]:
    """The distinct bins of the sorted ``keys[:links]`` ((K,) int32) and each link's slot in
    them ((NL,) int32, -1 for SENTINEL); K is read to the host."""
    flags, starts, slot = (wp.zeros(max(links, 1), dtype=wp.int32, device=device)
                           for _ in range(3))
    if links == 0:
        return wp.zeros(0, dtype=wp.int32, device=device), slot
    wp.launch(ks.heads_kernel, dim=links, device=device, inputs=[keys, flags])
    wp.utils.array_scan(flags, starts, inclusive=False)
    count = int(starts.numpy()[links - 1] + flags.numpy()[links - 1])
    bins = wp.empty(count, dtype=wp.int32, device=device)
    wp.launch(ks.slots_kernel, dim=links, device=device,
              inputs=[keys, order, flags, starts, bins, slot])
    return bins, slot


def _relay_device(device: str, tree: WarpTree, half: int, received: wp.array,
                  senders: wp.array) -> dict[str, wp.array]:
    """The pull's relay triples on the device: a count pass and a write pass of each walk
    (sender bins up from their parents, received bins up from their patches)."""
    walks = ((senders, received, 0), (received, senders, 1))
    counts = [wp.zeros(max(w.shape[0], 1), dtype=wp.int32, device=device) for w, _, _ in walks]
    offsets = [wp.zeros_like(c) for c in counts]
    totals, none = [], wp.zeros(1, dtype=wp.int32, device=device)
    for (walk, into, up), count, offset in zip(walks, counts, offsets):
        if walk.shape[0]:
            wp.launch(ks.relay_kernel_pass, dim=walk.shape[0], device=device,
                      inputs=[walk, into, into.shape[0], tree.parent, half, up, offset, 0, 0,
                              count, none, none, wp.zeros(1, dtype=wp.float32, device=device)])
            wp.utils.array_scan(count, offset, inclusive=False)
        totals.append(int(count.numpy()[:walk.shape[0]].sum()))
    out = {"relay_received": wp.empty(sum(totals), dtype=wp.int32, device=device),
           "relay_sender": wp.empty(sum(totals), dtype=wp.int32, device=device),
           "relay_factor": wp.empty(sum(totals), dtype=wp.float32, device=device)}
    for (walk, into, up), count, offset, base in zip(walks, counts, offsets, (0, totals[0])):
        if walk.shape[0]:
            wp.launch(ks.relay_kernel_pass, dim=walk.shape[0], device=device,
                      inputs=[walk, into, into.shape[0], tree.parent, half, up, offset, base, 1,
                              count, out["relay_received"], out["relay_sender"],
                              out["relay_factor"]])
    return out


def _ar_layout_device(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded, links: int,
                      half: int) -> dict[str, wp.array]:
    """AR's layout on the device: received and sender bins, the links' slots, the relay."""
    device = scene.device
    keys, order = _sorted_pairs(device, recoded.dst, links)
    received, link_received = _distinct(device, keys, order, links)
    anti = wp.empty(max(links, 1), dtype=wp.int32, device=device)
    if links:
        wp.launch(ks.sender_keys_kernel, dim=links, device=device,
                  inputs=[recoded.src, recoded.kind, anti])
    keys, order = _sorted_pairs(device, anti, links)
    senders, link_sender = _distinct(device, keys, order, links)
    return {"received": received, "link_received": link_received, "senders": senders,
            "link_sender": link_sender, **_relay_device(device, tree, half, received, senders)}


def _upload_layout(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded,
                   state: WarpSparseLight) -> None:
    """The link set's layout, resolved on the device."""
    config, links = scene.geometry.config, recoded.length()
    if config.method == "iv":
        levels = int(state.tree.level.max(initial=0)) + 1
        arrays = {"replaced": _iv_replaced(scene, tree, recoded, links, state.half, levels)}
        state.layout, state.links = WarpSparseLayout(arrays, links), recoded
        state.gathered_from = wp.zeros_like(state.exitant)
        return
    arrays = _ar_layout_device(scene, tree, recoded, links, state.half)
    state.layout, state.links = WarpSparseLayout(arrays, links), recoded
    state.antiradiance = wp.zeros(arrays["senders"].shape[0], dtype=wp.vec3, device=scene.device)
    state.gathered = wp.zeros(arrays["received"].shape[0], dtype=wp.vec3, device=scene.device)


def gather(scene: WarpScene, recoded: WarpRecoded, state: WarpSparseLight) -> WarpSparseLight:
    """Each patch's own share of the transported irradiance; AR also G at the received bins."""
    if state.layout is None or state.links is not recoded:
        _upload_layout(scene, state.device_tree, recoded, state)
    a, device, half = state.layout.arrays, scene.device, state.half
    links = state.layout.links
    state.irradiance.zero_()
    if scene.geometry.config.method == "iv":
        wp.copy(state.gathered_from, state.exitant)
        wp.launch(ks.gather_iv_sparse_kernel, dim=links, device=device,
                  inputs=[recoded.src, recoded.dst, recoded.weight, a["replaced"],
                          scene.data.cosine_weight, half, state.exitant, state.irradiance])
        return state
    state.gathered.zero_()
    wp.launch(ks.gather_ar_sparse_kernel, dim=links, device=device,
              inputs=[recoded.src, recoded.kind, recoded.weight, a["link_received"],
                      a["link_sender"], half, state.exitant, state.antiradiance, state.gathered])
    wp.launch(ks.received_irradiance_kernel, dim=state.gathered.shape[0], device=device,
              inputs=[a["received"], state.gathered, scene.data.cosine_weight, half,
                      state.irradiance])
    return state


def push(scene: WarpScene, tree: WarpTree, state: WarpSparseLight) -> WarpSparseLight:
    """The irradiance summed from the roots down, one launch per level."""
    for parents in state.levels:
        wp.launch(ks.push_sparse_kernel, dim=parents.shape[0], device=scene.device,
                  inputs=[parents, state.first_child, state.irradiance])
    return state


def local(scene: WarpScene, tree: WarpTree, state: WarpSparseLight,
          direct: wp.array) -> WarpSparseLight:
    """At the leaves ``Lout = Le + rho (E_direct + E) / pi``."""
    _leaves(scene, state, state.irradiance)
    return state


def pull(scene: WarpScene, tree: WarpTree, state: WarpSparseLight) -> WarpSparseLight:
    """Lout of a parent is the mean of its children's; AR relays G into Lin_prev."""
    _pull(scene, state)
    if state.gathered is not None:
        a = state.layout.arrays
        state.antiradiance.zero_()
        wp.launch(ks.relay_kernel, dim=a["relay_factor"].shape[0], device=scene.device,
                  inputs=[a["relay_received"], a["relay_sender"], a["relay_factor"],
                          state.gathered, state.antiradiance])
    return state


def light_to_host(state: WarpSparseLight, direct: wp.array) -> LightField:
    """Lout and Lin in the dense shape (NP, n/2, 3) and E_direct (NP, 3), widened to float64
    (Lin rebuilt on the host: ``framework.toolkit.dense_incident``)."""
    num = state.tree.num_patches
    exitant = state.exitant.numpy().astype(np.float64)
    if state.layout is None:
        incident = np.zeros((num, state.half, 3))
    else:
        gathered = None if state.gathered is None else state.gathered.numpy().astype(np.float64)
        source = None if state.gathered_from is None \
            else state.gathered_from.numpy().astype(np.float64)
        incident = dense_incident(state.tree, state.layout.host(state.half),
                                  recoded_to_host(state.links),
                                  gathered, source)
    return LightField(incident=incident, exitant=np.repeat(exitant[:, None], state.half, axis=1),
                      direct=direct.numpy()[:num].astype(np.float64).reshape(-1, 3))
