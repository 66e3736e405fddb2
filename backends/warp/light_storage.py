"""Warp's light stages in the configuration's storage (``LinkConfig.storage``): the dense bins
of ``backends.warp.light`` or the sparse storage of ``backends.warp.light_sparse``."""

from __future__ import annotations

from typing import Any

import warp as wp

from backends.warp import light, light_sparse
from backends.warp.scene import WarpScene, WarpTree
from framework.toolkit import StorageStages

#: gather, push, local, pull and light_to_host, by the state's storage.
stages = StorageStages(light, light_sparse, light_sparse.WarpSparseLight)


def init_light(pool: light.StatePool, scene: WarpScene, tree: WarpTree, direct: wp.array) -> Any:
    """The storage's initial light (the dense state from ``pool``)."""
    if scene.geometry.config.storage == "sparse":
        return light_sparse.init_light(scene, tree, direct)
    return light.init_light(pool, scene, tree, direct)
