"""Recorded launch sequences of the fast paths, sized to a ``CapacityPlan``, counts on the device.

A plan owns copies of the scene's arrays (refreshed before each replay, so a moved scene with
the same TREE layout replays the same graph), every buffer, and on CUDA the captured graph. It is
the ``Plan`` of ``framework.flow.capacity``: ``replay(scene)`` reads one ``ReplayStatus``,
``result(status)`` is what the fused path returns.
"""

from __future__ import annotations

import warp as wp

from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import recode as kr
from backends.warp.kernels import reduce as kv
from backends.warp.kernels import refine as kf
from backends.warp.kernels import rounds as kround
from backends.warp.kernels import tree as kt
from backends.warp.patch import SceneData
from backends.warp.fast_memory import Part, PhaseMemory
from backends.warp.scene import (WarpLinks, WarpRecoded, WarpScene, WarpTree, device_int,
                                 empty_links, root_links)
from framework.core.switches import Switch
from framework.flow.capacity import STATUS_WORDS, CapacityPlan, ReplayStatus
from framework.flow import frame_graph
from framework.flow.capture import collector_paused

#: How a planned round runs: one fused pass (``kernels.rounds``) or oracle, scan and refine;
#: in one-pass form the IV reduction also marks and compacts in one block pass
#: (``kernels.reduce.keep_shortest_kernel``).
#: Three passes on the CPU, where a block is one lane and the tile operations cost more than
#: they save (AR refinement at 256 bins, A_min 1/256: 41 ms against 45 ms on 2 cores); one pass
#: on CUDA, gated on an H100 and faster there (AR link creation at 256 bins, A_min 1/1024:
#: 0.476 ms against 0.592 ms, reports/gpu/h100-2026-12-15).
ROUNDS = Switch("LINKBENCH_WARP_ROUNDS", ("one-pass", "three-pass"),
                {"cpu": "three-pass", "cuda": "one-pass"})


#: How an AR bounce gathers the links of a planned link creation: atomic adds into each
#: receiver bin, or one thread per receiver bin over the links sorted by it (the plan recodes
#: them into their bins' slots: a count, a scan and a claim per link). Atomic everywhere: on
#: an H100 at 256 bins, A_min 1/1024 the segmented bounce took 0.178 ms against 0.203 ms, but
#: its link creation 0.668 ms against 0.592 ms, so one link creation and three bounces break
#: even and link creation alone loses; it also costs the plan two arrays of the bins (about
#: 29 B per link).
GATHER = Switch("LINKBENCH_WARP_GATHER", ("atomic", "segmented"),
                {"cpu": "atomic", "cuda": "atomic"})


def _kind(device: str) -> str:
    return "cuda" if wp.get_device(device).is_cuda else "cpu"


def round_form(device: str) -> str:
    """``one-pass`` or ``three-pass``: how a plan on ``device`` runs its rounds (``ROUNDS``)."""
    return ROUNDS.value(_kind(device))


def gather_form(device: str) -> str:
    """``atomic`` or ``segmented``: how an AR bounce on ``device`` gathers a plan's links
    (``GATHER``)."""
    return GATHER.value(_kind(device))


def _own_copy(data: SceneData) -> SceneData:
    copy = SceneData()
    for name in ("num_faces", "omega_bin", "k", "half", "method"):
        setattr(copy, name, getattr(data, name))
    copy.faces = wp.clone(data.faces)
    copy.offset = wp.clone(data.offset)
    copy.cosine_weight = wp.clone(data.cosine_weight)
    return copy


