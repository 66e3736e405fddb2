"""Torch's light stages in the configuration's storage (``LinkConfig.storage``): the dense bins
of ``backends.torch.light`` or the sparse storage of ``backends.torch.light_sparse``, and the
fused bounce of either."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from backends.torch import light, light_sparse
from backends.torch.scene import Recoded, TorchScene, Tree
from framework.toolkit import StorageStages, run_bounce

#: gather, push, local, pull and light_to_host, by the state's storage.
stages = StorageStages(light, light_sparse, light_sparse.TorchSparseLight)


def init_light(pool: light.StatePool, scene: TorchScene, tree: Tree,
               direct: torch.Tensor) -> Any:
    """The storage's initial light (the dense state from ``pool``; the sparse one its own)."""
    if scene.geometry.config.storage == "sparse":
        return light_sparse.init_light(scene, tree, direct)
    return light.init_light(pool, scene, tree, direct)


class StorageBounce:
    """``f(scene, tree, recoded, light) -> light``, the fused bounce in the state's storage:
    ``dense`` (``fast.FusedBounce``: reused buffers, CUDA graphs) for a dense state; for a
    sparse one the four sparse stages run in order, never captured (the layout of a new link
    set is resolved on the host at its first gather)."""

    def __init__(self, dense: Callable[..., Any]):
        self.dense = dense

    def __call__(self, scene: TorchScene, tree: Tree, recoded: Recoded, state: Any) -> Any:
        if stages.is_sparse(state):
            return run_bounce(SparseBounce(scene, tree, recoded), state)
        return self.dense(scene, tree, recoded, state)


@dataclass(frozen=True)
class SparseBounce:
    """The bounce steps of the sparse storage on one scene, tree and recoded links."""

    scene: TorchScene
    tree: Tree
    recoded: Recoded

    def gather(self, state: light_sparse.TorchSparseLight) -> light_sparse.TorchSparseLight:
        return light_sparse.gather(self.scene, self.recoded, state)

    def push(self, state: light_sparse.TorchSparseLight) -> light_sparse.TorchSparseLight:
        return light_sparse.push(self.scene, self.tree, state)

    def local(self, state: light_sparse.TorchSparseLight) -> light_sparse.TorchSparseLight:
        return light_sparse.local(self.scene, self.tree, state, state.direct)

    def pull(self, state: light_sparse.TorchSparseLight) -> light_sparse.TorchSparseLight:
        return light_sparse.pull(self.scene, self.tree, state)
