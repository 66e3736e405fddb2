"""Capacity planning for fast paths that run without host reads: observe, plan, replay, rebuild.

A fast path with device-side counts launches every kernel at a size fixed in advance. Those sizes
come from a staged run of the same scene layout and configuration (``observe_*``: the
framework's own flow, with a host read per round) grown by ``GROWTH`` and ``SLACK``
(``plan_capacities``). A backend records its launches against such a plan, once (on CUDA: one
graph); each later call replays it and reads back one small ``ReplayStatus``. If a capacity
overflowed (or the queue was not empty after the planned rounds), ``PlannedPath`` records a plan
``REGROWTH`` times larger with one more round (``regrown``) and replays that at once: a moving
scene that outgrows its plan costs one recording, not a staged run with a host read per round.
Should that overflow too, it repeats the staged run, which is exact, and plans anew from what it
saw. Every backend's fast path uses this
module; it only supplies how a plan is built and replayed (``PlannedRefinement.build``,
``PlannedLinkCreation.build``).
"""

from __future__ import annotations

import abc
import itertools
from collections import OrderedDict
from collections.abc import Callable, Hashable
import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

from framework.core.geometry import SceneGeometry
from framework.core.stages import Backend
from framework.flow.pipeline import chunked_roots, create_links, refine_links, untimed
from framework.flow.roots import root_chunks
from framework.flow.lru_cache import Recent

GROWTH = 1.5
REGROWTH = 2.0
SLACK = 256
TAIL_FRACTION = 0.1
MAX_PLANS = 8


def grow(size: int, growth: float = GROWTH) -> int:
    """Capacity planned for an observed size."""
    return int(size * growth) + SLACK


def round_capacities(lengths: list[int] | tuple[int, ...],
                     growth: float = GROWTH) -> tuple[int, ...]:
    """Launch sizes of the refinement rounds planned from the observed queue lengths.

    Round 0 is the root pairs (fixed; ``plan_capacities`` narrows it to the root links that
    survive the face-level cull). Every later round gets its length grown, but no less
    than TAIL_FRACTION of the largest round (plus SLACK), and one more round of that size
    follows. The last rounds of a moving scene are small and vary by several times from frame
    to frame (a block nearing a wall adds a level); the floor absorbs that. It costs threads
    that exit at once, not memory: the queues are two buffers of the largest capacity.
    """
    floor = int(max(lengths[1:], default=0) * TAIL_FRACTION) + SLACK
    return (lengths[0], *(max(grow(n, growth), floor) for n in lengths[1:]), floor)


@dataclass(frozen=True)
class Sizes:
    """Sizes observed in a staged run (host ints).

    Attributes:
        rounds: queue length of each refinement round, the root links first.
        links: final links after refinement.
        patches: NP of the compact tree (0: not observed).
        pushed: final links after each push-down round.
        kept: IV: links kept by the reduction (0 for AR).
        chunks: (start, count) of each chunk of the root round (``roots.root_chunks``); empty
            where the backend's root round is one queue of ``initial_links``. ``rounds`` is
            then the most any chunk queued in each round, the largest chunk's pairs first.
        roots: the most root links any chunk materialised (its pairs that the root oracle
            does not cull); -1: not observed (round 0 then holds every pair).
    """

    rounds: tuple[int, ...]
    links: int
    patches: int = 0
    pushed: tuple[int, ...] = ()
    kept: int = 0
    chunks: tuple[tuple[int, int], ...] = ()
    roots: int = -1


@dataclass(frozen=True)
class CapacityPlan:
    """Launch sizes and buffer slots a fast path records its kernels with.

    Attributes:
        rounds: launch size of each refinement round's queue; children beyond the last round
            raise the overflow flag. Round 0: the slots of a chunk's root links, the pairs the
            root oracle does not cull (compacted in pair order by the ``root`` step; more
            raise the overflow flag), at most the largest chunk's pairs.
        links: slots of the final link list.
        pushed: link slots after each push-down round.
        patches: NP bound (at most the TREE size): slots of per-patch arrays such as IV's
            minimum per receiver bin.
        kept: IV: slots of the reduced links.
        chunks: (start, count) of each chunk of root pairs, each refined through ``rounds``
            before the next (round 0's slots: the largest chunk); empty: one queue of
            ``initial_links``.
    """

    rounds: tuple[int, ...]
    links: int
    pushed: tuple[int, ...] = ()
    patches: int = 0
    kept: int = 0
    chunks: tuple[tuple[int, int], ...] = ()


def root_slots(observed: int, pairs: int, growth: float = GROWTH) -> int:
    """Round 0's slots for ``observed`` root links (grown by ``growth`` and SLACK), no more
    than the ``pairs`` a chunk covers (every pair surviving the cull)."""
    return min(grow(observed, growth), pairs)


