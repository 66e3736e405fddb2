"""Light states kept per compact tree, so that a recorded fused bounce replays on them.

``init_light`` on the same tree buffers as before (a planned link creation returns the same
ones every call; the harness's repetitions light the same result again and again) hands out the
same arrays again, as Warp's and Torch's pools do: E_direct, Lin, Lout, the second array (AR:
Lin_prev, IV: dmin) and the level lists. A fused bounce recorded on them (``fast``) then
replays instead of being recorded anew. A state is therefore valid until the next
``init_light`` on the same tree (``light_to_host`` copies to keep one).
"""

from __future__ import annotations

from backends.opencl.device_runtime import Runtime
from backends.opencl.light import LightArrays, new_arrays
from backends.opencl.scene import DeviceScene, Tree
from framework.toolkit import Recent


class StatePool:
    """``LightArrays`` by compact tree (its key buffer's handle and NP), front bins and method,
    the most recent MAX_STATES."""

    MAX_STATES = 4

    def __init__(self):
        self.arrays: Recent[LightArrays] = Recent(self.MAX_STATES)

    def take(self, runtime: Runtime, scene: DeviceScene, tree: Tree) -> LightArrays:
        """The arrays for ``tree`` (their contents what the last state on them left)."""
        key = (tree.key.buffer.int_ptr, tree.num_patches, scene.geometry.config.front_bins,
               scene.geometry.tree.depth, scene.method_iv)
        return self.arrays.take(key, lambda: new_arrays(runtime, scene, tree))
