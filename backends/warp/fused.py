"""Fast paths: link refinement and whole link creation with preallocated capacities.

The first call for a scene layout and configuration runs the staged kernels with host reads
(``discover_*``), which gives the result and the size of every round; from those sizes a plan
allocates capacities (``GROWTH`` times the observed size plus ``SLACK``) and records every launch
sized to them, counts kept on the device. On CUDA the recording is captured once in a CUDA graph
and replayed; on the CPU the same launches run directly. A replay reads one small status array
(overflow flag and lengths); if a capacity overflowed (or the queue was not empty after the
planned rounds), the staged run is repeated, which is exact, and the plan rebuilt larger.

The returned links, tree and recoded links live in the plan's buffers: the next call on the
same layout overwrites them.
"""

from __future__ import annotations

import abc
from collections import OrderedDict
from dataclasses import dataclass

import warp as wp

from backends.warp import linkgen
from backends.warp.arrays import WarpLinks, WarpScene, WarpTree
from backends.warp.plan import LinkCreationPlan, RefinementPlan, Status

GROWTH = 1.5
SLACK = 256
TAIL_FRACTION = 0.1
MAX_PLANS = 8


def grow(size: int) -> int:
    """Capacity planned for an observed size."""
    return int(size * GROWTH) + SLACK


def round_capacities(lengths: list[int] | tuple[int, ...]) -> list[int]:
    """Launch sizes of the refinement rounds planned from the observed queue lengths.

    Round 0 is the root links (fixed). Every later round gets its length grown, but no less
    than TAIL_FRACTION of the largest round (plus SLACK), and one more round of that size
    follows. The last rounds of a moving scene are small and vary by several times from frame
    to frame (a block nearing a wall adds a level); the floor absorbs that. It costs threads
    that exit at once, not memory: the queues are two buffers of the largest capacity.
    """
    floor = int(max(lengths[1:], default=0) * TAIL_FRACTION) + SLACK
    return [lengths[0]] + [max(grow(n), floor) for n in lengths[1:]] + [floor]


@dataclass(frozen=True)
class Sizes:
    """Sizes observed in a staged run: queue length per round, final links, NP, the link
    count after each push-down round, and IV's links kept by the reduction."""

    rounds: tuple[int, ...]
    links: int
    patches: int = 0
    pushed: tuple[int, ...] = ()
    kept: int = 0  # IV: links kept by the reduction


def discover_refinement(scene: WarpScene) -> tuple[WarpLinks, int, list[int]]:
    """Staged refinement with a host read per round: (links, rounds, queue length per round)."""
    queue = linkgen.initial_links(scene)
    links, lengths = None, []
    while True:
        lengths.append(queue.size)
        decisions = linkgen.oracle(scene, queue)
        scanned = linkgen.scan(decisions)
        queue, links = linkgen.refine(scene, queue, decisions, scanned, links)
        if scanned.num_children == 0:
            return links, len(lengths), lengths


def plan_key(scene: WarpScene) -> tuple:
    """What a plan's graph depends on: device, TREE layout, configuration and eps."""
    geometry = scene.geometry
    return (scene.device, geometry.tree.offset.tobytes(), geometry.config,
            float(geometry.faces.eps))


class _PlanCache:
    """Plans by key, the most recent MAX_PLANS kept."""

    def __init__(self):
        self.plans: OrderedDict = OrderedDict()

    def get(self, key):
        plan = self.plans.get(key)
        if plan is not None:
            self.plans.move_to_end(key)
        return plan

    def put(self, key, plan) -> None:
        self.plans[key] = plan
        while len(self.plans) > MAX_PLANS:
            self.plans.popitem(last=False)


class _FusedPath(abc.ABC):
    """``f(scene)``: replays the plan cached for the scene's layout; without one, or when a
    replay overflows its capacities, runs the staged discovery (exact) and caches a new plan
    sized from it. Subclasses say what a replay returns and how discovery plans."""

    def __init__(self):
        self.cache = _PlanCache()
        self.replays = 0
        self.rebuilds = 0

    def __call__(self, scene: WarpScene):
        key = plan_key(scene)
        plan = self.cache.get(key)
        if plan is not None:
            status = plan.replay(scene)
            if not status.overflow:
                self.replays += 1
                return self.result(plan, status)
        self.rebuilds += 1
        result, plan = self.discover(scene)
        self.cache.put(key, plan)
        return result

    @abc.abstractmethod
    def result(self, plan, status: Status) -> tuple:
        """What a replay of ``plan`` returns, given its status read."""

    @abc.abstractmethod
    def discover(self, scene: WarpScene) -> tuple[tuple, RefinementPlan]:
        """The staged run's result and the plan sized from what it saw."""


class FusedRefinement(_FusedPath):
    """``f(scene) -> (links, rounds)``: oracle -> scan -> refine, all rounds, one graph."""

    def result(self, plan: RefinementPlan, status: Status) -> tuple[WarpLinks, int]:
        return plan.links_result(status), status.rounds

    def discover(self, scene: WarpScene) -> tuple[tuple, RefinementPlan]:
        links, rounds, lengths = discover_refinement(scene)
        return (links, rounds), RefinementPlan(scene, round_capacities(lengths),
                                               grow(links.size))


class FusedLinkCreation(_FusedPath):
    """``f(scene) -> (links, tree, recoded, rounds)``: refinement, mark, topology, push-down,
    bin search, recode and IV reduction in one graph."""

    def result(self, plan: LinkCreationPlan, status: Status) -> tuple:
        return (plan.links_result(status), plan.tree_result(status),
                plan.recoded_result(status), status.rounds)

    def discover(self, scene: WarpScene) -> tuple[tuple, LinkCreationPlan]:
        result, sizes = discover_link_creation(scene)
        plan = LinkCreationPlan(scene, round_capacities(sizes.rounds), grow(sizes.links),
                                [grow(n) for n in sizes.pushed],
                                min(grow(sizes.patches), scene.tree_size), grow(sizes.kept))
        return result, plan


def discover_link_creation(scene: WarpScene) -> tuple[tuple, Sizes]:
    """The staged link creation with host reads, and the sizes it saw."""
    links, rounds, lengths = discover_refinement(scene)
    link_count = links.size
    marks = linkgen.mark_used_patches(scene, links)
    tree: WarpTree = linkgen.compute_topology(scene, marks)
    pushed = []
    for _ in range(scene.geometry.config.push_down):
        links = linkgen.push_down(scene, tree, links)
        pushed.append(links.size)
    bins = linkgen.bin_search(scene, links)
    recoded = linkgen.recode_links(scene, tree, links, bins)
    kept = 0
    if scene.geometry.config.method == "iv":
        minimum = linkgen.write_minimum(scene, tree, recoded)
        recoded = linkgen.compact_links(recoded, linkgen.mark_longer_links(recoded, minimum))
        kept = recoded.length()
    sizes = Sizes(rounds=tuple(lengths), links=link_count, patches=tree.length(),
                  pushed=tuple(pushed), kept=kept)
    wp.synchronize_device(scene.device)
    return (links, tree, recoded, rounds), sizes
