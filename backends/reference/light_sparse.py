"""Light transport in the sparse light storage (docs/spec-choices.md, "Sparse light storage"):
the same stages and the same exitant radiance as ``backends.reference.light``, with Lout and
the irradiance as one value a patch and directional values only where links need them.

AR: gather writes G at the received bins and each patch's ``e = sum_b C_b G``; push adds e down
the tree; pull relays G into Lin_prev at the bins antiradiance links read. IV: gather writes each
patch's ``d = sum C_b (L_k - L_replaced(k))`` over its winning links; push adds d down the tree.
The layout of a link set (``framework.toolkit.sparse_layout``) is resolved at its first gather
and kept in the state for the bounces after it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from backends.reference.light import diffuse, patch_faces, pull_mean, push_added
from backends.reference.recode import recoded_to_host
from backends.reference.scene import Recoded, ReferenceScene, Tree
from backends.reference.tree import tree_to_host
from framework.toolkit import RADIANCE, LightField, SparseLayout, dense_incident, sparse_layout


@dataclass(frozen=True)
class SparseLightState:
    """The sparse light of NP compact patches (host, float64).

    Attributes:
        half: front bins per patch, n/2.
        tree: the compact tree the light lives on.
        exitant: (NP, 3) Lout, the same in every bin.
        irradiance: (NP, 3) after gather each patch's own e (AR) or d (IV); after push the
            leaves' E (the transported irradiance, without E_direct).
        gathered: (R, 3) AR: G at ``layout.received``; None for IV and before the first gather.
        antiradiance: (S, 3) AR: Lin_prev at ``layout.senders`` (zero before the first pull);
            None for IV and before the first gather.
        layout: the link set's layout, None before the first gather.
        links: the Recoded links ``layout`` was made from (so a new link set gets its own).
        gathered_from: (NP, 3) the Lout the last gather read, for the host's copy of IV's Lin.
    """

    half: int
    tree: Tree
    exitant: np.ndarray
    irradiance: np.ndarray
    gathered: np.ndarray | None = None
    antiradiance: np.ndarray | None = None
    layout: SparseLayout | None = None
    links: Recoded | None = None
    gathered_from: np.ndarray | None = None


def init_light(scene: ReferenceScene, tree: Tree, direct: np.ndarray) -> SparseLightState:
    """Lout at leaves from emission and direct light ((NP, 3) ``direct``), pulled to the
    parents; no irradiance yet."""
    leaf_value = diffuse(scene, patch_faces(scene, tree), direct)
    return SparseLightState(half=scene.geometry.config.front_bins, tree=tree,
                            exitant=pull_mean(tree, leaf_value),
                            irradiance=np.zeros_like(leaf_value))


def _with_layout(scene: ReferenceScene, recoded: Recoded, state: SparseLightState
                 ) -> SparseLightState:
    if state.layout is not None and state.links is recoded:
        return state
    config = scene.geometry.config
    layout = sparse_layout(tree_to_host(state.tree), recoded_to_host(recoded),
                           config.front_bins, config.method)
    previous = np.zeros((layout.senders.size, 3)) if config.method == "ar" else None
    return replace(state, layout=layout, links=recoded, antiradiance=previous)


def _per_patch(num: int, patch: np.ndarray, value: np.ndarray) -> np.ndarray:
    """(num, 3) sums of ``value`` ((M, 3)) by ``patch`` ((M,) int64)."""
    return np.stack([np.bincount(patch, weights=value[:, c], minlength=num) for c in range(3)],
                    axis=1)


def _gather_ar(scene: ReferenceScene, recoded: Recoded, state: SparseLightState
               ) -> SparseLightState:
    layout, half = state.layout, state.layout.half
    radiance = (recoded.kind == RADIANCE)[:, None]
    sender = state.antiradiance[np.maximum(layout.link_sender, 0)]
    value = recoded.weight[:, None] * np.where(radiance, state.exitant[recoded.src // half],
                                               -sender)
    gathered = _per_patch(layout.received.size, layout.link_received, value)
    cosine = scene.geometry.bins.cosine_weight[layout.received % half]
    own = _per_patch(state.exitant.shape[0], layout.received // half, cosine[:, None] * gathered)
    return replace(state, gathered=gathered, irradiance=own, gathered_from=state.exitant)


def _gather_iv(scene: ReferenceScene, recoded: Recoded, state: SparseLightState
               ) -> SparseLightState:
    half, replaced = state.layout.half, state.layout.replaced
    value = recoded.weight[:, None] * state.exitant[recoded.src // half]
    before = np.where((replaced >= 0)[:, None], value[np.maximum(replaced, 0)], 0.0)
    cosine = scene.geometry.bins.cosine_weight[recoded.dst % half]
    change = np.where((replaced >= -1)[:, None], cosine[:, None] * (value - before), 0.0)
    own = _per_patch(state.exitant.shape[0], recoded.dst // half, change)
    return replace(state, irradiance=own, gathered_from=state.exitant)


def gather(scene: ReferenceScene, recoded: Recoded, state: SparseLightState) -> SparseLightState:
    """Each patch's own share of the transported irradiance (module docstring); AR also G."""
    state = _with_layout(scene, recoded, state)
    if scene.geometry.config.method == "iv":
        return _gather_iv(scene, recoded, state)
    return _gather_ar(scene, recoded, state)


def push(scene: ReferenceScene, tree: Tree, state: SparseLightState) -> SparseLightState:
    """The irradiance summed from the roots down (one value a patch, either method)."""
    return replace(state, irradiance=push_added(tree, state.irradiance))


def local(scene: ReferenceScene, tree: Tree, state: SparseLightState, direct: np.ndarray
          ) -> SparseLightState:
    """At the leaves ``Lout = Le + rho (E_direct + E) / pi`` ((NP, 3) ``direct``)."""
    leaves = np.flatnonzero(tree.first_child < 0)
    exitant = state.exitant.copy()
    exitant[leaves] = diffuse(scene, patch_faces(scene, tree)[leaves],
                              state.irradiance[leaves] + direct[leaves])
    return replace(state, exitant=exitant)


def pull(scene: ReferenceScene, tree: Tree, state: SparseLightState) -> SparseLightState:
    """Lout of a parent is the mean of its children's; AR relays G into Lin_prev."""
    exitant = pull_mean(tree, state.exitant)
    if scene.geometry.config.method == "iv":
        return replace(state, exitant=exitant)
    layout = state.layout
    previous = np.zeros((layout.senders.size, 3))
    np.add.at(previous, layout.relay_sender,
              layout.relay_factor[:, None] * state.gathered[layout.relay_received])
    return replace(state, exitant=exitant, antiradiance=previous)


def light_to_host(state: SparseLightState, direct: np.ndarray) -> LightField:
    """Lout and Lin in the dense shape (NP, n/2, 3) and E_direct (NP, 3), float64."""
    if state.layout is None:
        incident = np.zeros((state.exitant.shape[0], state.half, 3))
    else:
        incident = dense_incident(tree_to_host(state.tree), state.layout,
                                  recoded_to_host(state.links), state.gathered,
                                  state.gathered_from)
    return LightField(incident=incident,
                      exitant=np.repeat(state.exitant[:, None, :], state.half, axis=1),
                      direct=np.array(direct, dtype=np.float64, copy=True))
