"""Which node runs which point next, on the driver of a cluster sweep (``harness.cluster.driver``).

Each job has candidate nodes: its one host's node, or every node of its pool (``--pool``:
hosts with the same devices share the points). A node runs at most ``capacity`` tasks at once
(its GPU count, at least 1); Ray's own accounting then keeps a CPU point alone on its node (it
asks for every CPU). A job whose node was lost after its retries moves to another node of its
pool that has not lost it yet; with none left it is lost, for ``--resume``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Generic, Hashable, TypeVar

J = TypeVar("J", bound=Hashable)


@dataclass
class Slots(Generic[J]):
    """The driver's queue of jobs and the tasks in flight per node.

    Attributes:
        candidates: job -> the node ids that may run it, in order of preference.
        capacity: node id -> how many tasks it runs at once.
    """

    candidates: dict[J, list[str]]
    capacity: dict[str, int]
    queue: deque = field(default_factory=deque)
    busy: dict[str, int] = field(default_factory=dict)
    tried: dict[J, set[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.queue.extend(self.candidates)

    def next_jobs(self) -> list[tuple[J, str]]:
        """Takes every queued job that a free node of its candidates can run now: (job, node
        id), the least busy candidate first; the others stay queued, in order."""
        placed, waiting = [], deque()
        while self.queue:
            job = self.queue.popleft()
            free = [n for n in self.candidates[job] if n not in self.tried.get(job, set())
                    and self.busy.get(n, 0) < self.capacity.get(n, 1)]
            if not free:
                waiting.append(job)
                continue
            node = min(free, key=lambda n: self.busy.get(n, 0))
            self.busy[node] = self.busy.get(node, 0) + 1
            placed.append((job, node))
        self.queue = waiting
        return placed

    def done(self, node: str) -> None:
        """A task on ``node`` ended (finished, failed or lost)."""
        self.busy[node] -= 1

    def lost(self, job: J, node: str) -> bool:
        """``job`` was lost on ``node`` after its retries: queued again for another candidate
        (True), or lost for good where every candidate has lost it (False)."""
        tried = self.tried.setdefault(job, set())
        tried.add(node)
        if any(n not in tried for n in self.candidates[job]):
            self.queue.append(job)
            return True
        return False


__all__ = ["Slots"]
