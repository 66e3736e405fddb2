"""Launch sequences of the fast paths, sized to a ``CapacityPlan``, counts kept on the device.

A plan is the ``Plan`` of ``framework.flow.capacity``. It records every launch of link
refinement (and, for link creation, mark, topology, push-down, bin search, recode and the IV
reduction) once, at its planned size, with the lengths kept in int32 (1) device buffers that
the kernels read (``COUNT_ARGS`` of kernels/common.cl): a ``device_recording.Recording``,
OpenCL's stand-in for a captured graph. ``replay(scene)`` copies the scene's face records into the
plan's own (so a moved scene with the same TREE layout replays the same recording), enqueues
the recording on the runtime's one in-order queue and reads the 5-int ``ReplayStatus``, the
only host read. A capacity that overflows raises the flag and empties the following launches;
``PlannedPath`` then reruns the staged flow. ``record(scene)`` issues the same launches
directly (the kernel profiler times them one by one).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from backends.opencl import recode, reduce, refine, tree
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan
from backends.opencl.scene import DeviceScene, Links, Recoded, Tree, empty_links
from framework.flow.capacity import STATUS_WORDS, CapacityPlan, ReplayStatus


class RefinementPlan:
    """Oracle -> scan -> refine for ``len(capacities.rounds)`` rounds.

    Args:
        runtime: the backend's runtime.
        scene: the scene whose layout this plan serves.
        capacities: ``rounds``, the launch size of each round's queue (round 0: the root links;
            children beyond the last round raise the overflow flag), and ``links``, the slots
            of the final link list.
    """

    #: The int32 (1) device counters of the launches.
    COUNTERS = ("root_count", "queue_count_0", "queue_count_1", "link_count", "first_final",
                "overflow", "rounds")

    def __init__(self, runtime: Runtime, scene: DeviceScene, capacities: CapacityPlan):
        self.runtime = runtime
        self.capacities = capacities
        rounds = capacities.rounds
        self.queues = [empty_links(runtime, max((*rounds[1:], 1))) for _ in range(2)]
        self.links = empty_links(runtime, capacities.links)
        self.decision_total = runtime.empty(1, np.int64)
        self.status = runtime.empty(STATUS_WORDS, np.int32)
        self.counters = {name: runtime.empty(1, np.int32) for name in self.COUNTERS}
        self.scene = dataclasses.replace(scene, faces=_own_copy(runtime, scene.faces),
                                         faces64=_own_copy(runtime, scene.faces64))
        with runtime.recording() as recorded:
            self.outputs = self.record(self.scene)
        self.recorded = recorded

    def counter(self, name: str) -> DeviceArray:
        return self.counters[name]

    def replay(self, scene: DeviceScene) -> ReplayStatus:
        """Copies ``scene``'s face records into the plan's, enqueues the recording and reads
        the status (one small read)."""
        for name in ("faces", "faces64"):
            own, given = getattr(self.scene, name), getattr(scene, name)
            if given is not own:
                self.runtime.copy(own, given, given.length)
        self.recorded.replay()
        values = self.runtime.to_host(self.status)
        return ReplayStatus.from_words(values)

    def record(self, scene: DeviceScene) -> Links:
        """Issues every launch of the plan for ``scene``; returns the final links."""
        links = self.record_refinement(scene)
        self.record_status(links.count_at, links.count_at)    # no NP, no recoded links here
        return links

    def _set(self, name: str, value: int) -> None:
        self.runtime.fill(self.counter(name), value)

    def record_refinement(self, scene: DeviceScene) -> Links:
        """Every round at its planned size; returns the final links (count on the device)."""
        runtime, rounds = self.runtime, self.capacities.rounds
        for name in ("overflow", "rounds", "link_count"):
            self._set(name, 0)
        self._set("root_count", scene.roots.count)
        queue = Links(scene.roots.data, rounds[0], self.counter("root_count"))
        for index, dim in enumerate(rounds):
            following = rounds[index + 1] if index + 1 < len(rounds) else 0
            nxt = Links(self.queues[index % 2], following, self.counter(f"queue_count_{index % 2}"))
            decisions = refine.oracle(runtime, scene, Links(queue.data, dim, queue.count_at))
            offsets = exclusive_scan(runtime, "decision", decisions.decision, dim,
                                     queue.count_at, self.decision_total)
            runtime.launch_group("links", "refine_round", 1, self.decision_total,
                                 queue.count_at, nxt.count_at, following,
                                 self.counter("link_count"), self.capacities.links,
                                 self.counter("first_final"), self.counter("overflow"),
                                 self.counter("rounds"))
            runtime.launch("links", "refine", dim, queue.data, dim, queue.count_at,
                           decisions.decision, offsets, scene.tree_offset, scene.num_faces,
                           nxt.data, self.links, 0, self.counter("first_final"))
            queue = nxt
        return Links(self.links, self.capacities.links, self.counter("link_count"))

    def record_status(self, patches: DeviceArray, recoded_count: DeviceArray,
                      links: DeviceArray | None = None) -> None:
        self.runtime.launch_group("links", "write_status", 1, self.counter("overflow"),
                                  links or self.counter("link_count"), self.counter("rounds"),
                                  patches, recoded_count, self.status)

    def result(self, status: ReplayStatus) -> tuple[Links, int]:
        """(links, rounds) of the replay that reported ``status``; the links live in the plan's
        buffer (the next replay overwrites them)."""
        return Links(self.links, status.links), status.rounds


def _own_copy(runtime: Runtime, array: DeviceArray) -> DeviceArray:
    """A new device array with the contents of ``array`` (enqueued)."""
    copy = runtime.empty(array.length, array.dtype)
    runtime.copy(copy, array, array.length)
    return copy


class LinkCreationPlan(RefinementPlan):
    """Refinement followed by mark, topology, push-down, bin search, recode and IV reduction.

    Args:
        capacities: as for ``RefinementPlan``, and ``pushed``, the link slots after each
            push-down round; ``patches``, the NP bound of the IV minimum (at most T); ``kept``,
            IV: the slots of the reduced links (more raise the overflow flag).
    """

    COUNTERS = RefinementPlan.COUNTERS + ("patches", "total", "guarded", "pushed_0",
                                          "pushed_1", "recoded")

    def __init__(self, runtime: Runtime, scene: DeviceScene, capacities: CapacityPlan):
        self.iv = scene.method_iv
        super().__init__(runtime, scene, capacities)

    def record(self, scene: DeviceScene) -> tuple[Links, Tree, Recoded]:
        """Issues every launch of the plan for ``scene``; returns (links, tree, recoded)."""
        links = self.record_refinement(scene)
        marks = tree.mark_used_patches(self.runtime, scene, links)
        compact_tree = self.record_topology(scene, marks)
        for index, capacity in enumerate(self.capacities.pushed):
            links = self.record_push_down(scene, compact_tree, links, capacity, index % 2)
        bins = recode.bin_search(self.runtime, scene, links)
        recoded = recode.recode_links(self.runtime, scene, compact_tree, links, bins)
        if self.iv:
            recoded = self.record_reduce(scene, compact_tree, recoded)
        self.record_status(self.counter("patches"), recoded.count_at, links.count_at)
        return links, compact_tree, recoded

    def record_topology(self, scene: DeviceScene, marks: DeviceArray) -> Tree:
        """Compact indices and per-patch arrays of T slots (NP stays on the device); the
        returned tree's ``num_patches`` is the planned bound."""
        runtime, size = self.runtime, scene.tree_size
        offsets = exclusive_scan(runtime, "flag", marks, size, None, self.counter("patches"))
        compact, key, level, parent, first_child = (runtime.empty(size, np.int32)
                                                    for _ in range(5))
        runtime.launch("links", "topology", size, marks, offsets, size, scene.tree_offset,
                       scene.face_levels, scene.num_faces, compact, key, level, parent,
                       first_child)
        return Tree(compact, key, level, parent, first_child, max(self.capacities.patches, 1))

    def _guard(self, total: str, capacity: int, count: DeviceArray,
               out_count: DeviceArray | None) -> DeviceArray:
        """``guard_count``: the input length to launch with (0 where ``total`` overflows)."""
        guarded = self.runtime.empty(1, np.int32)
        self.runtime.launch_group("links", "guard_count", 1, self.counter(total), capacity,
                                  count, guarded, out_count, self.counter("overflow"))
        return guarded

    def record_push_down(self, scene: DeviceScene, compact_tree: Tree, links: Links,
                         capacity: int, slot: int) -> Links:
        runtime, n = self.runtime, links.count
        counts = runtime.empty(n, np.int32)
        runtime.launch("links", "push_count", n, links.data, n, links.count_at,
                       compact_tree.compact, compact_tree.first_child, counts)
        offsets = exclusive_scan(runtime, "count", counts, n, links.count_at,
                                 self.counter("total"))
        out_count = self.counter(f"pushed_{slot}")
        guarded = self._guard("total", capacity, links.count_at, out_count)
        out = empty_links(runtime, capacity)
        runtime.launch("links", "push_write", n, links.data, n, guarded, compact_tree.compact,
                       compact_tree.first_child, compact_tree.key, offsets, out)
        return Links(out, capacity, out_count)

    def record_reduce(self, scene: DeviceScene, compact_tree: Tree, recoded: Recoded) -> Recoded:
        """IV: write minimum over the planned NP bound (overflow if NP exceeds it), mark the
        longer links, compact into the planned slots."""
        runtime = self.runtime
        guarded = self._guard("patches", compact_tree.num_patches, recoded.count_at, None)
        within = Recoded(recoded.src, recoded.dst, recoded.kind, recoded.sender, recoded.weight,
                         recoded.dist, recoded.count, guarded)
        minimum = reduce.write_minimum(runtime, scene, compact_tree, within)
        keep = reduce.mark_longer_links(runtime, within, minimum)
        offsets = exclusive_scan(runtime, "flag", keep, within.count, guarded,
                                 self.counter("total"))
        kept_at = self.counter("recoded")
        compact_guard = self._guard("total", self.capacities.kept, guarded, kept_at)
        return reduce.compact_into(runtime, within, keep, offsets, self.capacities.kept,
                                   compact_guard, kept_at)

    def result(self, status: ReplayStatus) -> tuple[Links, Tree, Recoded, int]:
        """(links, tree, recoded, rounds) of the replay that reported ``status``, host counts
        from the status; the arrays are the recording's (the next replay overwrites them)."""
        links, compact_tree, recoded = self.outputs
        fields = (recoded.src, recoded.dst, recoded.kind, recoded.sender, recoded.weight,
                  recoded.dist)
        return (Links(links.data, status.links),
                Tree(compact_tree.compact, compact_tree.key, compact_tree.level,
                     compact_tree.parent, compact_tree.first_child, status.patches),
                Recoded(*fields, status.recoded), status.rounds)
