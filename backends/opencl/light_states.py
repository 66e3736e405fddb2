"""Light states kept per compact tree, so that a recorded fused bounce replays on them.

``init_light`` on the same tree buffers as before (a planned link creation returns the same
ones every call; the harness's repetitions light the same result again and again) hands out the
same arrays again, as Warp's and Torch's pools do: E_direct, Lin, Lout, the second array (AR:
Lin_prev, IV: dmin) and the level lists. A fused bounce recorded on them (``fast``) then
replays instead of being recorded anew. A state is therefore valid until the next
``init_light`` on the same tree (``light_to_host`` copies to keep one).

The arrays have room for the tree's NP and the level lists' launches room for each level's
inner patches (``framework.flow.pool_capacity.Room``), so that a moving scene, whose plan
returns the same tree buffers every frame with another NP, meets the same arrays and launch
sizes while its sizes fit: the kernels read NP and the levels' counts on the device
(``Tree.num_at``, ``Levels.counters``), and a bounce recorded on one frame replays on the next.
On a GPU the first room is grown too (work-items past a count return at once); on a CPU it is
the sizes themselves, so a static scene pays for no padding.

The level lists' counts are read to the host (their rooms are chosen there). ``issue_levels``
enqueues the lists and that read before the direct light's kernel, and ``levels`` waits for
them in ``init_light``: the read then waits for two small launches, not for the direct light,
and the host goes on enqueuing the frame while the device computes it.
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable

from backends.opencl.device_runtime import Runtime
from backends.opencl.light import LightArrays, Levels, Rooms, issue_levels, new_arrays
from backends.opencl.scene import DeviceScene, Tree
from framework.toolkit import Recent, Room


class StatePool:
    """``LightArrays`` by compact tree (its key buffer's handle and the TREE layout), patch
    room, front bins and method, the most recent MAX_STATES; and the rooms of their levels."""

    MAX_STATES = 4

    def __init__(self, grow_first: bool = False):
        self.arrays: Recent[LightArrays] = Recent(self.MAX_STATES)
        self.patches = Room(self.MAX_STATES, grow_first=grow_first)
        self.levels = Room(self.MAX_STATES, grow_first=grow_first)
        self.pending: tuple[Callable[[], Tree | None], Callable[[Rooms | None], Levels]] = (
            lambda: None, lambda rooms: None)

    @staticmethod
    def tree_key(scene: DeviceScene, tree: Tree) -> tuple:
        """What a tree's arrays are kept by: its key buffer and the TREE layout (another
        layout's tree may be allocated at a freed address), n/2 and the method."""
        layout = scene.geometry.tree
        return (tree.key.buffer.int_ptr, layout.offset.tobytes(), layout.depth,
                scene.geometry.config.front_bins, scene.method_iv)

    def take(self, runtime: Runtime, scene: DeviceScene, tree: Tree) -> LightArrays:
        """The arrays for ``tree``, with room for at least its NP patches (their contents
        what the last state on them left)."""
        key = self.tree_key(scene, tree)
        room = self.patches.capacity(key, tree.num_patches)
        return self.arrays.take((*key, room), lambda: new_arrays(runtime, scene, tree, room))

    def issue_levels(self, runtime: Runtime, scene: DeviceScene, tree: Tree) -> None:
        """Enqueues ``tree``'s level lists in its arrays and the read of their counts
        (``light.issue_levels``), for ``tree_levels`` to wait for."""
        arrays = self.take(runtime, scene, tree)
        self.pending = (weakref.ref(tree),
                        issue_levels(runtime, scene, tree, arrays.parents, arrays.counters))

    def tree_levels(self, runtime: Runtime, scene: DeviceScene, tree: Tree) -> Levels:
        """``tree``'s level lists at the pool's rooms: those ``issue_levels`` enqueued for
        this tree object, else enqueued now."""
        issued_for, levels = self.pending
        self.pending = (lambda: None, lambda rooms: None)
        if issued_for() is not tree:
            arrays = self.take(runtime, scene, tree)
            levels = issue_levels(runtime, scene, tree, arrays.parents, arrays.counters)
        return levels(functools.partial(self.level_rooms, scene, tree))

    def level_rooms(self, scene: DeviceScene, tree: Tree,
                    counts: tuple[int, ...]) -> tuple[int, ...]:
        """Launch sizes for levels of ``counts`` inner patches on ``tree`` (each at least its
        count)."""
        return self.levels.capacities(self.tree_key(scene, tree), counts)
