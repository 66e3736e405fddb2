"""Light transport on OpenCL (ALGORITHM.md sections 5-6): host side of ``kernels/light.cl``.

Light per compact patch and front bin is float4 (RGB, 0) at ``p * nb + b`` (nb = n/2) on the
device. ``gather`` writes a fresh Lin (AR keeps the previous one as Lin_prev); push, local and
pull update the state's buffers in place and return the state.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
import pyopencl as cl

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.scene import DeviceScene, Recoded, Tree
from framework.toolkit import LightField

VEC4 = np.dtype((np.float32, 4))
BIN_BYTES = 16      # one float4 of light


@dataclass(frozen=True)
class Levels:
    """Inner patches (with children) of each level l = 0 .. depth - 1, one list after the
    other in ``parents`` (int32 (NP,) compact indices on the device): level l's are
    ``parents[start : start + counts[l]]``, start the counts above it, in no particular order
    within a level. The kernels read a level's count and start in ``counters`` (int32
    (2 depth) on the device, the counts first), so the lists need no buffers of their own, and
    a launch sized to a level's room (``rooms[l] >= counts[l]`` parents) serves any tree whose
    level fits it. ``counts`` is None where no one read them (a tree not counted yet: each room
    is then the tree's bound on NP)."""

    parents: DeviceArray
    counters: DeviceArray
    counts: tuple[int, ...] | None
    rooms: tuple[int, ...]

    def launches(self) -> Iterator[tuple[int, int]]:
        """(level, parents to launch for) of every level, from the roots down."""
        return iter(enumerate(self.rooms))


@dataclass(frozen=True)
class LightState:
    """Light on the device, NP patches, nb front bins.

    Attributes:
        incident, exitant: float4 (NP * nb), Lin and Lout.
        incident_prev: float4 (NP * nb), AR Lin of the previous bounce; None for IV.
        dmin: float32 (NP * nb), IV distance of the link that wrote each bin; None for AR.
        levels: the tree's inner patches per level (push and pull go level by level).
        front_bins: nb.
        num_patches: NP (the arrays may have room for more: ``light_states.StatePool``); a
            bound on it where ``counted`` is False (the tree's).
        direct: float4 (NP), the direct light init_light started from (the fused bounce's
            local step reads it).
        pair: AR, the two float4 (NP * nb) Lin buffers init_light made: a fused bounce
            gathers into the one that is not Lin_prev (``other_incident``); None for IV.
    """

    incident: DeviceArray
    exitant: DeviceArray
    incident_prev: DeviceArray | None
    dmin: DeviceArray | None
    levels: Levels
    front_bins: int
    num_patches: int
    direct: DeviceArray | None = None
    counted: bool = True
    pair: tuple[DeviceArray, DeviceArray] | None = None

    def other_incident(self) -> DeviceArray:
        """AR: the buffer of ``pair`` that Lin_prev is not (gather may write it); IV: Lin."""
        if self.pair is None:
            return self.incident
        first, second = self.pair
        return second if self.incident_prev is first else first


@dataclass(frozen=True)
class LightArrays:
    """The arrays a light state is made of, (NP * nb) float4 each unless said: ``direct``
    float4 (NP), ``incident``, ``exitant``, ``second`` (AR: Lin_prev float4, IV: dmin float32),
    ``parents`` int32 (NP) of the level lists and ``counters`` int32 (2 depth) of their
    counts (``light_states.StatePool`` hands out the same ones again)."""

    direct: DeviceArray
    incident: DeviceArray
    exitant: DeviceArray
    second: DeviceArray
    parents: DeviceArray
    counters: DeviceArray


def new_arrays(runtime: Runtime, scene: DeviceScene, tree: Tree,
               room: int | None = None) -> LightArrays:
    """Uninitialised ``LightArrays`` for ``tree``, with room for ``room`` >= NP patches
    (default NP)."""
    num = tree.num_patches if room is None else room
    bins = num * scene.geometry.config.front_bins
    depth = max(scene.geometry.tree.depth, 1)
    return LightArrays(direct=runtime.empty(num, VEC4), incident=runtime.empty(bins, VEC4),
                       exitant=runtime.empty(bins, VEC4),
                       second=runtime.empty(bins, np.float32 if scene.method_iv else VEC4),
                       parents=runtime.empty(num, np.int32),
                       counters=runtime.empty(2 * depth, np.int32))


def direct_light(runtime: Runtime, scene: DeviceScene, tree: Tree,
                 direct: DeviceArray | None = None) -> DeviceArray:
    """E_direct per compact patch, float4 (NP), written into ``direct`` (default: a new
    array); zero at inner patches."""
    direct = runtime.empty(tree.num_patches, VEC4) if direct is None else direct
    runtime.launch_per_patch("light", "direct_light", tree.num_patches, tree.key,
                             tree.first_child, tree.num_patches, tree.num_at, *scene.args,
                             scene.lights,
                             scene.geometry.lights.count, direct)
    return direct


Rooms = Callable[[tuple[int, ...]], tuple[int, ...]]


def inner_levels(runtime: Runtime, scene: DeviceScene, tree: Tree,
                 parents: DeviceArray | None = None, counters: DeviceArray | None = None,
                 rooms: Rooms | None = None) -> Levels:
    """The inner patches of every level: two launches and one host read of the depth counts
    (``issue_levels``, waited for at once)."""
    return issue_levels(runtime, scene, tree, parents, counters)(rooms)


def issue_levels(runtime: Runtime, scene: DeviceScene, tree: Tree,
                 parents: DeviceArray | None = None, counters: DeviceArray | None = None
                 ) -> Callable[[Rooms | None], Levels]:
    """``inner_levels``' launches and the read of the depth counts, enqueued and not waited
    for: the returned function waits for the counts and gives the ``Levels``, at its rooms.
    A tree whose NP is not read yet (``Tree.counted`` False) has its counts read by no one:
    each level is launched for the tree's bound on NP, and ``Levels.counts`` is None.

    ``inner_level_counts`` counts each level's inner patches, ``inner_level_write`` writes each
    at its level's start (the counts above it) plus a slot from the level's atomic cursor, and
    the counts come back in one read. The order within a level is that of the atomics, which
    does not matter: push and pull treat every parent of a level independently (each child has
    one parent), so their results do not depend on it. ``parents`` int32 (NP) and
    ``counters`` int32 (2 depth) are written if given, else made; ``rooms`` maps the counts to
    the levels' launch sizes (default: the counts).
    """
    depth, num = max(scene.geometry.tree.depth, 1), tree.num_patches
    counters = runtime.empty(2 * depth, np.int32) if counters is None else counters
    runtime.fill(counters, 0)
    parents = runtime.empty(num, np.int32) if parents is None else parents
    args = (tree.level, tree.first_child, num, tree.num_at, depth)
    runtime.launch("light", "inner_level_counts", num, *args, counters,
                   cl.LocalMemory(4 * depth))
    runtime.launch("light", "inner_level_write", num, *args, counters, parents,
                   cl.LocalMemory(8 * depth))
    if not tree.counted:
        return lambda rooms=None: Levels(parents, counters, None, (num,) * depth)
    read = runtime.read_later(counters, depth)

    def levels(rooms: Rooms | None = None) -> Levels:
        counts = tuple(int(c) for c in read())
        return Levels(parents, counters, counts, counts if rooms is None else rooms(counts))
    return levels


def patch_launch(tree: Tree, state: LightState) -> int:
    """Patches a per-patch launch of the state covers: its arrays' room where the device holds
    NP (``Tree.num_at``: the fast path), else NP."""
    return state.direct.length if tree.num_at is not None else tree.num_patches


def gather_launch(recoded: Recoded) -> int:
    """Links a gather launch covers: the recoded arrays' capacity where the device holds their
    count (``Recoded.count_at``: the fast path), else the count."""
    return recoded.src.length if recoded.count_at is not None else recoded.count


def _local(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
           direct: DeviceArray, use_incident: bool) -> None:
    runtime.launch_per_patch("light", "local_light", patch_launch(tree, state), tree.key,
                             tree.first_child, tree.num_patches, tree.num_at, scene.tree_offset,
                             scene.num_faces, scene.materials, scene.geometry.config.front_bins,
                             scene.cosine_weight, state.incident, use_incident, direct,
                             state.exitant)


def _pull(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
          pull_incident: bool) -> None:
    nb, levels = scene.geometry.config.front_bins, state.levels
    for level, room in reversed(list(levels.launches())):
        runtime.launch("light", "pull_level", room * nb, levels.parents, levels.counters, level,
                       tree.first_child, nb, state.exitant, state.incident, pull_incident)


def init_light(runtime: Runtime, scene: DeviceScene, tree: Tree, direct: DeviceArray,
               arrays: LightArrays | None = None, levels: Levels | None = None) -> LightState:
    """Start of a frame: Lout at leaves from emission and direct light, pulled to the parents;
    Lin = Lin_prev = 0 (AR), dmin = +inf (IV). The state is made of ``arrays`` (default: new
    ones) and ``levels``, the tree's level lists in ``arrays`` (default: ``inner_levels``
    now)."""
    arrays = new_arrays(runtime, scene, tree) if arrays is None else arrays
    runtime.fill(arrays.incident, 0.0)
    runtime.fill(arrays.second, np.inf if scene.method_iv else 0.0)
    previous = None if scene.method_iv else arrays.second
    state = LightState(
        incident=arrays.incident, exitant=arrays.exitant, incident_prev=previous,
        dmin=arrays.second if scene.method_iv else None,
        levels=(inner_levels(runtime, scene, tree, arrays.parents, arrays.counters)
                if levels is None else levels),
        front_bins=scene.geometry.config.front_bins, num_patches=tree.num_patches,
        direct=direct, counted=tree.counted,
        pair=None if previous is None else (arrays.incident, previous))
    _local(runtime, scene, tree, state, direct, use_incident=False)
    _pull(runtime, scene, tree, state, pull_incident=False)
    return state


def gather(runtime: Runtime, scene: DeviceScene, recoded: Recoded,
           state: LightState) -> LightState:
    """AR: Lin = sum of w Lout[src] and -w Lin_prev[src] (float atomic adds).
    IV: Lin[dst] = w Lout[src], dmin[dst] = dist (one link per bin)."""
    bins = state.exitant.length
    dmin = runtime.empty(bins, np.float32) if scene.method_iv else None
    return gather_into(runtime, scene, recoded, state, runtime.empty(bins, VEC4), dmin)


def gather_into(runtime: Runtime, scene: DeviceScene, recoded: Recoded, state: LightState,
                incident: DeviceArray, dmin: DeviceArray | None) -> LightState:
    """``gather`` writing Lin into ``incident`` (not the state's Lin_prev, which AR reads)
    and, IV, dmin into ``dmin`` (float4 and float32 (NP * nb)); nothing is allocated."""
    n, count = gather_launch(recoded), (recoded.count, recoded.count_at)
    runtime.fill(incident, 0.0)
    if scene.method_iv:
        runtime.fill(dmin, np.inf)
        runtime.launch("light", "gather_iv", n, recoded.src, recoded.dst, recoded.weight,
                       recoded.dist, *count, state.exitant, incident, dmin)
        return replace(state, incident=incident, dmin=dmin)
    runtime.launch("light", "gather_ar", n, recoded.src, recoded.dst, recoded.kind,
                   recoded.weight, *count, state.exitant, state.incident_prev, incident)
    return replace(state, incident=incident)


def push(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState) -> LightState:
    """Incident light from parents to children, level by level from the roots down."""
    nb, levels = scene.geometry.config.front_bins, state.levels
    for level, room in levels.launches():
        if scene.method_iv:
            runtime.launch("light", "push_level_iv", room * nb, levels.parents, levels.counters,
                           level, tree.first_child, nb, state.incident, state.dmin)
        else:
            runtime.launch("light", "push_level_ar", room * nb, levels.parents, levels.counters,
                           level, tree.first_child, nb, state.incident)
    return state


def local(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
          direct: DeviceArray) -> LightState:
    """At leaves: Lout = Le + rho (E_direct + sum_b C_b Lin) / pi in every bin."""
    _local(runtime, scene, tree, state, direct, use_incident=True)
    return state


def pull(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState) -> LightState:
    """Leaves up: Lout (and AR Lin) of a parent is the mean of its children; AR keeps Lin as
    Lin_prev for the next bounce."""
    _pull(runtime, scene, tree, state, pull_incident=not scene.method_iv)
    if scene.method_iv:
        return state
    return replace(state, incident_prev=state.incident)


def light_to_host(runtime: Runtime, state: LightState, direct: DeviceArray) -> LightField:
    """Lin, Lout (NP, nb, 3) and E_direct (NP, 3), float64 on the host (the first NP patches
    of arrays that may have room for more)."""
    if not state.counted:
        raise ValueError("the light of a link creation whose counts are not read yet: settle it "
                         "first (its NP is on the device only)")
    num, nb = state.num_patches, state.front_bins
    def field(array: DeviceArray) -> np.ndarray:
        return runtime.to_host(array, num * nb).reshape(num, nb, 4)[..., :3].astype(np.float64)
    return LightField(incident=field(state.incident), exitant=field(state.exitant),
                      direct=runtime.to_host(direct, num)[:, :3].astype(np.float64))
