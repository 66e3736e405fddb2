"""A backend's light stages in either light storage (``LinkConfig.storage``), chosen by the
state each stage is given: its dense module's functions or its sparse module's, which have the
stage signatures of ``Backend`` (``init_light`` stays the backend's: it picks the storage from
``scene.geometry.config.storage``)."""

from __future__ import annotations

from types import ModuleType
from typing import Any

from framework.core.outputs import LightField


class StorageStages:
    """``gather``, ``push``, ``local``, ``pull`` and ``light_to_host`` forwarding to ``sparse``'s
    function of the same name for a state of type ``sparse_state``, else to ``dense``'s; a
    target of ``framework.core.delegate.delegate_stages``."""

    def __init__(self, dense: ModuleType, sparse: ModuleType, sparse_state: type):
        self.dense, self.sparse, self.sparse_state = dense, sparse, sparse_state
        self.__name__ = f"{dense.__name__} | {sparse.__name__}"

    def is_sparse(self, state: Any) -> bool:
        """Whether ``state`` is a sparse light state."""
        return isinstance(state, self.sparse_state)

    def _of(self, state: Any) -> ModuleType:
        return self.sparse if self.is_sparse(state) else self.dense

    def gather(self, scene: Any, recoded: Any, state: Any) -> Any:
        """Section 5, step 1, in the state's storage."""
        return self._of(state).gather(scene, recoded, state)

    def push(self, scene: Any, tree: Any, state: Any) -> Any:
        """Section 5, step 2, in the state's storage."""
        return self._of(state).push(scene, tree, state)

    def local(self, scene: Any, tree: Any, state: Any, direct: Any) -> Any:
        """Section 5, step 3, in the state's storage."""
        return self._of(state).local(scene, tree, state, direct)

    def pull(self, scene: Any, tree: Any, state: Any) -> Any:
        """Section 5, step 4, in the state's storage."""
        return self._of(state).pull(scene, tree, state)

    def light_to_host(self, state: Any, direct: Any) -> LightField:
        """Host copies in the dense shape, whatever the storage."""
        return self._of(state).light_to_host(state, direct)
