"""Light transport in torch in the sparse light storage (docs/spec-choices.md, "Sparse light
storage"): the stages of ``backends.torch.light`` with Lout and the irradiance one RGB value a
patch, and AR's G and Lin_prev only at the received and sender bins, float32 on the scene's
device.

A link set's layout is resolved on the host once, at its first gather, by
``framework.toolkit.sparse_layout`` (from ``tree_to_host`` and ``recoded_to_host``: one read of
the links), and its arrays uploaded (``SparseTables``); gather, push, local and pull are then
tensor ops sized by it (gathers, ``index_add_``, the dense light's ``pull_mean``), with no host
read. AR: gather writes G and each patch's ``e = sum_b C_b G``; push adds e down the tree; pull
relays G into Lin_prev. IV: gather writes each patch's ``d = sum C_b (L_k - L_replaced(k))``
over its winning links; push adds d down the tree (``backends.reference.light_sparse``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from backends.torch.light import Hierarchy, diffuse, hierarchy, pull_mean
from backends.torch.recode import recoded_to_host
from backends.torch.scene import FLOAT, INDEX, Recoded, TorchScene, Tree, host_array
from backends.torch.scene import gather as rows
from backends.torch.tree import tree_to_host
from framework.toolkit import (LOSER, RADIANCE, CompactTree, LightField, SparseLayout,
                               dense_incident, sparse_layout)


@dataclass(frozen=True)
class SparseTables:
    """One link set's layout on the device, and its host form (for ``light_to_host``).

    Attributes:
        host: the layout's host arrays (``framework.toolkit.SparseLayout``).
        source: (NL,) int64 each link's sender patch, ``src // (n/2)``.
        receiver: (R,) int64 AR: the patch of every received bin; IV: (NL,) each link's
            receiver patch.
        cosine: (R, 1) float32 AR: C_b of every received bin; IV: (NL, 1) C_b of each link's
            bin where the link carries light, 0 for a LOSER.
        link_received: (NL,) int64 AR: each link's slot in G; None for IV.
        link_sender: (NL,) int64 AR: each link's slot in Lin_prev, 0 for a RADIANCE link;
            None for IV or where no link is ANTIRADIANCE.
        radiance: (NL, 1) bool AR: RADIANCE links; None for IV.
        relay_received, relay_sender: (P,) int64 AR: the pull's relay slots; None for IV.
        relay_factor: (P, 1) float32 AR: the relay's factors; None for IV.
        replaced: (NL,) int64 IV: the link each link replaces, 0 where none; None for AR.
        has_replaced: (NL, 1) float32 IV: 1 where a link replaces another, else 0.
    """

    host: SparseLayout
    source: torch.Tensor
    receiver: torch.Tensor
    cosine: torch.Tensor
    link_received: torch.Tensor | None = None
    link_sender: torch.Tensor | None = None
    radiance: torch.Tensor | None = None
    relay_received: torch.Tensor | None = None
    relay_sender: torch.Tensor | None = None
    relay_factor: torch.Tensor | None = None
    replaced: torch.Tensor | None = None
    has_replaced: torch.Tensor | None = None


@dataclass(frozen=True)
class TorchSparseLight:
    """The sparse light of NP compact patches, float32 on the scene's device.

    Attributes:
        half: front bins per patch, n/2.
        tree: the compact tree the light lives on; host_tree: its host copy.
        walk: push's and pull's walk of the tree (unpadded: every patch once a level).
        patch_exitant: (NP, 3) Lout, the same in every bin.
        irradiance: (NP, 3) after gather each patch's e (AR) or d (IV); after push the
            leaves' E (the transported irradiance, without E_direct).
        direct: (NP, 3) E_direct, for the fused bounce's local step.
        gathered, antiradiance: AR (R, 3) G and (S, 3) Lin_prev (zero before the first pull);
            None for IV and before the first gather.
        tables: the last gather's link set's layout; links: those links.
        gathered_from: (NP, 3) IV: the Lout the last gather read (for the host's Lin);
            None for AR and before the first gather.
    """

    half: int
    tree: Tree
    host_tree: CompactTree
    walk: Hierarchy
    patch_exitant: torch.Tensor
    irradiance: torch.Tensor
    direct: torch.Tensor
    gathered: torch.Tensor | None = None
    antiradiance: torch.Tensor | None = None
    tables: SparseTables | None = None
    links: Recoded | None = None
    gathered_from: torch.Tensor | None = None

    @property
    def exitant(self) -> torch.Tensor:
        """(NP, n/2, 3) float32 Lout in every front bin, a view of ``patch_exitant`` (what the
        render reads: the dense state's shape)."""
        return self.patch_exitant.unsqueeze(1).expand(-1, self.half, -1)


def init_light(scene: TorchScene, tree: Tree, direct: torch.Tensor) -> TorchSparseLight:
    """Lout at leaves from emission and direct light, pulled to the parents; no irradiance
    yet. Reads the tree to the host (the layouts of its link sets are resolved there).

    Args:
        direct: (C, 3) float32 E_direct, C >= NP (the first NP rows are the patches').
    """
    num = tree.num_patches
    walk = hierarchy(scene, tree)
    direct = direct[:num]
    exitant = pull_mean(walk, diffuse(scene, walk.face, direct).contiguous())
    return TorchSparseLight(half=scene.front_bins, tree=tree, host_tree=tree_to_host(tree),
                            walk=walk, patch_exitant=exitant,
                            irradiance=torch.zeros_like(exitant), direct=direct)


def _upload(values: np.ndarray, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(values), device=device).to(dtype)


def layout_tables(scene: TorchScene, host_tree: CompactTree, recoded: Recoded) -> SparseTables:
    """The layout of ``recoded`` on the tree (``framework.toolkit.sparse_layout`` on the host),
    uploaded.

    Raises:
        ValueError: IV links with two links in one receiver bin (not reduced).
    """
    config, device, half = scene.geometry.config, scene.device, scene.front_bins
    host = sparse_layout(host_tree, recoded_to_host(recoded), half, config.method)
    source = recoded.src // half
    if config.method == "iv":
        keeps = _upload(host.replaced != LOSER, FLOAT, device)
        cosine = rows(scene.cosine_weight, recoded.dst % half) * keeps
        replaced = _upload(host.replaced, INDEX, device)
        return SparseTables(host, source, recoded.dst // half, cosine.unsqueeze(1),
                            replaced=replaced.clamp(min=0),
                            has_replaced=(replaced >= 0).to(FLOAT).unsqueeze(1))
    received = _upload(host.received, INDEX, device)
    link_sender = None
    if host.senders.size:
        link_sender = _upload(np.maximum(host.link_sender, 0), INDEX, device)
    return SparseTables(host, source, received // half,
                        rows(scene.cosine_weight, received % half).unsqueeze(1),
                        link_received=_upload(host.link_received, INDEX, device),
                        link_sender=link_sender,
                        radiance=(recoded.kind == RADIANCE).unsqueeze(1),
                        relay_received=_upload(host.relay_received, INDEX, device),
                        relay_sender=_upload(host.relay_sender, INDEX, device),
                        relay_factor=_upload(host.relay_factor, FLOAT, device).unsqueeze(1))


def _with_tables(scene: TorchScene, recoded: Recoded, state: TorchSparseLight
                 ) -> TorchSparseLight:
    """``state`` with the layout of ``recoded`` (resolved once per link set); AR's G and
    Lin_prev sized to it, Lin_prev zero."""
    if state.tables is not None and state.links is recoded:
        return state
    tables = layout_tables(scene, state.host_tree, recoded)
    if scene.method == "iv":
        return replace(state, tables=tables, links=recoded,
                       gathered_from=torch.empty_like(state.patch_exitant))
    new = state.patch_exitant.new_zeros
    return replace(state, tables=tables, links=recoded,
                   gathered=new((tables.host.received.size, 3)),
                   antiradiance=new((tables.host.senders.size, 3)))


def _gather_ar(scene: TorchScene, recoded: Recoded, state: TorchSparseLight
               ) -> TorchSparseLight:
    t = state.tables
    value = rows(state.patch_exitant, t.source)
    if t.link_sender is not None:
        value = torch.where(t.radiance, value, -rows(state.antiradiance, t.link_sender))
    gathered = state.gathered.zero_()
    gathered.index_add_(0, t.link_received, recoded.weight.unsqueeze(1) * value)
    irradiance = state.irradiance.zero_()
    irradiance.index_add_(0, t.receiver, t.cosine * gathered)
    return state


def _gather_iv(scene: TorchScene, recoded: Recoded, state: TorchSparseLight
               ) -> TorchSparseLight:
    t = state.tables
    value = recoded.weight.unsqueeze(1) * rows(state.patch_exitant, t.source)
    change = t.cosine * (value - t.has_replaced * rows(value, t.replaced))
    irradiance = state.irradiance.zero_()
    irradiance.index_add_(0, t.receiver, change)
    state.gathered_from.copy_(state.patch_exitant)
    return state


def gather(scene: TorchScene, recoded: Recoded, state: TorchSparseLight) -> TorchSparseLight:
    """Each patch's own share of the transported irradiance (module docstring); AR also G.
    Updates the state's irradiance (and G) in place."""
    state = _with_tables(scene, recoded, state)
    if scene.method == "iv":
        return _gather_iv(scene, recoded, state)
    return _gather_ar(scene, recoded, state)


def push(scene: TorchScene, tree: Tree, state: TorchSparseLight) -> TorchSparseLight:
    """The irradiance summed from the roots down, one value a patch (either method), in
    place: each level's children add their parent's."""
    irradiance = state.irradiance
    for parents, children in zip(state.walk.parents, state.walk.children):
        parent = rows(irradiance, parents)
        irradiance.index_add_(0, children.reshape(-1), parent.repeat_interleave(4, dim=0))
    return state


def local(scene: TorchScene, tree: Tree, state: TorchSparseLight, direct: torch.Tensor
          ) -> TorchSparseLight:
    """At the leaves ``Lout = Le + rho (E_direct + E) / pi`` in place.

    Args:
        direct: (C, 3) float32 E_direct, C >= NP.
    """
    leaves = state.walk.leaves
    value = diffuse(scene, rows(state.walk.face, leaves),
                    rows(state.irradiance, leaves) + rows(direct, leaves))
    state.patch_exitant.index_copy_(0, leaves, value)
    return state


def pull(scene: TorchScene, tree: Tree, state: TorchSparseLight) -> TorchSparseLight:
    """Lout of a parent is the mean of its children's (in place); AR relays G into
    Lin_prev, ``Lin_prev[s] = sum factor G[r]`` over the relay."""
    pull_mean(state.walk, state.patch_exitant)
    if state.gathered is None:
        return state
    t = state.tables
    previous = state.antiradiance.zero_()
    previous.index_add_(0, t.relay_sender, t.relay_factor * rows(state.gathered,
                                                                 t.relay_received))
    return state


def light_to_host(state: TorchSparseLight, direct: torch.Tensor) -> LightField:
    """Lout and Lin in the dense shape (NP, n/2, 3) and E_direct (NP, 3), widened to float64
    (Lin rebuilt on the host: ``framework.toolkit.dense_incident``)."""
    num = state.host_tree.num_patches
    exitant = host_array(state.patch_exitant, np.float64)
    if state.tables is None:
        incident = np.zeros((num, state.half, 3))
    else:
        gathered = None if state.gathered is None else host_array(state.gathered, np.float64)
        source = None if state.gathered is not None \
            else host_array(state.gathered_from, np.float64)
        incident = dense_incident(state.host_tree, state.tables.host,
                                  recoded_to_host(state.links), gathered, source)
    return LightField(incident=incident, exitant=np.repeat(exitant[:, None], state.half, axis=1),
                      direct=host_array(direct[:num], np.float64))
