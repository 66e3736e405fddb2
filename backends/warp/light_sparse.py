"""Light transport on Warp in the sparse light storage (docs/spec-choices.md, "Sparse light
storage"): the stages of ``backends.warp.light`` with Lout and the irradiance one vec3 a patch,
and AR's G and Lin_prev only at the received and sender bins.

``init_light`` reads nothing to the host: its launches are sized by the tree's patch slots
(``WarpTree.slots``), NP read on the device, and push and pull walk the inner patches by level
from the dense storage's ``LevelList`` (one launch a level, sized by the TREE layout's bound).
A link set's layout (``backends.warp.light_sparse_layout``) is resolved at the state's first gather
with those links (``prepare``): IV reads nothing to the host, AR one (3,) read of its lengths.
After that a bounce allocates nothing and reads nothing, its launches are sized by the link
set's capacity (``WarpRecoded.launch_dim``, the length read on the device) and the layout's
lengths, so the fused bounce (``backends.warp.fast``) captures it in a CUDA graph as it does the
dense bounce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp import light, light_sparse_layout as sparse_layout
from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import sparse as ks
from backends.warp.recode import recoded_to_host
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree
from backends.warp.light_sparse_layout import WarpSparseLayout
from backends.warp.tree import tree_to_host
from framework.toolkit import LightField, dense_incident, frame_graph


@dataclass
class WarpSparseLight:
    """The sparse light of NP compact patches, on the device.

    Attributes:
        half: n/2; device_tree: the compact tree (whose parent walks and counts the kernels
            read); capacity: C >= NP, the patch slots launched over.
        levels: the tree's inner patches by level (``light.LevelList``).
        exitant, irradiance: (C,) vec3 Lout and e / d / E (``backends.reference.light_sparse``),
            the first NP entries valid.
        direct: (C,) vec3 E_direct, the first NP entries valid.
        gathered, antiradiance: AR (R,) and (S,) vec3 G and Lin_prev; None for IV or before
            the first gather.
        layout: the last gather's link set's layout; links: those links.
        gathered_from: (C,) vec3 the Lout the last IV gather read, for ``light_to_host``.
    """

    half: int
    device_tree: WarpTree
    capacity: int
    levels: light.LevelList
    exitant: wp.array
    irradiance: wp.array
    direct: wp.array
    gathered: wp.array | None = None
    antiradiance: wp.array | None = None
    layout: WarpSparseLayout | None = None
    links: WarpRecoded | None = None
    gathered_from: wp.array | None = None

    def graph_key(self) -> tuple:
        """The addresses and lengths of the state's and its layout's arrays, the launch sizes
        (C, n/2, the levels' bounds, the links' threads)."""
        layout = self.layout
        named = () if layout is None else tuple(sorted(layout.arrays.items()))
        levels = self.levels
        return ("sparse", *arrays_key(self.exitant, self.irradiance, self.direct, self.gathered,
                                      self.antiradiance, self.gathered_from, levels.inner,
                                      levels.starts, levels.counts, levels.cursor,
                                      *(a for _, a in named)),
                tuple(name for name, _ in named), None if layout is None else layout.links,
                self.capacity, self.half, levels.bounds)


def _pull(scene: WarpScene, state: WarpSparseLight) -> None:
    levels = state.levels
    for level in range(scene.geometry.tree.depth - 1, -1, -1):
        wp.launch(ks.pull_sparse_kernel, dim=levels.bounds[level], device=scene.device,
                  inputs=[levels.inner, levels.starts, levels.counts, level,
                          state.device_tree.first_child, state.exitant])


def _leaves(scene: WarpScene, state: WarpSparseLight, irradiance: wp.array) -> None:
    tree = state.device_tree
    wp.launch(ks.leaf_sparse_kernel, dim=state.capacity, device=scene.device,
              inputs=[scene.data, tree.key, tree.first_child, tree.count, scene.albedo,
                      scene.emission, state.direct, irradiance, state.exitant])


def init_light(scene: WarpScene, tree: WarpTree, direct: wp.array) -> WarpSparseLight:
    """Lout at leaves from emission and E_direct, pulled to the parents; no irradiance yet.
    Nothing is read to the host."""
    frame_graph.creating("a sparse light state")
    device, capacity = scene.device, tree.slots()
    levels = light.new_levels(scene, capacity)
    light.sort_levels(scene, tree, levels, tree.count, capacity)
    state = WarpSparseLight(half=scene.data.half, device_tree=tree, capacity=capacity,
                            levels=levels,
                            exitant=wp.zeros(capacity, dtype=wp.vec3, device=device),
                            irradiance=wp.zeros(capacity, dtype=wp.vec3, device=device),
                            direct=direct)
    _leaves(scene, state, state.irradiance)
    _pull(scene, state)
    return state


def prepare(scene: WarpScene, recoded: WarpRecoded, state: WarpSparseLight) -> None:
    """Resolves the layout of ``recoded`` on the state's tree unless the state has it (the
    state's first gather with these links): allocates, and AR reads its lengths to the host."""
    if state.layout is not None and state.links is recoded:
        return
    frame_graph.creating("a sparse light layout")
    frame_graph.refuse("the sparse light layout reads its lengths to the host")
    tree, bins = state.device_tree, max(state.capacity, 1) * state.half
    if scene.geometry.config.method == "iv":
        arrays = {"replaced": sparse_layout.iv_replaced(scene, tree, recoded, bins)}
        state.gathered_from = wp.zeros_like(state.exitant)
    else:
        arrays = sparse_layout.ar_layout(scene, tree, recoded, bins)
        state.antiradiance = wp.zeros(arrays["senders"].shape[0], dtype=wp.vec3,
                                      device=scene.device)
        state.gathered = wp.zeros(arrays["received"].shape[0], dtype=wp.vec3,
                                  device=scene.device)
    state.layout = WarpSparseLayout(arrays, recoded.launch_dim())
    state.links = recoded


