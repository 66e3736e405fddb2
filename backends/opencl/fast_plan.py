"""The fused schedules lowered to OpenCL: one kernel sequence per step, counts kept on the device.

``OpenCLLowering`` is this backend's ``framework.flow.schedule.Lowering``. The schedule says
which steps run, in which order and at which sizes; the lowering issues each step's launches
over buffers allocated once from ``schedule.capacities``, with every length in an int32 (1)
device counter that the kernels read (``COUNT_ARGS`` of kernels/common.cl), so that nothing is
read to the host between steps. ``capture`` records the steps once under
``Runtime.recording`` (a ``device_recording.Recording``, OpenCL's stand-in for a captured
graph); ``launch`` enqueues that recording again on the runtime's one in-order queue, after
``refresh`` has copied the scene's face records into the lowering's own (a moved scene with the
same TREE layout replays the same recording); ``read_status`` is the one host read, the
5-int ``ReplayStatus``. A capacity that overflows raises the flag and empties the launches
after it; ``capacity.PlannedPath`` then regrows the plan or reruns the staged flow.

Every array that outlives a step (queues, final links, marks, the compact tree, pushed links,
bins, the IV keys, minimum and kept list, recoded links) is allocated here, not while
recording, so a direct run of the steps (``ScheduledPlan.record`` outside a capture; the
kernel profiler times its launches one by one) writes where a replay does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import pyopencl as cl

from backends.opencl import recode, reduce, refine, tree
from backends.opencl.device_recording import Recording
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan
from backends.opencl.scene import (DeviceScene, Links, Recoded, Tree, check_int32,
                                   empty_links, root_links)
from framework.toolkit import (EPS_RELATIVE_TO_DIAGONAL, STATUS_WORDS, Lowering, ReplayStatus,
                               Schedule, Step, Switch, num_root_pairs)

#: How a planned round runs: one fused launch (``round_one_pass`` in kernels/fast.cl: each
#: work-group decides, scans in local memory and claims its output with one atomic add, as
#: Warp's one-pass round does) or the oracle, a three-launch scan, the bookkeeping and refine
#: (six launches a round). One pass everywhere: on an H100 AR link creation at 256 bins, A_min
#: 1/1024 took 0.70 ms against 1.42 (reports/h100/2026-12-24-nvidia-h100-80gb-hbm3); on PoCL
#: (2 cores) a replay of the box at 64 bins, A_min 1/64 takes the same time in both forms.
ROUNDS = Switch("LINKBENCH_OPENCL_ROUNDS", ("one-pass", "three-pass"),
                {"cpu": "one-pass", "gpu": "one-pass"})
#: Work-items of a one-pass round's work-group: at most 256, so that a group's children (16 a
#: link at most) fit the 16 bits of its packed count.
ROUND_LOCAL = 256


class OpenCLLowering(Lowering):
    """The steps of one ``Schedule`` (refinement or link creation, AR or IV) as OpenCL launches.

    Args:
        runtime: the backend's runtime.
        scene: the scene whose TREE layout the schedule serves.
        schedule: the steps and their ``capacities``: ``rounds`` (each round's queue slots),
            ``links`` (final link slots), ``pushed`` (slots after each push-down round),
            ``patches`` (the NP bound of the IV minimum) and ``kept`` (IV: the kept links'
            slots).

    Raises:
        IndexRangeError: IV's minimum of NP bound * n/2 bins exceeds int32 indices.
    """

    #: The int32 (1) device counters of the launches.
    COUNTERS = ("root_count", "queue_count_0", "queue_count_1", "link_count", "first_final",
                "overflow", "rounds", "patches", "total", "kept", "pushed_0", "pushed_1",
                "recoded")

    def __init__(self, runtime: Runtime, scene: DeviceScene, schedule: Schedule):
        self.runtime = runtime
        self.capacities = capacities = schedule.capacities
        self.creation = schedule.kind == "link_creation"
        # a frame's link creation is read after its pixels, but for the sparse light storage,
        # whose layout is made on the host from the recoded links' counts
        self.deferred = self.creation and scene.geometry.config.storage == "dense"
        self.iv = schedule.method == "iv"
        self.recorded: Recording | None = None
        self.counters = {name: runtime.empty(1, np.int32) for name in self.COUNTERS}
        self.status_words = runtime.empty(STATUS_WORDS, np.int32)
        self.decision_total = runtime.empty(1, np.int64)
        self.one_pass = ROUNDS.value(runtime.named.kind) == "one-pass"
        self.cursors = runtime.empty(2 * max(len(capacities.rounds), 1), np.int32)
        self.queues = [empty_links(runtime, max((*capacities.rounds[1:], 1))) for _ in range(2)]
        self.final = Links(empty_links(runtime, capacities.links), capacities.links,
                           self.counter("link_count"))
        self.scene = dataclasses.replace(scene, faces=_own_copy(runtime, scene.faces),
                                         faces64=_own_copy(runtime, scene.faces64))
        self.queue = self.links = self.final
        # one chunk's root links at a time (``root``: the pairs the root oracle does not cull,
        # round 0's slots); without chunks every root link, made by ``start``
        self.pairs = num_root_pairs(self.scene.num_faces)
        self.roots = empty_links(runtime, max(capacities.rounds[0] if capacities.chunks
                                              else self.pairs, 1))
        if self.creation:
            self._allocate_creation()

    def _allocate_creation(self) -> None:
        """The marks, the occupied flags and the compact tree (T slots each), the pushed
        links, the bins of the final links, and AR's recoded links or IV's keys, minimum, kept
        list and recoded kept links."""
        runtime, capacities, size = self.runtime, self.capacities, self.scene.tree_size
        self.marks = runtime.empty(size, np.int8)
        self.occupied = runtime.empty(size, np.int32)
        self.tree = Tree(*(runtime.empty(size, np.int32) for _ in range(5)),
                         max(capacities.patches, 1))
        self.pushed = [Links(empty_links(runtime, slots), slots,
                             self.counter(f"pushed_{index % 2}"))
                       for index, slots in enumerate(capacities.pushed)]
        final = self.pushed[-1].count if self.pushed else capacities.links
        self.bins = recode.empty_bins(runtime, final)
        if not self.iv:
            self.recoded = recode.empty_recoded(runtime, final, self.bins.kind)
            return
        front_bins = self.scene.geometry.config.front_bins
        check_int32("the number of bins NP * n/2", self.tree.num_patches * front_bins)
        self.nearest = reduce.Nearest(runtime.empty(final, np.int32),
                                      runtime.empty(final, np.float32),
                                      runtime.empty(final, np.int32), final)
        self.minimum = reduce.empty_minimum(runtime, self.tree.num_patches * front_bins)
        self.kept = runtime.empty(capacities.kept, np.int32)
        self.recoded = recode.empty_recoded(runtime, capacities.kept,
                                            count_at=self.counter("recoded"))

    def counter(self, name: str) -> DeviceArray:
        return self.counters[name]

    # ----- recording and replay ---------------------------------------------------------------
    def capture(self, record: Callable[[], None]) -> None:
        with self.runtime.recording() as recorded:
            record()
        self.recorded = recorded

    def launch(self, record: Callable[[], None]) -> None:
        if self.recorded is None:
            record()
        else:
            self.recorded.replay()

    def refresh(self, scene: DeviceScene) -> None:
        """Copies ``scene``'s face records (float32 and float64) into the lowering's own."""
        for name in ("faces", "faces64"):
            own, given = getattr(self.scene, name), getattr(scene, name)
            if given is not own:
                self.runtime.copy(own, given, given.length)

    def pending(self) -> tuple:
        """Link creation: (links, tree, recoded) of the last launch before its status is read,
        in the lowering's own arrays, sized by the capacities and their lengths on the device
        only: the tree's NP at most the plan's patch capacity (``topology`` flags more),
        ``Tree.counted`` False (``flow.deferred``)."""
        t, r = self.tree, self.recoded
        return (Links(self.links.data, self.links.count, self.links.count_at),
                Tree(t.compact, t.key, t.level, t.parent, t.first_child, t.num_patches,
                     self.counter("patches"), counted=False),
                Recoded(r.src, r.dst, r.kind, r.sender, r.weight, r.dist, r.src.length,
                        r.count_at))

    def read_status(self) -> Sequence[int]:
        """The 5 status words of the last launch: the one host read (blocking)."""
        return self.runtime.to_host(self.status_words)

    def result(self, status: ReplayStatus) -> tuple:
        """Refinement: (links, rounds); link creation: (links, tree, recoded, rounds), the
        host counts from ``status``, and the tree's NP and the recoded links' count kept on the
        device too (``Tree.num_at``, ``Recoded.count_at``). The arrays are the lowering's own
        (the next launch overwrites them)."""
        links = Links(self.links.data, status.links)
        if not self.creation:
            return links, status.rounds
        t, r = self.tree, self.recoded
        return (links,
                Tree(t.compact, t.key, t.level, t.parent, t.first_child, status.patches,
                     self.counter("patches")),
                Recoded(r.src, r.dst, r.kind, r.sender, r.weight, r.dist, status.recoded,
                        r.count_at),
                status.rounds)

    # ----- the steps --------------------------------------------------------------------------
    def _guard(self, total: str, capacity: int, count: DeviceArray,
               out_count: DeviceArray | None) -> DeviceArray:
        """``guard_count``: the input length to launch with (0 where ``total`` overflows
        ``capacity``, which raises the flag); ``out_count`` gets ``total`` (0 on overflow)."""
        guarded = self.runtime.empty(1, np.int32)
        self.runtime.launch_group("links", "guard_count", 1, self.counter(total), capacity,
                                  count, guarded, out_count, self.counter("overflow"))
        return guarded

    def start(self, step: Step) -> None:
        """Zero overflow, rounds, final links, IV's kept links and the one-pass cursors in one
        launch (``start_counters``); without root chunks, every root link (the pairs the root
        oracle does not cull, ``root_links``) is round 0's queue."""
        self.runtime.launch_group("links", "start_counters", 1, self.counter("overflow"),
                                  self.counter("rounds"), self.counter("link_count"),
                                  self.counter("kept"), self.cursors, self.cursors.length,
                                  self.counter("root_count"), -1)
        if not self.capacities.chunks:
            self.queue = root_links(self.runtime, self.scene, 0, self.pairs, self.roots,
                                    self.counter("root_count"), self.counter("overflow"))
        self.links = self.final

    def root(self, step: Step) -> None:
        """Root chunk ``step.index``: one-pass, the chunk before closed (``close_rounds``: its
        final links added to their counter, its rounds kept where the most, the cursors
        zeroed); then the chunk's root links, the pairs the root oracle does not cull, as
        round 0's queue, its length set on the device (past round 0's slots: none, and the
        overflow flag; the final links and rounds of the chunks before stay in their
        counters)."""
        if self.one_pass and step.index > 0:
            self._close_chunk()
        self.queue = root_links(self.runtime, self.scene, step.start, step.size, self.roots,
                                self.counter("root_count"), self.counter("overflow"))

    def round(self, step: Step) -> None:
        """Oracle, scan and refine of ``step.size`` queue slots into the next queue of
        ``step.following`` slots (``refine_round`` raises the flag past it or past the final
        links' slots) and the final links."""
        if self.one_pass:
            self._one_pass_round(step)
            return
        runtime, scene, size = self.runtime, self.scene, step.size
        slot = step.index % 2
        queue = Links(self.queue.data, size, self.queue.count_at)
        following = Links(self.queues[slot], step.following, self.counter(f"queue_count_{slot}"))
        decisions = refine.oracle(runtime, scene, queue)
        offsets = exclusive_scan(runtime, "decision", decisions.decision, size,
                                 queue.count_at, self.decision_total)
        runtime.launch_group("links", "refine_round", 1, self.decision_total, queue.count_at,
                             following.count_at, step.following, self.counter("link_count"),
                             self.capacities.links, self.counter("first_final"),
                             self.counter("overflow"), self.counter("rounds"), step.index)
        runtime.launch("links", "refine", size, queue.data, size, queue.count_at,
                       decisions.decision, offsets, scene.tree_offset, scene.num_faces,
                       following.data, self.final.data, 0, self.counter("first_final"))
        self.queue = following

    def _one_pass_round(self, step: Step) -> None:
        """``round_one_pass`` over whole work-groups covering the round's ``step.size`` slots;
        its length and its final links' offset come from the earlier rounds' cursors."""
        runtime, scene = self.runtime, self.scene
        local = runtime.group_size("links", ("round_one_pass",), ROUND_LOCAL)
        queue = self.roots if step.index == 0 else self.queues[(step.index - 1) % 2]
        runtime.launch_groups("links", "round_one_pass", -(-step.size // local), local,
                              queue, self.counter("root_count"), self.cursors, step.index,
                              *scene.args, EPS_RELATIVE_TO_DIAGONAL,
                              float(scene.geometry.bins.omega_bin), scene.method_iv,
                              self.queues[step.index % 2], step.following, self.final.data,
                              self.capacities.links, self.counter("link_count"),
                              self.counter("overflow"), cl.LocalMemory(4 * local))

    def close_rounds(self, step: Step) -> None:
        """One-pass rounds: the last chunk closed (``_close_chunk``). Three-pass: nothing to
        launch (every ``refine_round`` added its final links to their counter and kept the
        most rounds)."""
        if self.one_pass:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """One-pass, after a chunk's rounds: its final links added to the final links' length
        (0 after an overflow) and its rounds that had links kept where the most, from the
        cursors, which it then zeroes for the next chunk."""
        self.runtime.launch_group("links", "close_rounds", 1, self.cursors,
                                  len(self.capacities.rounds), self.counter("root_count"),
                                  self.counter("overflow"), self.counter("link_count"),
                                  self.counter("rounds"))

    def mark(self, step: Step) -> None:
        """Marks of the final links' patches, closed upwards and sideways (T chars), through
        the occupied subtrees' flags (T ints)."""
        tree.mark_used_patches(self.runtime, self.scene, self.final, self.marks, self.occupied)

    def topology(self, step: Step) -> None:
        """Compact indices (T), NP in its counter (past the planned bound: overflow), key,
        level, parent and first child in T slots each."""
        runtime, scene, size = self.runtime, self.scene, self.scene.tree_size
        offsets = exclusive_scan(runtime, "flag", self.marks, size, None,
                                 self.counter("patches"))
        self._guard("patches", self.tree.num_patches, self.counter("patches"), None)
        t = self.tree
        runtime.launch("links", "topology", size, self.marks, offsets, size, scene.tree_offset,
                       scene.face_levels, scene.num_faces, t.compact, t.key, t.level, t.parent,
                       t.first_child)

    def push_down(self, step: Step) -> None:
        """The current links into ``step.size`` slots: 4 links for a receiver with children
        in the compact tree (more than the slots: overflow, nothing written)."""
        runtime, links, t = self.runtime, self.links, self.tree
        out, n = self.pushed[step.index], links.count
        counts = runtime.empty(n, np.int32)
        runtime.launch("links", "push_count", n, links.data, n, links.count_at, t.compact,
                       t.first_child, counts)
        offsets = exclusive_scan(runtime, "count", counts, n, links.count_at,
                                 self.counter("total"))
        guarded = self._guard("total", step.size, links.count_at, out.count_at)
        runtime.launch("links", "push_write", n, links.data, n, guarded, t.compact,
                       t.first_child, t.key, offsets, out.data)
        self.links = out

    def recode(self, step: Step) -> None:
        """AR: bin search and recode of every final link in one launch (the recoded links'
        length is the links')."""
        self.recoded = recode.search_and_recode(self.runtime, self.scene, self.tree, self.links,
                                                self.recoded)

    def write_minimum(self, step: Step) -> None:
        """IV: per final link its bins, receiver bin, compact sender and distance, and with
        64-bit atomics the minimum (dist, sender) per receiver bin over the NP bound, in one
        launch (``link_keys``; without them the minimum's two passes follow); the links are
        launched with length 0 where NP exceeds the bound (overflow)."""
        runtime, scene, links, bins, minimum = (self.runtime, self.scene, self.links, self.bins,
                                                self.minimum)
        n = links.count
        guarded = self._guard("patches", self.tree.num_patches, links.count_at, None)
        nearest = self.nearest = dataclasses.replace(self.nearest, count=n, count_at=guarded)
        reduce.clear_minimum(runtime, minimum)
        runtime.launch("links", "link_keys", n, links.data, n, guarded, *scene.args,
                       scene.faces64, scene.geometry.bins.k, self.tree.compact,
                       scene.geometry.config.front_bins, bins.fb_s, bins.fb_r, bins.kind,
                       nearest.dst, nearest.sender, nearest.dist, minimum.key)
        if minimum.key is None:
            reduce.write_minimum_passes(runtime, minimum, nearest)

    def keep_shortest(self, step: Step) -> None:
        """IV: list the indices of the links that hold their bin's minimum in ``step.size``
        slots (more: overflow, nothing listed): one-pass (``keep_one_pass``, the order the
        work-groups claim), or mark, scan and compact (the rounds' ``ROUNDS`` switch)."""
        if self.one_pass:
            self._keep_one_pass(step)
            return
        runtime, nearest = self.runtime, self.nearest
        n = nearest.count
        keep = runtime.empty(n, np.int8)
        reduce.mark_longer_into(runtime, nearest, self.minimum, keep)
        offsets = exclusive_scan(runtime, "flag", keep, n, nearest.count_at,
                                 self.counter("total"))
        guarded = self._guard("total", step.size, nearest.count_at, self.counter("recoded"))
        runtime.launch("links", "compact_kept", n, keep, offsets, n, guarded, self.kept)

    def _keep_one_pass(self, step: Step) -> None:
        """``keep_one_pass`` over whole work-groups covering the links' slots, then the kept
        count guarded against ``step.size``."""
        runtime, nearest, minimum = self.runtime, self.nearest, self.minimum
        local = runtime.group_size("links", ("keep_one_pass",), ROUND_LOCAL)
        runtime.launch_groups("links", "keep_one_pass", -(-nearest.count // local), local,
                              nearest.dst, nearest.dist, nearest.sender, nearest.count,
                              nearest.count_at, minimum.key, minimum.dist_bits, minimum.sender,
                              self.counter("kept"), step.size, self.kept,
                              self.counter("overflow"), cl.LocalMemory(4 * local))
        self._guard("kept", step.size, nearest.count_at, self.counter("recoded"))

    def recode_kept(self, step: Step) -> None:
        """IV: the form-factor weight of the kept links only, and their bins, kind, sender and
        distance from what ``write_minimum`` kept (``recode_kept``)."""
        scene, bins, nearest, out = self.scene, self.bins, self.nearest, self.recoded
        self.runtime.launch("links", "recode_kept", step.size, self.kept, step.size,
                            out.count_at, self.links.data, *scene.args, self.tree.compact,
                            scene.geometry.config.front_bins, scene.cosine_weight, bins.fb_s,
                            bins.fb_r, bins.kind, nearest.dst, nearest.sender, nearest.dist,
                            out.src, out.dst, out.kind, out.sender, out.weight, out.dist)

    def status(self, step: Step) -> None:
        """Overflow, links, rounds, NP and recoded links into the status words (a refinement
        has no NP or recoded links: it writes its link count there)."""
        links = self.links.count_at
        patches = self.counter("patches") if self.creation else links
        recoded_at = self.recoded.count_at if self.creation else links
        self.runtime.launch_group("links", "write_status", 1, self.counter("overflow"), links,
                                  self.counter("rounds"), patches, recoded_at,
                                  self.status_words)


def _own_copy(runtime: Runtime, array: DeviceArray) -> DeviceArray:
    """A new device array with the contents of ``array`` (enqueued)."""
    copy = runtime.empty(array.length, array.dtype)
    runtime.copy(copy, array, array.length)
    return copy
