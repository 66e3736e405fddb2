"""A small cache of the most recently used values by key, for what a fast path keeps between
calls: capacity plans (``capacity.PlanCache``) and the light-state arrays a backend hands out
again for the same compact tree, so that a graph captured on them replays instead of being
captured anew."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class Recent(Generic[V]):
    """Values by key, the most recent ``size`` kept (least recently used dropped first).

    Attributes:
        items: the kept values, least recent first.
    """

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"a Recent cache keeps at least 1 value, got size {size}")
        self.size = size
        self.items: OrderedDict[Hashable, V] = OrderedDict()

    def get(self, key: Hashable) -> V | None:
        """The value of ``key`` (now the most recent), or None."""
        value = self.items.get(key)
        if value is not None:
            self.items.move_to_end(key)
        return value

    def put(self, key: Hashable, value: V) -> V:
        """Keeps ``value`` as the most recent under ``key``; returns it."""
        self.items[key] = value
        self.items.move_to_end(key)
        while len(self.items) > self.size:
            self.items.popitem(last=False)
        return value

    def take(self, key: Hashable, make: Callable[[], V]) -> V:
        """The value of ``key``, made by ``make()`` and kept if there is none."""
        value = self.get(key)
        return self.put(key, make()) if value is None else value

    def pop(self, key: Hashable) -> V | None:
        """Removes ``key``; its value, or None if it was not kept."""
        return self.items.pop(key, None)

    def __len__(self) -> int:
        return len(self.items)
