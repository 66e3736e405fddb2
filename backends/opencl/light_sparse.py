"""Light transport on OpenCL in the sparse light storage (docs/spec-choices.md, "Sparse light
storage"): the stages of ``backends.opencl.light`` with Lout, E_direct and the irradiance one
float4 a compact patch, and AR's G and Lin_prev only at the received and sender bins.

A link set's layout is resolved on the host (``framework.toolkit.sparse_layout``, from the tree
and recoded links read to the host) at the state's first gather with those links, and uploaded
as int32 / float32 arrays (``DeviceLayout``); that gather is the only stage that reads the host
(the layout's reads, counted in IT1). After it a bounce allocates and reads nothing. Gather and
relay are ``kernels/sparse.cl`` (float atomic adds, and a segmented sum per patch over the sorted
received keys); push, local and pull are ``kernels/light.cl``'s level and per-patch kernels on
one bin a patch (``nb = 1``, with a cosine weight of 1), level by level as the dense light.
Stages update the state's buffers in place and return the state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.light import VEC4, Levels, inner_levels
from backends.opencl.recode import recoded_to_host
from backends.opencl.scene import DeviceScene, Recoded, Tree
from backends.opencl.tree import tree_to_host
from framework.toolkit import LightField, SparseLayout, dense_incident, sparse_layout


@dataclass(frozen=True)
class DeviceLayout:
    """A link set's sparse layout: the host's ``SparseLayout`` (kept for ``light_to_host``)
    and its arrays on the device by name, int32 unless said (``kernels/sparse.cl``):
    AR ``link_received``, ``link_sender`` (NL), ``received`` (R), ``patch_received`` (NP + 1),
    ``relay_received``, ``relay_sender`` (P), ``relay_factor`` float32 (P); IV ``replaced``
    (NL)."""

    host: SparseLayout
    arrays: dict[str, DeviceArray]

    @property
    def relays(self) -> int:
        """P, the relay's triples (AR)."""
        return self.host.relay_factor.size


def upload_layout(runtime: Runtime, tree: Tree, layout: SparseLayout, method: str
                  ) -> DeviceLayout:
    """``layout`` on the device (int64 slots narrowed to int32, factors to float32)."""
    if method == "iv":
        host = {"replaced": layout.replaced}
    else:
        patch_received = np.searchsorted(layout.received // layout.half,
                                         np.arange(tree.num_patches + 1))
        host = {"link_received": layout.link_received, "link_sender": layout.link_sender,
                "received": layout.received, "patch_received": patch_received,
                "relay_received": layout.relay_received, "relay_sender": layout.relay_sender}
    arrays = {name: runtime.upload(values.astype(np.int32)) for name, values in host.items()}
    if method != "iv":
        arrays["relay_factor"] = runtime.upload(layout.relay_factor.astype(np.float32))
    return DeviceLayout(layout, arrays)


@dataclass
class SparseLightState:
    """The sparse light of NP compact patches on the device.

    Attributes:
        half: n/2; tree: the compact tree; levels: its inner patches per level.
        exitant, irradiance: float4 (NP) Lout and e / d / E (``backends.reference.light_sparse``).
        direct: float4 (NP) E_direct; unit: float32 (1) the cosine weight 1 of one bin a patch.
        gathered, antiradiance: AR float4 (R) G and (S) Lin_prev; None for IV or before the
            first gather.
        layout: the last gather's link set's layout; links: those links.
        gathered_from: IV float4 (NP) the Lout the last gather read, for ``light_to_host``.
    """

    half: int
    tree: Tree
    levels: Levels
    exitant: DeviceArray
    irradiance: DeviceArray
    direct: DeviceArray
    unit: DeviceArray
    gathered: DeviceArray | None = None
    antiradiance: DeviceArray | None = None
    layout: DeviceLayout | None = None
    links: Recoded | None = None
    gathered_from: DeviceArray | None = None


def _local(runtime: Runtime, scene: DeviceScene, state: SparseLightState,
           use_irradiance: bool) -> None:
    tree = state.tree
    runtime.launch_per_patch("light", "local_light", tree.num_patches, tree.key,
                             tree.first_child, tree.num_patches, None, scene.tree_offset,
                             scene.num_faces, scene.materials, 1, state.unit, state.irradiance,
                             use_irradiance, state.direct, state.exitant)


def _pull(runtime: Runtime, state: SparseLightState) -> None:
    levels = state.levels
    for level, room in reversed(list(levels.launches())):
        runtime.launch("light", "pull_level", room, levels.parents, levels.counters, level,
                       state.tree.first_child, 1, state.exitant, state.exitant, False)