def plan_capacities(sizes: Sizes, tree_size: int, growth: float = GROWTH) -> CapacityPlan:
    """The plan for the observed ``sizes``: each grown by ``growth`` and SLACK (the patches no
    more than the TREE size; with root chunks, round 0 the chunks' root links, no more than the
    largest chunk's pairs; without, every pair: the one queue is made once)."""
    rounds = round_capacities(sizes.rounds, growth)
    if sizes.chunks and sizes.roots >= 0:
        rounds = (root_slots(sizes.roots, rounds[0], growth), *rounds[1:])
    return CapacityPlan(rounds=rounds,
                        links=grow(sizes.links, growth),
                        pushed=tuple(grow(n, growth) for n in sizes.pushed),
                        patches=min(grow(sizes.patches, growth), tree_size),
                        kept=grow(sizes.kept, growth), chunks=sizes.chunks)


def regrown(plan: CapacityPlan, tree_size: int, factor: float = REGROWTH) -> CapacityPlan:
    """The plan to record after ``plan`` overflowed: every capacity ``factor`` times larger
    (plus SLACK), one more round of the last round's new size, the patches at most T; round 0,
    the root links, at most the largest chunk's pairs (it stays where there are no chunks:
    every root link was made at once)."""
    first = plan.rounds[0]
    if plan.chunks:
        first = root_slots(first, max(count for _, count in plan.chunks), factor)
    rounds = (first, *(grow(n, factor) for n in plan.rounds[1:]),
              grow(plan.rounds[-1], factor))
    return CapacityPlan(rounds=rounds, links=grow(plan.links, factor),
                        pushed=tuple(grow(n, factor) for n in plan.pushed),
                        patches=min(grow(plan.patches, factor), tree_size),
                        kept=grow(plan.kept, factor), chunks=plan.chunks)


@dataclass(frozen=True)
class ReplayStatus:
    """What one replay reports in a single small read: the overflow flag and the lengths."""

    overflow: bool
    links: int
    rounds: int
    patches: int = 0
    recoded: int = 0

    @classmethod
    def from_words(cls, words: Any) -> ReplayStatus:
        """The status from its STATUS_WORDS integers as a plan wrote them on the device, in
        field order (overflow as 0 or 1): a host list, tuple or array."""
        values = [int(v) for v in words]
        if len(values) != STATUS_WORDS:
            raise ValueError(f"a replay status has {STATUS_WORDS} words, got {len(values)}")
        return cls(bool(values[0]), *values[1:])


STATUS_WORDS = len(dataclasses.fields(ReplayStatus))  # int32 words a plan's status buffer holds


class Plan(Protocol):
    """A backend's recorded launches for one CapacityPlan (buffers and, on CUDA, a graph).

    Attributes:
        capacities: the CapacityPlan it was recorded for.
    """

    capacities: CapacityPlan

    def replay(self, scene: Any) -> ReplayStatus:
        """Refreshes the scene's arrays in the plan, runs it, reads its status."""

    def result(self, status: ReplayStatus) -> tuple:
        """What the fast path returns after a replay that did not overflow."""


def observe_refinement(backend: Backend, scene: Any) -> tuple[tuple[Any, int], Sizes]:
    """The framework's staged refinement on ``backend``, untimed: ((links, rounds), Sizes)."""
    chunk_lengths: list[list[int]] = []
    root_lengths: list[int] = []
    links, rounds = refine_links(backend, scene, untimed(backend), None, chunk_lengths,
                                 root_lengths)
    return (links, rounds), Sizes(rounds=most_queued(chunk_lengths),
                                  links=backend.num_links(links),
                                  chunks=observed_chunks(backend, scene),
                                  roots=max(root_lengths, default=0))


def most_queued(chunk_lengths: list[list[int]]) -> tuple[int, ...]:
    """The most links any chunk queued in each round (round 0: the largest chunk's pairs)."""
    return tuple(max(n) for n in itertools.zip_longest(*chunk_lengths, fillvalue=0))


def observed_chunks(backend: Backend, scene: Any) -> tuple[tuple[int, int], ...]:
    """The root chunks the staged flow ran on ``backend`` (none where it has no
    ``root_links``)."""
    return root_chunks(scene.geometry.faces.count) if chunked_roots(backend) else ()


def observe_link_creation(backend: Backend, geometry: SceneGeometry, scene: Any
                          ) -> tuple[tuple[Any, Any, Any, int], Sizes]:
    """The framework's staged link creation on ``backend``, untimed.

    Returns:
        ((links, tree, recoded, rounds), Sizes): the result as ``fused(LINK_CREATION)`` returns
        it, and every size a plan needs.
    """
    link_lengths: list[int] = []
    chunk_lengths: list[list[int]] = []
    root_lengths: list[int] = []
    run = create_links(backend, geometry, untimed(backend), "staged", scene, link_lengths,
                       chunk_lengths, root_lengths)
    counts = run.counts
    kept = counts.num_links if geometry.config.method == "iv" else 0
    sizes = Sizes(rounds=most_queued(chunk_lengths), links=link_lengths[0],
                  patches=counts.num_patches, pushed=tuple(link_lengths[1:]), kept=kept,
                  chunks=observed_chunks(backend, scene), roots=max(root_lengths, default=0))
    backend.synchronize()
    return (run.links, run.tree, run.recoded, counts.rounds), sizes