def gather(scene: WarpScene, recoded: WarpRecoded, state: WarpSparseLight) -> WarpSparseLight:
    """Each patch's own share of the transported irradiance; AR also G at the received bins."""
    prepare(scene, recoded, state)
    a, device, half = state.layout.arrays, scene.device, state.half
    links = state.layout.links
    if scene.geometry.config.method == "iv":
        state.irradiance.zero_()
        wp.copy(state.gathered_from, state.exitant)
        wp.launch(ks.gather_iv_sparse_kernel, dim=links, device=device,
                  inputs=[recoded.src, recoded.dst, recoded.weight, recoded.count,
                          a["replaced"], scene.data.cosine_weight, half, state.exitant,
                          state.irradiance])
        return state
    state.gathered.zero_()
    wp.launch(ks.gather_ar_sparse_kernel, dim=links, device=device,
              inputs=[recoded.src, recoded.kind, recoded.weight, recoded.count,
                      a["link_received"], a["link_sender"], half, state.exitant,
                      state.antiradiance, state.gathered])
    wp.launch(ks.received_irradiance_kernel, dim=state.capacity, device=device,
              inputs=[a["received"], a["patch_received"], state.gathered,
                      scene.data.cosine_weight, half, state.irradiance])
    return state


def push(scene: WarpScene, tree: WarpTree, state: WarpSparseLight) -> WarpSparseLight:
    """The irradiance summed from the roots down, one launch per level."""
    levels = state.levels
    for level in range(scene.geometry.tree.depth):
        wp.launch(ks.push_sparse_kernel, dim=levels.bounds[level], device=scene.device,
                  inputs=[levels.inner, levels.starts, levels.counts, level,
                          state.device_tree.first_child, state.irradiance])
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
    (the tree read to the host, Lin rebuilt there: ``framework.toolkit.dense_incident``)."""
    tree = tree_to_host(state.device_tree)
    num = tree.num_patches

    def host(values: wp.array | None) -> np.ndarray | None:
        return None if values is None else values.numpy()[:num].astype(np.float64)

    exitant = host(state.exitant)
    if state.layout is None:
        incident = np.zeros((num, state.half, 3))
    else:
        gathered = None if state.gathered is None else state.gathered.numpy().astype(np.float64)
        incident = dense_incident(tree, state.layout.host(state.half),
                                  recoded_to_host(state.links), gathered,
                                  host(state.gathered_from))
    return LightField(incident=incident, exitant=np.repeat(exitant[:, None], state.half, axis=1),
                      direct=direct.numpy()[:num].astype(np.float64).reshape(-1, 3))