def init_light(runtime: Runtime, scene: DeviceScene, tree: Tree, direct: DeviceArray
               ) -> SparseLightState:
    """Lout at leaves from emission and E_direct (float4 (NP) ``direct``), pulled to the
    parents; no irradiance yet (the level lists read their depth counts to the host, as the
    dense ``init_light`` does)."""
    num = tree.num_patches
    state = SparseLightState(half=scene.geometry.config.front_bins, tree=tree,
                             levels=inner_levels(runtime, scene, tree),
                             exitant=runtime.empty(num, VEC4),
                             irradiance=runtime.full(num, VEC4, 0.0), direct=direct,
                             unit=runtime.upload(np.ones(1, np.float32)))
    _local(runtime, scene, state, use_irradiance=False)
    _pull(runtime, state)
    return state


def prepare(runtime: Runtime, scene: DeviceScene, recoded: Recoded,
            state: SparseLightState) -> None:
    """Resolves the layout of ``recoded`` on the state's tree unless the state has it: reads
    the tree and links to the host, resolves it there and uploads it (allocates).

    Raises:
        ValueError: IV links with two links in one receiver bin (not reduced).
    """
    if state.layout is not None and state.links is recoded:
        return
    method = scene.geometry.config.method
    host = sparse_layout(tree_to_host(runtime, state.tree), recoded_to_host(runtime, recoded),
                         state.half, method)
    state.layout, state.links = upload_layout(runtime, state.tree, host, method), recoded
    if method == "iv":
        state.gathered_from = runtime.empty(state.tree.num_patches, VEC4)
        return
    state.gathered = runtime.empty(host.received.size, VEC4)
    state.antiradiance = runtime.full(host.senders.size, VEC4, 0.0)


def gather(runtime: Runtime, scene: DeviceScene, recoded: Recoded,
           state: SparseLightState) -> SparseLightState:
    """AR: G at the received bins and each patch's ``e = sum_b C_b G``; IV: each patch's
    ``d = sum C_b (L_k - L_replaced(k))`` over its winning links.

    Raises:
        ValueError: as ``prepare``.
    """
    prepare(runtime, scene, recoded, state)
    a, n, nb = state.layout.arrays, recoded.count, state.half
    if scene.geometry.config.method == "iv":
        runtime.fill(state.irradiance, 0.0)
        runtime.copy(state.gathered_from, state.exitant, state.tree.num_patches)
        runtime.launch("light", "sparse_gather_iv", n, recoded.sender, recoded.dst,
                       recoded.weight, n, a["replaced"], scene.cosine_weight, nb,
                       state.exitant, state.irradiance)
        return state
    runtime.fill(state.gathered, 0.0)
    runtime.launch("light", "sparse_gather_ar", n, recoded.sender, recoded.kind, recoded.weight,
                   n, a["link_received"], a["link_sender"], state.exitant, state.antiradiance,
                   state.gathered)
    num = state.tree.num_patches
    runtime.launch("light", "sparse_received_irradiance", num, a["received"],
                   a["patch_received"], num, nb, state.gathered, scene.cosine_weight,
                   state.irradiance)
    return state


def push(runtime: Runtime, scene: DeviceScene, tree: Tree,
         state: SparseLightState) -> SparseLightState:
    """The irradiance summed from the roots down (one value a patch, either method)."""
    levels = state.levels
    for level, room in levels.launches():
        runtime.launch("light", "push_level_ar", room, levels.parents, levels.counters, level,
                       state.tree.first_child, 1, state.irradiance)
    return state


def local(runtime: Runtime, scene: DeviceScene, tree: Tree, state: SparseLightState,
          direct: DeviceArray) -> SparseLightState:
    """At the leaves ``Lout = Le + rho (E_direct + E) / pi`` (E_direct: the state's)."""
    _local(runtime, scene, state, use_irradiance=True)
    return state


def pull(runtime: Runtime, scene: DeviceScene, tree: Tree,
         state: SparseLightState) -> SparseLightState:
    """Lout of a parent is the mean of its children's; AR relays G into Lin_prev."""
    _pull(runtime, state)
    if state.gathered is not None:
        a = state.layout.arrays
        runtime.fill(state.antiradiance, 0.0)
        runtime.launch("light", "sparse_relay", state.layout.relays, a["relay_received"],
                       a["relay_sender"], a["relay_factor"], state.layout.relays,
                       state.gathered, state.antiradiance)
    return state


def light_to_host(runtime: Runtime, state: SparseLightState, direct: DeviceArray) -> LightField:
    """Lout and Lin in the dense shape (NP, n/2, 3) and E_direct (NP, 3), widened to float64
    (the tree and links read to the host, Lin rebuilt there: ``dense_incident``)."""
    def host(values: DeviceArray | None) -> np.ndarray | None:
        return None if values is None else runtime.to_host(values)[:, :3].astype(np.float64)

    num = state.tree.num_patches
    if state.layout is None:
        incident = np.zeros((num, state.half, 3))
    else:
        incident = dense_incident(tree_to_host(runtime, state.tree), state.layout.host,
                                  recoded_to_host(runtime, state.links), host(state.gathered),
                                  host(state.gathered_from))
    exitant = host(state.exitant)
    return LightField(incident=incident, exitant=np.repeat(exitant[:, None], state.half, axis=1),
                      direct=host(direct))