class RefinementPlan:
    """Oracle -> scan -> refine for ``len(capacities.rounds)`` rounds.

    Args:
        scene: the scene whose layout this plan serves.
        capacities: ``rounds``, the launch size of each round's queue (round 0: the root links;
            children beyond the last round's successor capacity, 0, raise the overflow flag),
            and ``links``, the slots of the final link list.
    """

    def __init__(self, scene: WarpScene, capacities: CapacityPlan):
        device = self.device = scene.device
        self.data = _own_copy(scene.data)
        self.capacities = capacities
        self.initial = root_links(self.data.offset, scene.num_faces, device)
        rounds = capacities.rounds
        largest = max(rounds)
        self.one_pass = round_form(device) == "one-pass"
        self._share_memory(max((*rounds[1:], 1)), 0 if self.one_pass else largest)
        self.totals = wp.zeros(1, dtype=wp.vec2i, device=device)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=device)
        self.rounds = wp.zeros(1, dtype=wp.int32, device=device)
        self.links = empty_links(capacities.links, device)
        self.status = wp.zeros(STATUS_WORDS, dtype=wp.int32, device=device)
        on_host = not wp.get_device(device).is_cuda
        self.host_status = self.status if on_host else wp.zeros(
            STATUS_WORDS, dtype=wp.int32, device="cpu", pinned=True)
        # one-pass: each round's cursor, then each round's queue length
        self.cursors = wp.zeros(2 * len(rounds), dtype=wp.int64, device=device)
        self.unmarked = wp.empty(0, dtype=wp.int32, device=device)  # a refinement flags nothing
        self.graph = None
        self._build()

    def _share_memory(self, queue_slots: int, per_link: int) -> None:
        """The refinement's queues and, three-pass, its per-link decisions, counts and offsets
        (``per_link`` each), and the phases of ``after_refinement``, in one ``PhaseMemory``."""
        refinement = [(f"queue{k}.{end}", queue_slots, wp.int32) for k in range(2)
                      for end in ("sender", "receiver")]
        refinement += [("decision", per_link, wp.int32), ("counts", per_link, wp.vec2i),
                       ("offsets", per_link, wp.vec2i)]
        after = self.after_refinement()
        self.memory = PhaseMemory(self.device, [refinement, *after])
        arrays = self.memory.arrays
        self.queues = [WarpLinks(arrays[f"queue{k}.sender"], arrays[f"queue{k}.receiver"],
                                 device_int(0, self.device), 0) for k in range(2)]
        for name in ("decision", "counts", "offsets", *(p[0] for phase in after for p in phase)):
            setattr(self, name, arrays[name])

    def after_refinement(self) -> list[list[Part]]:
        """The phases after the refinement rounds, each its arrays used in no other phase
        (none for a refinement alone)."""
        return []

    def _build(self) -> None:
        if wp.get_device(self.device).is_cuda:
            with collector_paused(), wp.ScopedCapture(device=self.device) as capture:
                self.record()
            self.graph = capture.graph

    def record(self) -> None:
        """Issues every launch of the plan (captured on CUDA, run directly on the CPU)."""
        self.record_start()
        self.record_refinement()
        self.record_status(self.links.count, self.links.count, self.links.count)

    def record_refinement(self) -> None:
        if self.one_pass:
            self.record_one_pass_rounds()
        else:
            self.record_three_pass_rounds()

    def record_one_pass_rounds(self) -> None:
        """Each round one fused kernel (``kernels.rounds``) on a cursor of its own, then one
        thread for the final list's length and the rounds run."""
        rounds = self.capacities.rounds
        cursors, counts = self.cursors[:len(rounds)], self.cursors[len(rounds):]
        self.cursors.zero_()
        for index, dim in enumerate(rounds):
            queue = self.initial if index == 0 else self.queues[(index - 1) % 2]
            nxt = self.queues[index % 2]
            following = rounds[index + 1] if index + 1 < len(rounds) else 0
            blocks = -(-dim // kround.ROUND_BLOCK)
            wp.launch(kround.round_kernel, dim=blocks * kround.ROUND_BLOCK,
                      block_dim=kround.ROUND_BLOCK, device=self.device,
                      inputs=[self.data, queue.sender, queue.receiver, self.initial.count,
                              cursors, index, self.cursors[index:index + 1], following,
                              self.links.capacity, nxt.sender, nxt.receiver,
                              self.links.sender, self.links.receiver, self.overflow,
                              *self.occupancy(), counts])
        self._launch(kround.close_rounds_kernel, 1,
                     [cursors, counts, len(rounds), self.links.count, self.rounds])

    def occupancy(self) -> tuple[int, wp.array]:
        """(mark, occupied) for the one-pass round: a refinement alone flags nothing."""
        return 0, self.unmarked

    def record_three_pass_rounds(self) -> None:
        """Each round the oracle, a scan, the totals, refine and the advance."""
        rounds = self.capacities.rounds
        for index, dim in enumerate(rounds):
            queue = self.initial if index == 0 else self.queues[(index - 1) % 2]
            nxt = self.queues[index % 2]
            following = rounds[index + 1] if index + 1 < len(rounds) else 0
            wp.launch(kf.oracle_kernel, dim=dim, device=self.device,
                      inputs=[self.data, queue.sender, queue.receiver, queue.count,
                              self.decision, self.counts])
            wp.utils.array_scan(self.counts[:dim], self.offsets[:dim], inclusive=False)
            wp.launch(kf.totals_kernel, dim=1, device=self.device,
                      inputs=[self.counts, self.offsets, dim, self.links.count, following,
                              self.links.capacity, self.totals, self.overflow])
            wp.launch(kf.refine_kernel, dim=dim, device=self.device,
                      inputs=[self.data, queue.sender, queue.receiver, queue.count,
                              self.decision, self.offsets, self.links.count, nxt.sender,
                              nxt.receiver, self.links.sender, self.links.receiver])
            wp.launch(kf.advance_kernel, dim=1, device=self.device,
                      inputs=[queue.count, self.totals, self.overflow, nxt.count,
                              self.links.count, self.rounds])

    def _launch(self, kernel, dim: int, inputs: list) -> None:
        wp.launch(kernel, dim=dim, device=self.device, inputs=inputs)

    def record_status(self, patches: wp.array, recoded: wp.array, links: wp.array) -> None:
        """The replay's status words in one thread (``ReplayStatus`` field order)."""
        self._launch(kf.status_kernel, 1, [self.overflow, links, self.rounds, patches, recoded,
                                           self.status])

    def record_start(self) -> None:
        """The flags and counters a replay starts from; the one-pass rounds set the final
        list's length and the rounds run themselves."""
        self.overflow.zero_()
        if not self.one_pass:
            self.rounds.zero_()
            self.links.count.zero_()

    def replay(self, scene: WarpScene) -> ReplayStatus:
        """Refreshes the scene arrays, runs the plan and reads its status (one small read, on
        CUDA into the plan's pinned host words)."""
        self.issue(scene)
        return self.settle()

    def issue(self, scene: WarpScene) -> None:
        """``replay`` without the wait: the scene's arrays copied in, the plan launched and, on
        CUDA, its status copied to the pinned host words, all enqueued on the device's stream."""
        wp.copy(self.data.faces, scene.data.faces)
        frame_graph.note(("plan", id(self), *arrays_key(scene.data.faces)), self)
        if self.graph is not None and not frame_graph.inlined():
            wp.capture_launch(self.graph)
        else:
            self.record()
        if self.host_status is not self.status:
            wp.copy(self.host_status, self.status)

    def settle(self) -> ReplayStatus:
        """The status of the last ``issue``, once the stream has reached it."""
        if self.host_status is not self.status:
            wp.synchronize_stream(wp.get_device(self.device).stream)
        return ReplayStatus.from_words(self.host_status.numpy())

    def result(self, status: ReplayStatus) -> tuple[WarpLinks, int]:
        """(links, rounds) of the replay that reported ``status``; the links live in the
        plan's buffers."""
        return self.links_result(status), status.rounds

    def links_result(self, status: ReplayStatus) -> WarpLinks:
        return WarpLinks(self.links.sender, self.links.receiver, self.links.count, status.links)


class LinkCreationPlan(RefinementPlan):
    """Refinement followed by mark, topology, push-down, then bin search and recode (AR) or bin
    search, the reduction and the recode of the links it keeps (IV).

    Args:
        capacities: as for ``RefinementPlan``, and ``pushed``, the link slots after each
            push-down round; ``patches``, the NP bound for the IV minimum array (at most T);
            ``kept``, IV: the slots of the reduced links (more raise the overflow flag).
    """

    def __init__(self, scene: WarpScene, capacities: CapacityPlan):
        device = scene.device
        self.tree_size = scene.tree_size
        self.half = scene.data.half
        self.iv = scene.geometry.config.method == "iv"
        self.patch_capacity = capacities.patches
        self.occupied = wp.zeros(self.tree_size, dtype=wp.int32, device=device)
        self.tree = WarpTree(*(wp.empty(self.tree_size, dtype=wp.int32, device=device)
                               for _ in range(5)), count=wp.zeros(1, dtype=wp.int32,
                                                                  device=device))
        self.pushed = [empty_links(c, device) for c in capacities.pushed]
        final = max((capacities.links, *capacities.pushed))
        self.final_slots = final
        # IV recodes only the links its reduction keeps (``record_reduce``)
        self.recoded = None if self.iv else _recoded_buffers(final, device)
        self.reduced = _recoded_buffers(capacities.kept, device) if self.iv else None
        bins = self.patch_capacity * self.half
        self.segmented = not self.iv and gather_form(device) == "segmented"
        self.bin_counts = wp.empty(bins if self.segmented else 0, dtype=wp.int32, device=device)
        self.bin_ends = wp.empty(bins if self.segmented else 0, dtype=wp.int32, device=device)
        super().__init__(scene, capacities)

    def after_refinement(self) -> list[list[Part]]:
        """Over the refinement's memory: the topology's marks and their scan (T each); the
        scratch pair of the push-down rounds, a segmented recode and the IV reduction (each
        link's dst bin and sender bin); for IV, in the same phase, the minimum per bin, the
        kept links' indices and in three-pass form the kept flags and their offsets. At 256
        bins, A_min 1/1024, without push-down and with the atomic gather, AR has no scratch."""
        uses = bool(self.pushed) or self.segmented or self.iv
        slots = self.final_slots if uses else 0
        tree = [("marks", self.tree_size, wp.int32), ("scanned", self.tree_size, wp.int32)]
        scratch = [("scratch", slots, wp.int32), ("scratch_offsets", slots, wp.int32)]
        if not self.iv:
            return [tree, scratch]
        flags = [] if self.one_pass else [("keep", slots, wp.int32),
                                          ("keep_offsets", slots, wp.int32)]
        minimum = ("minimum", self.patch_capacity * self.half, wp.uint64)
        kept = ("kept_links", self.reduced.capacity, wp.int32)
        return [tree, [*scratch, minimum, kept, *flags]]

    def record(self) -> None:
        self.record_start()
        self.occupied.zero_()
        self.record_refinement()
        self.record_tree()
        links = self.links
        for out in self.pushed:
            self.record_push_down(links, out)
            links = out
        self.final_links = links
        if self.iv:
            self.record_reduce(links)
        else:
            self.record_recode(links)
        result = self.reduced if self.iv else self.recoded
        self.record_status(self.tree.count, result.count, links.count)

    def occupancy(self) -> tuple[int, wp.array]:
        """The one-pass rounds flag the final links' subtrees as they write them."""
        return 1, self.occupied

    def record_tree(self) -> None:
        tree = self.tree
        if not self.one_pass:
            self._launch(kt.occupy_kernel, self.links.capacity,
                         [self.data, self.links.sender, self.links.receiver, self.links.count,
                          self.occupied])
        self._launch(kt.close_marks_kernel, self.tree_size, [self.data, self.occupied, self.marks])
        wp.utils.array_scan(self.marks, self.scanned, inclusive=False)
        # NP past the patch capacity overflows: IV's minimum array and a pending tree's bound
        self._launch(kt.planned_patch_count_kernel, 1,
                     [self.marks, self.scanned, self.patch_capacity, tree.count, self.overflow])
        self._launch(kt.topology_kernel, self.tree_size,
                     [self.data, self.marks, self.scanned, tree.compact, tree.key, tree.level,
                      tree.parent, tree.first_child])

    def record_push_down(self, links: WarpLinks, out: WarpLinks) -> None:
        dim, tree = links.capacity, self.tree
        pushed, offsets = self.scratch[:dim], self.scratch_offsets[:dim]
        self._launch(kt.push_down_count_kernel, dim,
                     [links.receiver, links.count, tree.compact, tree.first_child, pushed])
        wp.utils.array_scan(pushed, offsets, inclusive=False)
        self._launch(kt.scan_total_kernel, 1,
                     [pushed, offsets, dim, out.capacity, out.count, self.overflow])
        self._launch(kt.push_down_kernel, dim,
                     [links.sender, links.receiver, links.count, tree.compact, tree.first_child,
                      tree.key, offsets, out.sender, out.receiver])

    def record_recode(self, links: WarpLinks) -> None:
        dim, out = links.capacity, self.recoded
        if self.segmented:
            self.record_recode_by_bin(links)
        else:
            self._launch(kr.bin_search_recode_kernel, dim,
                         [self.data, links.sender, links.receiver, links.count,
                          self.tree.compact, out.kind, out.src, out.dst, out.weight, out.dist,
                          out.sender])
        wp.copy(out.count, links.count)

    def record_recode_by_bin(self, links: WarpLinks) -> None:
        """Recodes the links sorted by receiver bin (the segmented gather's order): each link's
        bins (kept in the push-down scratch arrays) and a count per receiver bin, their scan,
        then each link claims a slot of its bin and writes its record there."""
        dim, out, compact = links.capacity, self.recoded, self.tree.compact
        dst, sender_bin = self.scratch[:dim], self.scratch_offsets[:dim]
        self.bin_counts.zero_()
        self._launch(kr.bin_count_kernel, dim,
                     [self.data, links.sender, links.receiver, links.count, compact, dst,
                      sender_bin, self.bin_counts, self.overflow])
        wp.utils.array_scan(self.bin_counts, self.bin_ends, inclusive=False)
        self._launch(kr.recode_at_slot_kernel, dim,
                     [self.data, links.sender, links.receiver, links.count, compact, dst,
                      sender_bin, self.bin_ends, out.kind, out.src, out.dst, out.weight,
                      out.dist, out.sender])

    def record_reduce(self, links: WarpLinks) -> None:
        """IV: the bin search of the final links writes the minimum per bin and keeps each
        link's bins; the kept links are listed (``record_kept_list``); then one thread per
        kept link recodes it (``kernels.reduce``: the dropped links are never recoded)."""
        dim, out, compact = links.capacity, self.reduced, self.tree.compact
        link_dst, sender_bin = self.scratch[:dim], self.scratch_offsets[:dim]
        self._launch(kv.clear_minimum_kernel, self.minimum.shape[0],
                     [self.minimum, self.tree.count, self.half])
        self._launch(kv.bin_search_minimum_kernel, dim,
                     [self.data, links.sender, links.receiver, links.count, compact, link_dst,
                      sender_bin, self.minimum])
        self.record_kept_list(links, link_dst)
        self._launch(kv.recode_kept_kernel, out.capacity,
                     [self.data, links.sender, links.receiver, compact, link_dst, sender_bin,
                      self.kept_links, out.count, out.kind, out.src, out.dst, out.weight,
                      out.dist, out.sender])

    def record_kept_list(self, links: WarpLinks, link_dst: wp.array) -> None:
        """Mark longer links and compact: the indices of the links that hold their bin's
        minimum in ``kept_links`` and their number in the reduced links' count. One block pass
        and a check against the capacity in one-pass form; flags, their scan and total, and a
        compaction in three-pass form."""
        dim, out, compact = links.capacity, self.reduced, self.tree.compact
        kept_links = self.kept_links
        if self.one_pass:
            out.count.zero_()
            blocks = -(-dim // kv.REDUCE_BLOCK)
            wp.launch(kv.keep_shortest_kernel, dim=blocks * kv.REDUCE_BLOCK,
                      block_dim=kv.REDUCE_BLOCK, device=self.device,
                      inputs=[link_dst, links.sender, links.count, compact, self.minimum,
                              kept_links, out.count])
            self._launch(kt.check_capacity_kernel, 1, [out.count, out.capacity, self.overflow])
            return
        keep, offsets = self.keep[:dim], self.keep_offsets[:dim]
        self._launch(kv.mark_shortest_kernel, dim,
                     [link_dst, links.sender, links.count, compact, self.minimum, keep])
        wp.utils.array_scan(keep, offsets, inclusive=False)
        self._launch(kt.scan_total_kernel, 1,
                     [keep, offsets, dim, out.capacity, out.count, self.overflow])
        self._launch(kv.compact_kept_kernel, dim, [keep, offsets, links.count, kept_links])

    def result(self, status: ReplayStatus) -> tuple[WarpLinks, WarpTree, WarpRecoded, int]:
        """(links, tree, recoded, rounds) of the replay that reported ``status``, in the plan's
        buffers."""
        return (self.links_result(status), self.tree_result(status),
                self.recoded_result(status), status.rounds)

    def pending(self) -> tuple[WarpLinks, WarpTree, WarpRecoded]:
        """(links, tree, recoded) of the last ``issue`` before its status is read: lengths on
        the device only (``size`` None), the tree's NP at most its ``bound``, the plan's patch
        capacity (``record_tree`` raises the overflow flag past it)."""
        unread = ReplayStatus(False, None, None, None, None)
        return self.links_result(unread), self.tree_result(unread), self.recoded_result(unread)

    def links_result(self, status: ReplayStatus) -> WarpLinks:
        links = self.final_links
        return WarpLinks(links.sender, links.receiver, links.count, status.links)

    def tree_result(self, status: ReplayStatus) -> WarpTree:
        tree = self.tree
        return WarpTree(tree.compact, tree.key, tree.level, tree.parent, tree.first_child,
                        tree.count, status.patches, bound=self.patch_capacity)

    def recoded_result(self, status: ReplayStatus) -> WarpRecoded:
        out = self.reduced if self.iv else self.recoded
        return WarpRecoded(out.src, out.dst, out.kind, out.weight, out.dist, out.sender,
                           out.count, status.recoded, self.bin_ends if self.segmented else None)


def _recoded_buffers(capacity: int, device: str) -> WarpRecoded:
    ints = [wp.empty(capacity, dtype=wp.int32, device=device) for _ in range(4)]
    floats = [wp.empty(capacity, dtype=wp.float32, device=device) for _ in range(2)]
    return WarpRecoded(ints[0], ints[1], ints[2], floats[0], floats[1], ints[3],
                       wp.zeros(1, dtype=wp.int32, device=device))

