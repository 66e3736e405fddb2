"""The reference's light stages in the configuration's storage (``LinkConfig.storage``): the
dense bins of ``backends.reference.light`` or the sparse storage of
``backends.reference.light_sparse``; the state a stage is given tells which."""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.reference import light, light_sparse
from backends.reference.scene import Recoded, ReferenceScene, Tree
from framework.toolkit import LightField


def _module(state: Any) -> Any:
    return light_sparse if isinstance(state, light_sparse.SparseLightState) else light


def init_light(scene: ReferenceScene, tree: Tree, direct: np.ndarray) -> Any:
    """The storage's initial light (``light.init_light`` or ``light_sparse.init_light``)."""
    module = light_sparse if scene.geometry.config.storage == "sparse" else light
    return module.init_light(scene, tree, direct)


def gather(scene: ReferenceScene, recoded: Recoded, state: Any) -> Any:
    """Section 5, step 1, in the state's storage."""
    return _module(state).gather(scene, recoded, state)


def push(scene: ReferenceScene, tree: Tree, state: Any) -> Any:
    """Section 5, step 2, in the state's storage."""
    return _module(state).push(scene, tree, state)


def local(scene: ReferenceScene, tree: Tree, state: Any, direct: np.ndarray) -> Any:
    """Section 5, step 3, in the state's storage."""
    return _module(state).local(scene, tree, state, direct)


def pull(scene: ReferenceScene, tree: Tree, state: Any) -> Any:
    """Section 5, step 4, in the state's storage."""
    return _module(state).pull(scene, tree, state)


def light_to_host(state: Any, direct: np.ndarray) -> LightField:
    """Host copies in the dense shape, whatever the storage."""
    return _module(state).light_to_host(state, direct)
