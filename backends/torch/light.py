"""Light transport in torch, float32 (ALGORITHM.md section 5): init, gather, push, local, pull.

A stage returns a new ``LightState`` but may update the tensors of its input in place (push,
local and pull do), so that a bounce allocates only the new incident light of its gather; take
``to_host`` copies to keep a state. Direct light (section 6) lives in ``direct``, rendering
(section 7) in ``render``; both are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from backends.torch.direct import direct_light
from backends.torch.linkgen import Tree
from backends.torch.recode import Recoded
from backends.torch.render import render, render_display
from backends.torch.scene import FLOAT, INDEX, TorchScene
from backends.torch.scene import gather as rows
from framework.core.outputs import RADIANCE, LightField

__all__ = [
    "Hierarchy",
    "LightState",
    "direct_light",
    "gather",
    "init_light",
    "local",
    "pull",
    "push",
    "render",
    "render_display",
    "to_host",
]


@dataclass(frozen=True)
class Hierarchy:
    """How push and pull walk the compact tree, built once per frame by ``init_light``.

    Attributes:
        face: (NP,) int64 face of every compact patch.
        leaves: (L,) int64 compact indices of the leaves.
        children: per level l = 0, 1, ... (roots first): (M_l, 4) int64 compact indices of the
            children of the M_l inner patches of level l.
        parents: per level, (M_l,) int64 those inner patches.
    """

    face: torch.Tensor
    leaves: torch.Tensor
    children: tuple[torch.Tensor, ...]
    parents: tuple[torch.Tensor, ...]


@dataclass(frozen=True)
class LightState:
    """Light per compact patch and front bin, float32 on the scene's device (NP patches,
    nb = n/2 front bins).

    Attributes:
        incident: (NP, nb, 3) Lin.
        exitant: (NP, nb, 3) Lout.
        incident_prev: (NP, nb, 3) AR: Lin of the previous bounce; None for IV.
        dmin: (NP, nb) IV: distance of the link that wrote each bin (+inf where none); None
            for AR.
        hierarchy: the tree walk of push and pull.
    """

    incident: torch.Tensor
    exitant: torch.Tensor
    incident_prev: torch.Tensor | None
    dmin: torch.Tensor | None
    hierarchy: Hierarchy


def hierarchy(scene: TorchScene, tree: Tree) -> Hierarchy:
    """The Hierarchy of ``tree`` (host reads: the number of leaves and of inner patches per
    level)."""
    inner = torch.nonzero(tree.first_child >= 0).squeeze(1)
    level = tree.level[inner]
    order = torch.argsort(level, stable=True)
    inner, level = inner[order], level[order]
    depth = int(tree.level.max()) if tree.num_patches else 0
    sizes = torch.bincount(level, minlength=depth).tolist()
    parents = tuple(torch.split(inner, sizes)) if inner.numel() else ()
    quad = torch.arange(4, dtype=INDEX, device=scene.device)
    children = tuple(tree.first_child[p].unsqueeze(1) + quad for p in parents)
    return Hierarchy(face=scene.nodes.face[tree.key],
                     leaves=torch.nonzero(tree.first_child < 0).squeeze(1),
                     children=children, parents=parents)


def _diffuse(scene: TorchScene, face: torch.Tensor, irradiance: torch.Tensor) -> torch.Tensor:
    """``Le + rho E / pi``, (M, 3) float32, for patches of ``face`` ((M,) int64) with
    irradiance ``E`` ((M, 3) float32)."""
    return scene.faces.emission[face] + scene.faces.albedo[face] * irradiance / math.pi


def _pull_mean(walk: Hierarchy, values: torch.Tensor) -> torch.Tensor:
    """Every inner patch of ``values`` ((NP, ...) float32, in place) becomes the mean of its 4
    children, from the deepest level up. Returns ``values``."""
    for parents, children in zip(reversed(walk.parents), reversed(walk.children)):
        values[parents] = values[children].mean(dim=1)
    return values


def init_light(scene: TorchScene, tree: Tree, direct: torch.Tensor) -> LightState:
    """Start of a frame: Lout at leaves from emission and direct light, pulled to the parents.

    Args:
        direct: (NP, 3) float32 E_direct (zero at inner patches).
    Returns:
        Lin = Lin_prev = 0 (AR), dmin = +inf (IV); Lout (NP, n/2, 3) equal in every bin.
    """
    walk = hierarchy(scene, tree)
    shape = (tree.num_patches, scene.front_bins, 3)
    leaf_value = _diffuse(scene, walk.face, direct)
    exitant = _pull_mean(walk, leaf_value.unsqueeze(1).expand(shape).contiguous())
    zeros = torch.zeros(shape, dtype=FLOAT, device=scene.device)
    if scene.method == "ar":
        return LightState(zeros, exitant, torch.zeros_like(zeros), None, walk)
    dmin = torch.full(shape[:2], math.inf, dtype=FLOAT, device=scene.device)
    return LightState(zeros, exitant, None, dmin, walk)


def gather(scene: TorchScene, recoded: Recoded, state: LightState) -> LightState:
    """Moves light over every link into its receiver bin (section 5, step 1).

    AR: ``Lin[dst] = sum w Lout[src]`` over RADIANCE links ``- sum w Lin_prev[src]`` over
    ANTIRADIANCE links, by ``index_add_`` (atomic adds on CUDA). IV: one link per bin,
    ``Lin[dst] = w Lout[src]``, ``dmin[dst] = dist``.
    """
    shape = state.incident.shape
    exitant = state.exitant.view(-1, 3)
    weight = recoded.weight.unsqueeze(1)
    incident = torch.zeros((shape[0] * shape[1], 3), dtype=FLOAT, device=scene.device)
    if scene.method == "iv":
        incident.index_copy_(0, recoded.dst, weight * rows(exitant, recoded.src))
        dmin = torch.full((shape[0] * shape[1],), math.inf, dtype=FLOAT, device=scene.device)
        dmin.index_copy_(0, recoded.dst, recoded.dist)
        return replace(state, incident=incident.view(shape), dmin=dmin.view(shape[:2]))
    radiance = (recoded.kind == RADIANCE).unsqueeze(1)
    source = torch.where(radiance, rows(exitant, recoded.src),
                         -rows(state.incident_prev.view(-1, 3), recoded.src))
    incident.index_add_(0, recoded.dst, weight * source)
    return replace(state, incident=incident.view(shape))


def push(scene: TorchScene, tree: Tree, state: LightState) -> LightState:
    """Incident light from parents to children, level by level from the roots down.

    AR adds the parent's Lin to each child's. IV applies the minimum-distance rule: a child bin
    takes the parent's Lin and dmin where the parent's link is shorter.
    """
    walk, incident = state.hierarchy, state.incident
    if scene.method == "ar":
        for parents, children in zip(walk.parents, walk.children):
            incident[children] += incident[parents].unsqueeze(1)
        return state
    dmin = state.dmin
    for parents, children in zip(walk.parents, walk.children):
        parent_d = dmin[parents].unsqueeze(1)
        shorter = parent_d < dmin[children]
        incident[children] = torch.where(shorter.unsqueeze(3), incident[parents].unsqueeze(1),
                                         incident[children])
        dmin[children] = torch.where(shorter, parent_d, dmin[children])
    return state


def local(scene: TorchScene, tree: Tree, state: LightState, direct: torch.Tensor) -> LightState:
    """At the leaves: ``E = sum_b C_b Lin[leaf, b]``, ``Lout = Le + rho (E_direct + E) / pi`` in
    every bin (diffuse); inner patches keep their Lout until ``pull``.

    Args:
        direct: (NP, 3) float32 E_direct.
    """
    leaves = state.hierarchy.leaves
    irradiance = torch.einsum("pbc,b->pc", state.incident[leaves], scene.cosine_weight)
    value = _diffuse(scene, state.hierarchy.face[leaves], irradiance + direct[leaves])
    state.exitant[leaves] = value.unsqueeze(1).expand(-1, scene.front_bins, -1)
    return state


def pull(scene: TorchScene, tree: Tree, state: LightState) -> LightState:
    """Leaves up: Lout of a parent is the mean of its children's; AR also pulls Lin (so a coarse
    sender's antiradiance sees all the light its area received) and keeps it as Lin_prev."""
    _pull_mean(state.hierarchy, state.exitant)
    if scene.method == "iv":
        return state
    incident = _pull_mean(state.hierarchy, state.incident)
    return replace(state, incident_prev=incident)


def _host(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().cpu().numpy().astype(np.float64)


def to_host(state: LightState, direct: torch.Tensor) -> LightField:
    """Host copies (float64) of Lin, Lout (NP, n/2, 3) and E_direct (NP, 3)."""
    return LightField(incident=_host(state.incident), exitant=_host(state.exitant),
                      direct=_host(direct))
