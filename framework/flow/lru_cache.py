"""A small cache of the most recently used values by key, for what a fast path keeps between
calls: capacity plans (``capacity.PlanCache``) and the light-state arrays a backend hands out
again for the same compact tree, so that a graph captured on them replays instead of being
captured anew; and ``PerRest``, what device posing keeps of the rest scene it animates."""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, Generic, TypeVar

from framework.flow import frame_trace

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
        if value is None:
            frame_trace.creating(f"a new value of a cache ({key!r:.60})")
            return self.put(key, make())
        return value

    def pop(self, key: Hashable) -> V | None:
        """Removes ``key``; its value, or None if it was not kept."""
        return self.items.pop(key, None)

    def __len__(self) -> int:
        return len(self.items)


class PerRest(Generic[V]):
    """The value a backend made for the most recent rest scene and pose-table layout (device
    posing: its rest arrays on the device; a run animates one scene), made anew when either
    changes. The rest geometry is compared by identity and held weakly."""

    def __init__(self):
        self.value: V | None = None
        self._rest: weakref.ref | None = None
        self._layout: Hashable = None

    def take(self, rest: Any, layout: Hashable, make: Callable[[], V]) -> V:
        """The value for ``rest`` (a SceneGeometry) and ``layout`` (``PoseTable.layout()``):
        the kept one, else ``make()``'s, kept."""
        if (self.value is None or self._rest is None or self._rest() is not rest
                or self._layout != layout):
            frame_trace.creating("the arrays of a new rest scene")
            self.value = make()
            self._rest, self._layout = weakref.ref(rest), layout
        return self.value
