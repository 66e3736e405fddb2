"""The reference's light stages in the configuration's storage (``LinkConfig.storage``): the
dense bins of ``backends.reference.light`` or the sparse storage of
``backends.reference.light_sparse``."""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.reference import light, light_sparse
from backends.reference.scene import ReferenceScene, Tree
from framework.toolkit import StorageStages

#: gather, push, local, pull and light_to_host, by the state's storage.
stages = StorageStages(light, light_sparse, light_sparse.SparseLightState)


def init_light(scene: ReferenceScene, tree: Tree, direct: np.ndarray) -> Any:
    """The storage's initial light (``light.init_light`` or ``light_sparse.init_light``)."""
    module = light_sparse if scene.geometry.config.storage == "sparse" else light
    return module.init_light(scene, tree, direct)
