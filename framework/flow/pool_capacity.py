"""Room for sizes that vary from call to call: the capacities a backend keeps for arrays it hands
out again (light states, tree walks), so that a graph captured on them is replayed while the
sizes fit instead of being captured anew.

A key is first given exactly the room its sizes need: a static scene pays for no padding. Once
a kept capacity is outgrown (or left far too large), the sizes vary, and the new room is grown
as a plan's capacities are (``capacity.grow``), so that later frames fit it too. A backend for
which padding costs next to nothing (threads past a count that return at once) grows the first
room too (``grow_first``), and so captures a moving scene's graphs once.
"""

from __future__ import annotations

from collections.abc import Hashable

from framework.flow.capacity import grow
from framework.flow.lru_cache import Recent


def fits(capacity: int, size: int) -> bool:
    """Whether ``capacity`` slots serve ``size``: enough, and not more than twice the room a
    grown capacity would give."""
    return size <= capacity <= 2 * grow(size)


class Room:
    """Capacities by key, the most recent ``keys`` kept.

    ``capacities(key, sizes)`` returns the kept capacities while every size fits its own;
    otherwise new ones: the sizes themselves the first time a key is seen (grown with
    ``grow_first``), grown sizes after that (also when the number of sizes changed).
    """

    def __init__(self, keys: int = 8, grow_first: bool = False):
        self.kept: Recent[tuple[int, ...]] = Recent(keys)
        self.grow_first = grow_first

    def capacities(self, key: Hashable, sizes: tuple[int, ...]) -> tuple[int, ...]:
        kept = self.kept.get(key)
        if kept is not None and len(kept) == len(sizes) and all(map(fits, kept, sizes)):
            return kept
        exact = kept is None and not self.grow_first
        new = sizes if exact else tuple(grow(size) for size in sizes)
        return self.kept.put(key, new)

    def capacity(self, key: Hashable, size: int) -> int:
        """``capacities`` of one size."""
        return self.capacities(key, (size,))[0]
