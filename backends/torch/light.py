"""Light transport in torch, float32 (ALGORITHM.md section 5): the light states and their pool,
init, gather, push, local, pull, and host copies (direct light, section 6, is ``light_direct``).

A transport stage returns a new ``LightState`` but may update the tensors of its input in place
(push, local and pull do), so that a bounce allocates only the new incident light of its gather;
take ``light_to_host`` copies to keep a state.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch

from backends.torch import device_graphs, kernels, light_walk
from backends.torch.kernels.light import (gather_ar_kernel, local_kernel, pull_kernel,
                                          push_ar_kernel)
from backends.torch.device_graphs import Graphs, addresses
from backends.torch.scene import (FLOAT, INDEX, PlannedTree, Recoded, TorchScene, Tree,
                                  host_array, slots_below)
from backends.torch.scene import gather as rows
from framework.toolkit import RADIANCE, LightField, Recent, Room

@dataclass(frozen=True)
class Hierarchy:
    """How push and pull walk the compact tree, built once per frame by ``init_light``.

    The pool pads every list to its room (``StatePool.walk``) by repeating its first entry: a
    repeated patch computes and writes the same values as the first, so padding changes
    nothing, and the tensors keep their shapes while a moving scene's sizes fit.

    Attributes:
        face: (C,) int64 face of every compact patch (rows past NP: the first patch's).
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
    """Light per compact patch and front bin, float32 on the scene's device: C >= NP rows
    (the pool's room for the tree, ``StatePool``), the first NP valid; nb = n/2 front bins.

    Attributes:
        incident: (C, nb, 3) Lin.
        exitant: (C, nb, 3) Lout.
        incident_prev: (C, nb, 3) AR: Lin of the previous bounce; None for IV.
        dmin: (C, nb) IV: distance of the link that wrote each bin (+inf where none); None
            for AR.
        hierarchy: the tree walk of push and pull.
        direct: (C, 3) E_direct, for the fused bounce's local step.
        num_patches: NP.
    """

    incident: torch.Tensor
    exitant: torch.Tensor
    incident_prev: torch.Tensor | None
    dmin: torch.Tensor | None
    hierarchy: Hierarchy
    direct: torch.Tensor
    num_patches: int


class StatePool:
    """Light arrays, E_direct and tree walks kept per compact tree (its key tensor's address),
    the most recent MAX_STATES, with room for the tree's sizes (``framework.flow.pool_capacity``: NP
    rows, and the leaves and inner patches of every level, grown from the first: with an exact
    first room, the dynamic box's third frame outgrew it and captured every graph on the arrays
    again, its worst frame on an H200 22.5 ms against 2.8 ms grown (an unarchived pair of runs;
    see the backend's README)). A frame's ``init_light`` on the same tree tensors (a planned link
    creation returns the same ones every frame) hands out the same arrays again (zeroed) and
    refreshes the walk in place while its sizes fit, so a CUDA graph of the fused bounce
    captured on them replays instead of being captured anew, as do the graphs of direct and
    initial light the pool keeps (``graphs``). A state is therefore valid until the next
    ``init_light`` on the same tree (take ``light_to_host`` copies to keep one).

    Without ``padded`` (the CPU, where no graph is captured and a padded slot costs what a real
    one does), the room is always the sizes themselves: arrays are kept while the sizes repeat.
    Padded walks repeat their first entries, and push, pull and the kernels past NP do the
    same work again or none: padding changes no value.
    """

    MAX_STATES = 4

    def __init__(self, padded: bool = True):
        self.room = Room(2 * self.MAX_STATES, grow_first=True) if padded else None
        self.states: Recent[tuple] = Recent(self.MAX_STATES)
        self.directs: Recent[torch.Tensor] = Recent(self.MAX_STATES)
        self.walks: Recent[Hierarchy] = Recent(self.MAX_STATES)
        self.last: tuple[Callable[[], Tree | None], tuple | None] = (lambda: None, None)
        self.graphs = Graphs(2 * self.MAX_STATES)  # direct and init light on CUDA, per state
        self.walk_graphs = Graphs(self.MAX_STATES)  # the walks of planned trees on CUDA

    def _fitted(self, scene: TorchScene, tree: Tree) -> tuple[tuple, Hierarchy]:
        """The key of ``tree``'s arrays (their rows C >= NP last) and its walk, padded to the
        room for its sizes (NP, the leaves, the inner patches of each level: all grown at once
        when one is outgrown) in the kept walk's tensors where that room is unchanged. Made
        once for a tree object (direct light and init light of one frame share it)."""
        last_tree, last = self.last
        if last_tree() is tree:
            return last
        tree_key = (str(scene.device), tree.key.data_ptr())
        on_device = self.room is not None and tree.planned is not None
        fresh = None if on_device else hierarchy(scene, tree)
        sizes = (tree.num_patches, *(tree.walk_sizes if on_device else light_walk.sizes(fresh)))
        rows, *room = sizes if self.room is None else self.room.capacities(tree_key, sizes)
        key, room = (*tree_key, rows), tuple(room)
        kept = self.walks.get((*key, *room))
        if on_device:
            kept = kept or self.walks.put((*key, *room),
                                          light_walk.empty(Hierarchy, rows, room, scene.device))
            self._fill(scene, tree.planned, kept)
        elif kept is None:
            kept = self.walks.put((*key, *room), light_walk.padded(fresh, rows, room))
        else:
            for old, new in zip(light_walk.tensors(kept),
                                light_walk.tensors(light_walk.padded(fresh, rows, room))):
                old.copy_(new)
        self.last = (weakref.ref(tree), (key, kept))
        return key, kept

    def _fill(self, scene: TorchScene, planned: PlannedTree, walk: Hierarchy) -> None:
        """``light_walk.fill_planned`` into ``walk``, replayed from ``walk_graphs`` on CUDA."""
        run = functools.partial(light_walk.fill_planned, walk, planned, scene.nodes.face)
        if not device_graphs.captures_on(scene.device):
            run()
            return
        read = [planned.key, planned.level, planned.first_child, planned.status, scene.nodes.face]
        self.walk_graphs.run(("walk", addresses(light_walk.tensors(walk)), addresses(read)),
                             scene.device, run)

    def direct(self, scene: TorchScene, tree: Tree) -> torch.Tensor:
        """The (C, 3) float32 E_direct tensor for ``tree`` (contents to be written in full)."""
        key, _ = self._fitted(scene, tree)
        return self.directs.take(key, lambda: torch.empty((key[-1], 3), dtype=FLOAT,
                                                          device=scene.device))

    def walk(self, scene: TorchScene, tree: Tree) -> Hierarchy:
        """``hierarchy(scene, tree)`` padded to the room for its sizes (``_fitted``)."""
        return self._fitted(scene, tree)[1]

    def take(self, scene: TorchScene, tree: Tree, direct: torch.Tensor) -> LightState:
        """A state for ``tree``: Lin = Lin_prev = 0 (AR), dmin = +inf (IV); Lout to be written
        in full by ``init_light``."""
        key, walk = self._fitted(scene, tree)
        shape = (key[-1], scene.front_bins, 3)
        incident, exitant, second = self.states.take(
            (*key, scene.front_bins, scene.method), lambda: _light_arrays(scene, shape))
        incident.zero_()
        num = tree.num_patches
        if scene.method == "ar":
            return LightState(incident, exitant, second.zero_(), None, walk, direct, num)
        return LightState(incident, exitant, None, second.fill_(math.inf), walk, direct, num)


def _light_arrays(scene: TorchScene, shape: tuple[int, int, int]) -> tuple[torch.Tensor, ...]:
    """Lin, Lout and Lin_prev (AR, (C, nb, 3)) or dmin (IV, (C, nb)), uninitialised."""
    second = shape if scene.method == "ar" else shape[:2]
    return tuple(torch.empty(s, dtype=FLOAT, device=scene.device) for s in (shape, shape, second))


def walk_counts(level: torch.Tensor, first_child: torch.Tensor, valid: torch.Tensor,
                depth: int) -> torch.Tensor:
    """What a tree walk's shapes need, counted on the device (no host read): (depth + 1,)
    int64, the leaves, then the inner patches of each level 0..depth - 1, among the compact
    slots where ``valid``. level, first_child: (P,) int64 of P compact slots; valid: (P,) bool;
    depth: the deepest level of the TREE layout (an inner patch lies above it)."""
    slot = torch.where(first_child >= 0, level + 1, 0)
    slot = torch.where(valid, slot, depth + 1)   # a spare entry for the invalid slots
    counts = torch.zeros(depth + 2, dtype=INDEX, device=level.device)
    return counts.index_add_(0, slot, torch.ones_like(slot))[:-1]


def walk_sizes(counts: list[int]) -> tuple[int, ...]:
    """``Tree.walk_sizes`` from the host's ``walk_counts``: the leaves, then the inner patches
    of every level down to the deepest that has any."""
    inner = counts[1:]
    while inner and inner[-1] == 0:
        inner = inner[:-1]
    return (counts[0], *inner)


def hierarchy(scene: TorchScene, tree: Tree) -> Hierarchy:
    """The Hierarchy of ``tree``. Its shapes come from ``tree.walk_sizes`` where the tree has
    them (no host read), else from one read of ``walk_counts``. Inner patches are ordered by
    level, then by compact index, and the leaves by compact index (one stable sort)."""
    sizes = tree.walk_sizes
    if sizes is None:
        depth = scene.geometry.tree.depth
        valid = torch.ones_like(tree.level, dtype=torch.bool)
        sizes = walk_sizes(walk_counts(tree.level, tree.first_child, valid, depth).tolist())
    leaves, levels = sizes[0], list(sizes[1:])
    inner = tree.num_patches - leaves
    rank = torch.where(tree.first_child >= 0, tree.level, len(levels))
    order = torch.argsort(rank, stable=True)
    parents = tuple(torch.split(order[:inner], levels)) if inner else ()
    quad = torch.arange(4, dtype=INDEX, device=scene.device)
    children = tuple(rows(tree.first_child, p).unsqueeze(1) + quad for p in parents)
    return Hierarchy(face=rows(scene.nodes.face, tree.key), leaves=order[inner:],
                     children=children, parents=parents)


def diffuse(scene: TorchScene, face: torch.Tensor, irradiance: torch.Tensor) -> torch.Tensor:
    """``Le + rho E / pi``, (M, 3) float32, for patches of ``face`` ((M,) int64) with
    irradiance ``E`` ((M, 3) float32)."""
    return scene.faces.emission[face] + scene.faces.albedo[face] * irradiance / math.pi


def _take(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``values[index]`` for an int64 index of any shape, by ``index_select`` (on the CPU
    several times faster than advanced indexing of (C, nb, 3) light)."""
    picked = torch.index_select(values, 0, index.reshape(-1))
    return picked.view(*index.shape, *values.shape[1:])


def _put(values: torch.Tensor, index: torch.Tensor, new: torch.Tensor) -> None:
    """``values[index] = new`` in place, by ``index_copy_`` (``new``: index.shape + rows)."""
    values.index_copy_(0, index.reshape(-1), new.reshape(-1, *values.shape[1:]))


def pull_mean(walk: Hierarchy, values: torch.Tensor,
               second: torch.Tensor | None = None) -> torch.Tensor:
    """Every inner patch of ``values`` ((C, ...) float32, in place), and of ``second`` (of the
    same shape) where given, becomes the mean of its 4 children, from the deepest level up:
    one Triton launch per level where ``kernels.enabled``. Returns ``values``."""
    if kernels.enabled(values.device):
        row = math.prod(values.shape[1:])
        for parents, children in zip(reversed(walk.parents), reversed(walk.children)):
            kernels.launch(pull_kernel, parents.shape[0] * row, values,
                           values if second is None else second, parents, children,
                           parents.shape[0], row, PAIR=second is not None)
        return values
    for array in (values,) if second is None else (values, second):
        for parents, children in zip(reversed(walk.parents), reversed(walk.children)):
            _put(array, parents, _take(array, children).mean(dim=1))
    return values


def init_light(pool: StatePool, scene: TorchScene, tree: Tree,
               direct: torch.Tensor) -> LightState:
    """Start of a frame: Lout at leaves from emission and direct light, pulled to the parents,
    in ``pool``'s arrays for ``tree``.

    Args:
        direct: (C, 3) float32 E_direct (zero at inner patches).
    Returns:
        Lin = Lin_prev = 0 (AR), dmin = +inf (IV); Lout (C, n/2, 3) equal in every bin.
    """
    state = pool.take(scene, tree, direct)
    run = functools.partial(_init_exitant, scene, state)
    if not device_graphs.captures_on(scene.device):
        run()
    else:
        pool.graphs.run(init_key(scene, state), scene.device, run)
    return state


def _init_exitant(scene: TorchScene, state: LightState) -> None:
    leaf_value = diffuse(scene, state.hierarchy.face, state.direct)
    state.exitant.copy_(leaf_value.unsqueeze(1).expand(state.exitant.shape))
    pull_mean(state.hierarchy, state.exitant)


def init_key(scene: TorchScene, state: LightState) -> tuple:
    """Everything ``init_light``'s graph reads and writes: (device, the address and shape of
    the faces' emission and albedo, the walk's tensors, E_direct and Lout)."""
    walk = state.hierarchy
    return ("init", str(scene.device), addresses(
        [scene.faces.emission, scene.faces.albedo, walk.face, *walk.parents, *walk.children,
         state.direct, state.exitant]))


def gather_into(scene: TorchScene, recoded: Recoded, state: LightState, incident: torch.Tensor,
                dmin: torch.Tensor | None, count: torch.Tensor | None = None) -> LightState:
    """Moves light over every link into its receiver bin (section 5, step 1), writing the new
    Lin into ``incident`` ((C, nb, 3) float32, not the state's Lin_prev) and IV's distances
    into ``dmin`` ((C, nb) float32).

    AR: ``Lin[dst] = sum w Lout[src]`` over RADIANCE links ``- sum w Lin_prev[src]`` over
    ANTIRADIANCE links, by ``index_add_`` (atomic adds on CUDA), or one Triton launch where
    ``kernels.enabled``; given ``count`` (0-dim int64, a plan's slots), only the links below it
    add (the kernel skips the others, the eager code adds them with weight 0). IV: one link per
    bin, ``Lin[dst] = w Lout[src]``, ``dmin[dst] = dist``.
    """
    exitant = state.exitant.view(-1, 3)
    weight = recoded.weight.unsqueeze(1)
    flat = incident.view(-1, 3)
    flat.zero_()
    if scene.method == "iv":
        flat.index_copy_(0, recoded.dst, weight * rows(exitant, recoded.src))
        dmin.fill_(math.inf)
        dmin.view(-1).index_copy_(0, recoded.dst, recoded.dist)
        return replace(state, incident=incident, dmin=dmin)
    if kernels.enabled(scene.device):
        links = recoded.weight.shape[0]
        kernels.launch(gather_ar_kernel, links, recoded.src, recoded.dst, recoded.kind,
                       recoded.weight, recoded.weight if count is None else count, links,
                       exitant, state.incident_prev.view(-1, 3), flat,
                       HAS_COUNT=count is not None)
        return replace(state, incident=incident)
    if count is not None:
        valid = slots_below(recoded.weight.shape[0], count, recoded.weight.device)
        weight = torch.where(valid, recoded.weight, 0.0).unsqueeze(1)
    radiance = (recoded.kind == RADIANCE).unsqueeze(1)
    source = torch.where(radiance, rows(exitant, recoded.src),
                         -rows(state.incident_prev.view(-1, 3), recoded.src))
    flat.index_add_(0, recoded.dst, weight * source)
    return replace(state, incident=incident)


def gather(scene: TorchScene, recoded: Recoded, state: LightState) -> LightState:
    """``gather_into`` new tensors (the stage)."""
    dmin = None if state.dmin is None else torch.empty_like(state.dmin)
    return gather_into(scene, recoded, state, torch.empty_like(state.incident), dmin)


def push(scene: TorchScene, tree: Tree, state: LightState) -> LightState:
    """Incident light from parents to children, level by level from the roots down.

    AR adds the parent's Lin to each child's. IV applies the minimum-distance rule: a child bin
    takes the parent's Lin and dmin where the parent's link is shorter.
    """
    walk, incident = state.hierarchy, state.incident
    if scene.method == "ar" and kernels.enabled(scene.device):
        row = math.prod(incident.shape[1:])
        for parents, children in zip(walk.parents, walk.children):
            kernels.launch(push_ar_kernel, parents.shape[0] * row, incident, parents, children,
                           parents.shape[0], row)
        return state
    if scene.method == "ar":
        for parents, children in zip(walk.parents, walk.children):
            _put(incident, children, _take(incident, children)
                 + _take(incident, parents).unsqueeze(1))
        return state
    dmin = state.dmin
    for parents, children in zip(walk.parents, walk.children):
        parent_d, child_d = _take(dmin, parents).unsqueeze(1), _take(dmin, children)
        shorter = parent_d < child_d
        _put(incident, children, torch.where(shorter.unsqueeze(3),
                                             _take(incident, parents).unsqueeze(1),
                                             _take(incident, children)))
        _put(dmin, children, torch.where(shorter, parent_d, child_d))
    return state


def local(scene: TorchScene, tree: Tree, state: LightState, direct: torch.Tensor) -> LightState:
    """At the leaves: ``E = sum_b C_b Lin[leaf, b]``, ``Lout = Le + rho (E_direct + E) / pi`` in
    every bin (diffuse); inner patches keep their Lout until ``pull``.

    Args:
        direct: (C, 3) float32 E_direct.
    """
    leaves = state.hierarchy.leaves
    if kernels.enabled(scene.device):
        kernels.launch(local_kernel, leaves.shape[0], leaves, leaves.shape[0],
                       state.hierarchy.face, state.incident, direct, scene.cosine_weight,
                       scene.faces.emission, scene.faces.albedo, state.exitant,
                       scene.front_bins)
        return state
    irradiance = torch.einsum("pbc,b->pc", _take(state.incident, leaves), scene.cosine_weight)
    value = diffuse(scene, _take(state.hierarchy.face, leaves),
                     irradiance + _take(direct, leaves))
    _put(state.exitant, leaves, value.unsqueeze(1).expand(-1, scene.front_bins, -1))
    return state


def pull(scene: TorchScene, tree: Tree, state: LightState) -> LightState:
    """Leaves up: Lout of a parent is the mean of its children's; AR also pulls Lin (so a coarse
    sender's antiradiance sees all the light its area received) and keeps it as Lin_prev."""
    if scene.method == "iv":
        pull_mean(state.hierarchy, state.exitant)
        return state
    pull_mean(state.hierarchy, state.exitant, state.incident)
    return replace(state, incident_prev=state.incident)


def light_to_host(state: LightState, direct: torch.Tensor) -> LightField:
    """Host copies (float64) of Lin, Lout (NP, n/2, 3) and E_direct (NP, 3)."""
    rows = slice(0, state.num_patches)
    return LightField(incident=host_array(state.incident[rows], np.float64),
                      exitant=host_array(state.exitant[rows], np.float64),
                      direct=host_array(direct[rows], np.float64))
