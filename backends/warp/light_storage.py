"""Warp's light stages in the configuration's storage (``LinkConfig.storage``): the dense bins
of ``backends.warp.light`` or the sparse storage of ``backends.warp.light_sparse``; the state a
stage is given tells which."""

from __future__ import annotations

from typing import Any

import warp as wp

from backends.warp import light, light_sparse
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree
from framework.toolkit import LightField


def is_sparse(state: Any) -> bool:
    """Whether ``state`` is a sparse light state."""
    return isinstance(state, light_sparse.WarpSparseLight)


def _module(state: Any) -> Any:
    return light_sparse if is_sparse(state) else light


def init_light(pool: light.StatePool, scene: WarpScene, tree: WarpTree, direct: wp.array) -> Any:
    """The storage's initial light (the dense state from ``pool``)."""
    if scene.geometry.config.storage == "sparse":
        return light_sparse.init_light(scene, tree, direct)
    return light.init_light(pool, scene, tree, direct)


def gather(scene: WarpScene, recoded: WarpRecoded, state: Any) -> Any:
    """Section 5, step 1, in the state's storage."""
    return _module(state).gather(scene, recoded, state)


def push(scene: WarpScene, tree: WarpTree, state: Any) -> Any:
    """Section 5, step 2, in the state's storage."""
    return _module(state).push(scene, tree, state)


def local(scene: WarpScene, tree: WarpTree, state: Any, direct: wp.array) -> Any:
    """Section 5, step 3, in the state's storage."""
    return _module(state).local(scene, tree, state, direct)


def pull(scene: WarpScene, tree: WarpTree, state: Any) -> Any:
    """Section 5, step 4, in the state's storage."""
    return _module(state).pull(scene, tree, state)


def light_to_host(state: Any, direct: wp.array) -> LightField:
    """Host copies in the dense shape, whatever the storage."""
    return _module(state).light_to_host(state, direct)