class PlanCache(Recent):
    """Plans by key, the most recent MAX_PLANS kept (``plans``: least recent first)."""

    def __init__(self, size: int = MAX_PLANS):
        super().__init__(size)

    @property
    def plans(self) -> OrderedDict[Hashable, Plan]:
        return self.items


class PlannedPath(abc.ABC):
    """A fused path ``f(scene)``: replays the plan cached for the scene's key; when a replay
    overflows, records a ``regrown`` plan and replays it; without a plan, or when that
    overflows too, runs the staged observation (exact) and caches a new plan.

    Args:
        backend: whose stages the observation runs (the same backend as the plan's kernels).
        key: what a plan depends on for ``scene`` (device, TREE layout, configuration):
            scenes with equal keys replay the same plan.
        build: ``build(scene, capacities) -> Plan``, the backend's recording.
        growth: how much larger than the observed sizes the plan is (GROWTH). Where a padded
            slot costs what a real one does and a rebuild is cheap (a CPU, no graph to
            capture), a backend may plan tighter and rebuild more often.
        regrowth: how much larger the plan recorded after an overflow is (REGROWTH); None
            observes at once instead (where padded slots cost what real ones do).

    Attributes:
        replays, regrowths, rebuilds: how often a call replayed its plan, replayed a regrown
            one after an overflow, or observed and planned anew.
    """

    def __init__(self, backend: Backend, key: Callable[[Any], Hashable],
                 build: Callable[[Any, CapacityPlan], Plan], growth: float = GROWTH,
                 regrowth: float | None = REGROWTH):
        self.backend = backend
        self.growth = growth
        self.regrowth = regrowth
        self.key = key
        self.build = build
        self.cache = PlanCache()
        self.replays = 0
        self.regrowths = 0
        self.rebuilds = 0

    def __call__(self, scene: Any) -> tuple:
        key = self.key(scene)
        plan = self.cache.get(key)
        if plan is not None:
            status = plan.replay(scene)
            if not status.overflow:
                self.replays += 1
                return plan.result(status)
            plan = self.regrow(scene, plan)
            if plan is not None:
                status = plan.replay(scene)
                if not status.overflow:
                    self.regrowths += 1
                    return plan.result(status)
        self.rebuilds += 1
        result, sizes = self.observe(scene)
        self.cache.put(key, self.build(scene, plan_capacities(sizes, self.tree_size(scene),
                                                              self.growth)))
        return result

    def regrow(self, scene: Any, plan: Plan) -> Plan | None:
        """After ``plan`` overflowed on ``scene``: the plan ``regrowth`` times larger, recorded
        and cached in its place (None where ``regrowth`` is None)."""
        if self.regrowth is None:
            return None
        grown = self.build(scene, regrown(plan.capacities, self.tree_size(scene), self.regrowth))
        return self.cache.put(self.key(scene), grown)

    def settled(self, scene: Any, plan: Plan, status: ReplayStatus) -> tuple | None:
        """What the path returns for a replay of ``plan`` on ``scene`` issued earlier and read
        now (``status``), counted as a replay; None if it overflowed, with the plan regrown
        (``regrow``) for the call that runs the work again."""
        if status.overflow:
            self.regrow(scene, plan)
            return None
        self.replays += 1
        return plan.result(status)

    def cached(self, scene: Any) -> Plan | None:
        """The plan a call for ``scene`` would replay, if one is cached."""
        return self.cache.get(self.key(scene))

    @abc.abstractmethod
    def observe(self, scene: Any) -> tuple[tuple, Sizes]:
        """The staged run's result (as the fused path returns it) and the sizes it saw."""

    def tree_size(self, scene: Any) -> int:
        """T, the bound of ``CapacityPlan.patches``: from ``scene.geometry`` (the host
        SceneGeometry a backend's uploaded scene keeps)."""
        return int(scene.geometry.tree.size)


class PlannedRefinement(PlannedPath):
    """``fused(LINK_REFINEMENT)``: ``f(scene) -> (links, rounds)``."""

    def observe(self, scene: Any) -> tuple[tuple, Sizes]:
        return observe_refinement(self.backend, scene)


class PlannedLinkCreation(PlannedPath):
    """``fused(LINK_CREATION)``: ``f(scene) -> (links, tree, recoded, rounds)``; the uploaded
    scene keeps its host SceneGeometry as ``scene.geometry``."""

    def observe(self, scene: Any) -> tuple[tuple, Sizes]:
        return observe_link_creation(self.backend, scene.geometry, scene)
