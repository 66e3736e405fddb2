"""OpenCL's light stages in the configuration's storage (``LinkConfig.storage``): the dense bins
of ``backends.opencl.light`` or the sparse storage of ``backends.opencl.light_sparse``, chosen
by the state's type (``framework.toolkit.StorageStages``), each with the runtime first. Render
reads a sparse state's Lout with one stored bin a patch, a dense state's with n/2.

The fused bounce (``StageGroup.BOUNCE``) of a sparse state is its four stages run back to back
as one call (the layout resolved at the first, as the staged gather does), not recorded: a
sparse state's layout buffers are new with every link set, and a frame's bounces would meet a
recording's key at most three times (``fast.FusedBounce.DIRECT_USES`` runs two directly
first). A dense state goes to the backend's recorded ``fast.FusedBounce``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from backends.opencl import light, light_sparse
from backends.opencl import render as opencl_render
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.light_states import StatePool
from backends.opencl.scene import DeviceScene, Recoded, Tree
from framework.toolkit import (Camera, LightField, RenderOptions, StageGroup, StorageStages,
                               run_bounce)

#: gather, push, local, pull and light_to_host, by the state's storage.
stages = StorageStages(light, light_sparse, light_sparse.SparseLightState)


def _of(state: Any) -> ModuleType:
    return stages.sparse if stages.is_sparse(state) else stages.dense


def is_sparse(scene: DeviceScene) -> bool:
    """Whether ``scene``'s configuration asks for the sparse light storage."""
    return scene.geometry.config.storage == "sparse"


def direct_light(runtime: Runtime, pool: StatePool, scene: DeviceScene,
                 tree: Tree) -> DeviceArray:
    """E_direct float4 (NP): into the dense state's pooled array (``pool``), or a new one for
    the sparse storage (which takes no dense arrays). For the dense state the level lists of
    ``init_light`` are enqueued first (``StatePool.issue_levels``)."""
    if is_sparse(scene):
        return light.direct_light(runtime, scene, tree)
    direct = pool.take(runtime, scene, tree).direct
    pool.issue_levels(runtime, scene, tree)   # init light's level lists, read meanwhile
    return light.direct_light(runtime, scene, tree, direct)


def init_light(runtime: Runtime, pool: StatePool, scene: DeviceScene, tree: Tree,
               direct: DeviceArray) -> Any:
    """The storage's initial light (the dense state on ``pool``'s arrays)."""
    if is_sparse(scene):
        return light_sparse.init_light(runtime, scene, tree, direct)
    return light.init_light(runtime, scene, tree, direct, pool.take(runtime, scene, tree),
                            pool.tree_levels(runtime, scene, tree))


def gather(runtime: Runtime, scene: DeviceScene, recoded: Recoded, state: Any) -> Any:
    """Section 5, step 1, in the state's storage."""
    return _of(state).gather(runtime, scene, recoded, state)


def push(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any) -> Any:
    """Section 5, step 2, in the state's storage."""
    return _of(state).push(runtime, scene, tree, state)


def local(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any,
          direct: DeviceArray) -> Any:
    """Section 5, step 3, in the state's storage."""
    return _of(state).local(runtime, scene, tree, state, direct)


def pull(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any) -> Any:
    """Section 5, step 4, in the state's storage."""
    return _of(state).pull(runtime, scene, tree, state)


def light_to_host(runtime: Runtime, state: Any, direct: DeviceArray) -> LightField:
    """Host copies in the dense shape, whatever the storage."""
    return _of(state).light_to_host(runtime, state, direct)


def render(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any, camera: Camera,
           options: RenderOptions) -> np.ndarray:
    """``render.render`` of either storage (a sparse state's Lout read as one bin a patch)."""
    return opencl_render.render(runtime, scene, tree, state, camera, options, _bins(state))


def render_display(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any,
                   camera: Camera, options: RenderOptions, exposure: float = 1.0) -> np.ndarray:
    """``render.render_display`` of either storage (as ``render``)."""
    return opencl_render.render_display(runtime, scene, tree, state, camera, options, exposure,
                                        _bins(state))


def issue_display(runtime: Runtime, scene: DeviceScene, tree: Tree, state: Any, camera: Camera,
                  options: RenderOptions, exposure: float = 1.0) -> Callable[..., np.ndarray]:
    """``render.issue_display`` of either storage (as ``render``)."""
    return opencl_render.issue_display(runtime, scene, tree, state, camera, options, exposure,
                                       _bins(state))


def _bins(state: Any) -> int | None:
    """The stored bins a patch of ``state``'s Lout: 1 for a sparse state, else None (n/2)."""
    return 1 if stages.is_sparse(state) else None


@dataclass(frozen=True)
class SparseBounce:
    """The bounce steps (``BOUNCE_STEPS``) of a sparse state on one scene, tree and recoded
    links."""

    runtime: Runtime
    scene: DeviceScene
    tree: Tree
    recoded: Recoded

    def gather(self, state: light_sparse.SparseLightState) -> light_sparse.SparseLightState:
        return light_sparse.gather(self.runtime, self.scene, self.recoded, state)

    def push(self, state: light_sparse.SparseLightState) -> light_sparse.SparseLightState:
        return light_sparse.push(self.runtime, self.scene, self.tree, state)

    def local(self, state: light_sparse.SparseLightState) -> light_sparse.SparseLightState:
        return light_sparse.local(self.runtime, self.scene, self.tree, state, state.direct)

    def pull(self, state: light_sparse.SparseLightState) -> light_sparse.SparseLightState:
        return light_sparse.pull(self.runtime, self.scene, self.tree, state)


class EitherBounce:
    """``f(scene, tree, recoded, light) -> light``: a sparse state's bounce steps run back to
    back (``SparseBounce``, module docstring), a dense state's ``dense`` fused bounce."""

    def __init__(self, runtime: Runtime, dense: Callable[..., Any]):
        self.runtime, self.dense = runtime, dense

    @property
    def uses(self) -> Any:
        """The dense bounce's counts of direct runs, recordings and replays
        (``fast.FusedBounce.uses``)."""
        return self.dense.uses

    def __call__(self, scene: DeviceScene, tree: Tree, recoded: Recoded, state: Any) -> Any:
        if not stages.is_sparse(state):
            return self.dense(scene, tree, recoded, state)
        return run_bounce(SparseBounce(self.runtime, scene, tree, recoded), state)


def with_sparse_bounce(paths: dict[StageGroup, Callable[..., Any]], runtime: Runtime
                       ) -> dict[StageGroup, Callable[..., Any]]:
    """``paths`` (``fast.fused_paths``) with the bounce taking either storage
    (``EitherBounce``)."""
    return {**paths, StageGroup.BOUNCE: EitherBounce(runtime, paths[StageGroup.BOUNCE])}
