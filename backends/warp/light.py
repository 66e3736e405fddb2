"""Light transport stages on Warp (ALGORITHM.md sections 5-6).

The light state is updated in place on the device (a stage returns the state it was given);
arrays are flat over (patch, front bin), C * n/2 entries of vec3 (RGB, float32), C >= NP. Push
and pull run one launch per tree level over that level's inner patches (``LevelList``, sorted
by ``init_light``; AR's pull of Lout and Lin in one); gather uses atomics (AR) or plain writes
(IV, one link per bin).
``direct_light`` and ``init_light`` take their arrays from the backend's ``StatePool``, their
leading argument, and replay their launches from the pool's graphs on CUDA (``device_graphs``): the
frames of a moving scene meet the same arrays, so each captures once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp.device_graphs import Graphs, arrays_key
from backends.warp.kernels import levels as kv
from backends.warp.kernels import light as kl
from backends.warp.kernels import per_patch
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree, read_int
from framework.toolkit import LightField, Recent, Room


@dataclass
class LevelList:
    """The inner patches of a compact tree sorted by level (``kernels.levels``), on the device.

    Attributes:
        inner: (C // 4 + 1,) int32 compact indices, level by level (a tree of NP patches has
            (NP - roots) / 4 inner ones).
        starts, counts: (depth,) int32 each level's first slot in ``inner`` and its length.
        cursor: (depth,) int32 scratch of the scatter.
        bounds: per level, the most inner patches it can have (faces deep enough times 4^l,
            at most ``inner``'s length): a push or pull of the level launches that many
            patches' bins.
    """

    inner: wp.array
    starts: wp.array
    counts: wp.array
    cursor: wp.array
    bounds: tuple[int, ...]


@dataclass
class WarpLight:
    """Light per compact patch and front bin, on the device.

    Attributes:
        incident, exitant: (C * n/2,) vec3 Lin, Lout, the first NP * n/2 entries valid.
        previous: (C * n/2,) vec3 AR Lin_prev; None for IV.
        dmin: (C * n/2,) float32 IV distance of the link that wrote each bin; None for AR.
        num_patches: NP of the tree the state was last taken for (None where it was taken
            before NP was read: ``count`` holds it); half: n/2.
        capacity: C >= NP, the patch slots of the arrays.
        count: (1,) int32 NP on the device (the tree's ``count``), read by the kernels.
        direct: (C,) vec3 E_direct the state was initialised with (the fused bounce gets no
            E_direct argument).
        levels: the tree's inner patches by level, which push and pull walk.
    """

    incident: wp.array
    exitant: wp.array
    previous: wp.array | None
    dmin: wp.array | None
    num_patches: int | None
    half: int
    capacity: int
    levels: LevelList
    count: wp.array | None = None
    direct: wp.array | None = None

    def graph_key(self) -> tuple:
        """The addresses and lengths of the state's arrays (E_direct and NP included), its
        capacity, n/2 and the levels' launch bounds."""
        levels = self.levels
        return (*arrays_key(self.incident, self.exitant, self.previous, self.dmin, self.direct,
                            self.count, levels.inner, levels.starts, levels.counts,
                            levels.cursor), self.capacity, self.half, levels.bounds)


def _is_iv(scene: WarpScene) -> bool:
    return scene.geometry.config.method == "iv"


class StatePool:
    """Light state arrays kept per compact tree array (its key array, n/2, method), the most
    recent MAX_STATES, with room for the tree's NP (``framework.flow.pool_capacity``, grown from the
    first: launches past NP cost next to nothing): a frame's ``init_light`` on the same tree arrays
    reuses them while NP fits (a moving scene's plan returns the same tree arrays every frame,
    with another NP), so a graph of the fused bounce captured on them is replayed instead of
    captured again. A state is therefore valid until the next ``init_light`` on the same tree
    arrays. ``graphs`` keeps the direct and initial light's graphs on those arrays."""

    MAX_STATES = 4

    def __init__(self):
        self.room = Room(self.MAX_STATES, grow_first=True)
        self.states: Recent[WarpLight] = Recent(self.MAX_STATES)
        self.directs: Recent[wp.array] = Recent(self.MAX_STATES)
        self.graphs = Graphs(2 * self.MAX_STATES)

    def _capacity(self, scene: WarpScene, tree: WarpTree) -> tuple[tuple, int]:
        """The key of ``tree``'s arrays (their address and the TREE layout, which the level
        lists' bounds come from: another layout's tree may be allocated at a freed address)
        and their patch slots C >= NP."""
        layout = scene.geometry.tree
        key = (str(scene.device), tree.key.ptr, layout.offset.tobytes(), layout.levels.tobytes())
        return key, self.room.capacity(key, tree.slots())

    def direct(self, scene: WarpScene, tree: WarpTree) -> wp.array:
        """The (C,) vec3 E_direct array for ``tree`` (its first NP entries to be written)."""
        key, capacity = self._capacity(scene, tree)
        return self.directs.take((*key, capacity), lambda: wp.empty(
            capacity, dtype=wp.vec3, device=scene.device))

    def take(self, scene: WarpScene, tree: WarpTree, direct: wp.array) -> WarpLight:
        """A state for ``tree`` and ``direct``, its arrays as the last state on them left them
        (``init_light`` writes them in full)."""
        iv = _is_iv(scene)
        key, capacity = self._capacity(scene, tree)
        state = self.states.take((*key, capacity, scene.data.half, iv),
                                 lambda: _new_state(scene, capacity, iv))
        state.num_patches, state.count = tree.size, tree.count
        state.direct = direct
        return state


def _new_state(scene: WarpScene, capacity: int, iv: bool) -> WarpLight:
    """Uninitialised arrays of a light state of ``capacity`` patch slots."""
    half, device = scene.data.half, scene.device
    size = capacity * half

    def vec3() -> wp.array:
        return wp.empty(size, dtype=wp.vec3, device=device)

    return WarpLight(incident=vec3(), exitant=vec3(), previous=None if iv else vec3(),
                     dmin=wp.empty(size, dtype=wp.float32, device=device) if iv else None,
                     num_patches=0, half=half, capacity=capacity,
                     levels=new_levels(scene, capacity))


def new_levels(scene: WarpScene, capacity: int) -> LevelList:
    """An empty LevelList for states of ``capacity`` patch slots of ``scene``'s TREE layout."""
    layout, device = scene.geometry.tree, scene.device
    room = capacity // 4 + 1
    bounds = tuple(min(int((layout.levels > l).sum()) * 4 ** l, room)
                   for l in range(layout.depth))
    depth = max(layout.depth, 1)

    def per_level() -> wp.array:
        return wp.zeros(depth, dtype=wp.int32, device=device)

    return LevelList(inner=wp.zeros(room, dtype=wp.int32, device=device), starts=per_level(),
                     counts=per_level(), cursor=per_level(), bounds=bounds)


def sort_levels(scene: WarpScene, tree: WarpTree, levels: LevelList, count: wp.array,
                capacity: int) -> None:
    """Fills ``levels`` with ``tree``'s inner patches, NP read from ``count`` ((1,) int32) on
    the device (three launches over ``capacity`` >= NP patch slots, no host read)."""
    device = scene.device
    inputs = [tree.level, tree.first_child, count]
    levels.counts.zero_()
    wp.launch(kv.level_count_kernel, dim=capacity, device=device,
              inputs=[*inputs, levels.counts])
    wp.launch(kv.level_start_kernel, dim=1, device=device,
              inputs=[levels.counts, levels.starts, levels.cursor])
    wp.launch(kv.level_scatter_kernel, dim=capacity, device=device,
              inputs=[*inputs, levels.cursor, levels.inner])


def direct_light(pool: StatePool, scene: WarpScene, tree: WarpTree) -> wp.array:
    """E_direct per compact patch, (C,) vec3 on the device (array from ``pool``, the first NP
    entries written); zero at inner patches. Launched over C, NP read on the device (on CUDA
    from a graph of ``pool``)."""
    direct = pool.direct(scene, tree)

    def issue() -> None:
        _per_patch(per_patch.direct_light_kernel, scene, direct.shape[0],
                   [scene.data, scene.lights, tree.key, tree.first_child, tree.count, direct])

    key = ("direct", scene.graph_key(), tree.graph_key(), *arrays_key(direct))
    pool.graphs.run(scene.device, key, issue)
    return direct


def _leaf_exitant(scene: WarpScene, tree: WarpTree, state: WarpLight, direct: wp.array,
                  use_incident: bool) -> None:
    keep_previous = use_incident and state.previous is not None
    _per_patch(per_patch.leaf_exitant_kernel, scene, state.capacity,
               [scene.data, tree.key, tree.first_child, scene.albedo, scene.emission, direct,
                state.incident, int(use_incident), state.exitant,
                state.previous if keep_previous else state.exitant, int(keep_previous),
                state.count])


def _per_patch(kernel, scene: WarpScene, patches: int, inputs: list) -> None:
    """Launches a ``per_patch`` kernel with one block for each of ``patches`` patches."""
    device = wp.get_device(scene.device)
    lanes = per_patch.patch_lanes(device)
    wp.launch(kernel, dim=patches * lanes, block_dim=lanes, device=device, inputs=inputs)


def _by_level(kernel, scene: WarpScene, tree: WarpTree, state: WarpLight, order,
              arrays: list) -> None:
    """One launch of a ``kernels.levels`` kernel per level in ``order``, over the level's
    bound on inner patches times n/2 bins."""
    levels = state.levels
    for level in order:
        wp.launch(kernel, dim=levels.bounds[level] * state.half, device=scene.device,
                  inputs=[levels.inner, levels.starts, levels.counts, level, tree.first_child,
                          state.half, *arrays])


def _deepest_first(scene: WarpScene) -> range:
    return range(scene.geometry.tree.depth - 1, -1, -1)


def init_light(pool: StatePool, scene: WarpScene, tree: WarpTree,
               direct: wp.array) -> WarpLight:
    """Lout at leaves from emission and E_direct (every bin), pulled to the parents (so every
    entry is written); Lin = Lin_prev = 0, IV dmin = +inf. The arrays come from ``pool``, the
    launches on CUDA from a graph of ``pool``."""
    state = pool.take(scene, tree, direct)

    def issue() -> None:
        sort_levels(scene, tree, state.levels, state.count, state.capacity)
        state.incident.zero_()
        if state.dmin is not None:
            state.dmin.fill_(np.inf)
        else:
            state.previous.zero_()
        _leaf_exitant(scene, tree, state, direct, use_incident=False)
        _by_level(kv.pull_kernel, scene, tree, state, _deepest_first(scene), [state.exitant])

    key = ("init", scene.graph_key(), tree.graph_key(), state.graph_key())
    pool.graphs.run(scene.device, key, issue)
    return state


def gather(scene: WarpScene, recoded: WarpRecoded, state: WarpLight) -> WarpLight:
    """AR: Lin = sum w Lout[src] - sum w Lin_prev[src], by atomics, or per receiver bin where
    the links are sorted by it (``recoded.ends``, the segmented gather). IV: Lin[dst] =
    w Lout[src], dmin[dst] = dist; bins without a link hold 0 and +inf."""
    n = recoded.launch_dim()
    if _is_iv(scene):
        state.incident.zero_()
        state.dmin.fill_(np.inf)
        wp.launch(kl.gather_iv_kernel, dim=n, device=scene.device,
                  inputs=[recoded.src, recoded.dst, recoded.weight, recoded.dist, recoded.count,
                          state.exitant, state.incident, state.dmin])
    elif recoded.ends is not None:
        wp.launch(kl.gather_ar_segments_kernel, dim=recoded.ends.shape[0], device=scene.device,
                  inputs=[recoded.src, recoded.kind, recoded.weight, recoded.ends, state.count,
                          state.half, state.exitant, state.previous, state.incident])
    else:
        state.incident.zero_()
        wp.launch(kl.gather_ar_kernel, dim=n, device=scene.device,
                  inputs=[recoded.src, recoded.dst, recoded.kind, recoded.weight, recoded.count,
                          state.exitant, state.previous, state.incident])
    return state


def push(scene: WarpScene, tree: WarpTree, state: WarpLight) -> WarpLight:
    """Roots down, one launch per level of inner patches: AR adds a parent's Lin to its
    children's; IV gives them the parent's Lin and dmin where its link is strictly shorter."""
    roots_down = range(scene.geometry.tree.depth)
    if _is_iv(scene):
        _by_level(kv.push_iv_kernel, scene, tree, state, roots_down, [state.incident, state.dmin])
    else:
        _by_level(kv.push_ar_kernel, scene, tree, state, roots_down, [state.incident])
    return state


def local(scene: WarpScene, tree: WarpTree, state: WarpLight, direct: wp.array) -> WarpLight:
    """At leaves: Lout = Le + rho (E_direct + sum_b C_b Lin) / pi in every bin; AR also keeps
    the leaves' Lin as Lin_prev (pull keeps the inner patches')."""
    _leaf_exitant(scene, tree, state, direct, use_incident=True)
    return state


def pull(scene: WarpScene, tree: WarpTree, state: WarpLight) -> WarpLight:
    """Leaves up: Lout (AR also Lin) of a parent is the mean of its children, one launch per
    level; AR pulls both in the same launch and keeps the inner patches' Lin as Lin_prev
    (``local`` kept the leaves'), so Lin_prev = Lin everywhere without a copy."""
    if _is_iv(scene):
        _by_level(kv.pull_kernel, scene, tree, state, _deepest_first(scene), [state.exitant])
    else:
        _by_level(kv.pull_ar_kernel, scene, tree, state, _deepest_first(scene),
                  [state.exitant, state.incident, state.previous])
    return state


def light_to_host(state: WarpLight, direct: wp.array) -> LightField:
    """Lin, Lout (NP, n/2, 3) and E_direct (NP, 3), widened to float64."""
    n = state.num_patches if state.num_patches is not None else read_int(state.count)
    shape = (n, state.half, 3)

    def host(values: wp.array, rows: int) -> np.ndarray:
        return values.numpy()[:rows].astype(np.float64)

    return LightField(incident=host(state.incident, n * state.half).reshape(shape),
                      exitant=host(state.exitant, n * state.half).reshape(shape),
                      direct=host(direct, n).reshape(-1, 3))
