"""Warp's lowering of the framework's fused schedules (``framework.flow.schedule``).

A lowering owns copies of the scene's arrays (refreshed before each replay, so a moved scene
with the same TREE layout replays the same graph), every buffer of one ``CapacityPlan``, and on
CUDA the captured graph. Each step of the schedule is one method issuing that step's kernels;
the framework's ``ScheduledPlan`` calls them in the schedule's order, inside a Warp graph
capture on CUDA and directly on the CPU.
"""

from __future__ import annotations

import warp as wp

from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import refine as kf
from backends.warp.kernels import rounds as kround
from backends.warp.patch import SceneData
from backends.warp.fast_memory import Part, PhaseMemory
from backends.warp.scene import (WarpLinks, WarpScene, device_int, empty_links,
                                 fill_root_links, root_scratch)
from framework.toolkit import (STATUS_WORDS, Lowering, ReplayStatus, Schedule, Step, Switch,
                               collector_paused, frame_graph, num_root_pairs)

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


class WarpRefinement(Lowering):
    """The refinement schedule: oracle -> scan -> refine for each planned round.

    Args:
        scene: the scene whose layout this plan serves.
        schedule: its ``capacities`` give ``rounds``, the launch size of each round's queue
            (round 0: the root links; children beyond the last round's successor capacity, 0,
            raise the overflow flag), and ``links``, the slots of the final link list.
    """

    deferred = True

    def __init__(self, scene: WarpScene, schedule: Schedule):
        device = self.device = scene.device
        capacities = self.capacities = schedule.capacities
        self.data = _own_copy(scene.data)
        self.num_faces = scene.num_faces
        self.pairs = num_root_pairs(scene.num_faces)
        # round 0's queue: chunked, a chunk's root links (the pairs the root oracle does not
        # cull: the plan's root slots), filled by each ``root`` step; else every root link,
        # made again by each ``start`` (which pairs are culled moves with a moving scene)
        self.initial = empty_links(
            max(capacities.rounds[0] if capacities.chunks else self.pairs, 1), device)
        rounds = capacities.rounds
        self.one_pass = round_form(device) == "one-pass"
        self._share_memory(max((*rounds[1:], 1)), 0 if self.one_pass else max(rounds))
        self.totals = wp.zeros(1, dtype=wp.vec2i, device=device)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=device)
        self.root_scratch = root_scratch(
            max((n for _, n in capacities.chunks), default=self.pairs), device, self.overflow)
        self.rounds = wp.zeros(1, dtype=wp.int32, device=device)
        self.links = self.final_links = empty_links(capacities.links, device)
        self.status_words = wp.zeros(STATUS_WORDS, dtype=wp.int32, device=device)
        on_host = not wp.get_device(device).is_cuda
        self.host_status = self.status_words if on_host else wp.zeros(
            STATUS_WORDS, dtype=wp.int32, device="cpu", pinned=True)
        # one-pass: each round's cursor, then each round's queue length
        self.cursors = wp.zeros(2 * len(rounds), dtype=wp.int64, device=device)
        self.unmarked = wp.empty(0, dtype=wp.int32, device=device)  # a refinement flags nothing
        self.graph = None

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

    # -- recording and replay ---------------------------------------------------------------

    def capture(self, record) -> None:
        """On CUDA, ``record()`` captured in one Warp graph; on the CPU nothing (``launch``
        runs it)."""
        if wp.get_device(self.device).is_cuda:
            with collector_paused(), wp.ScopedCapture(device=self.device) as capture:
                record()
            self.graph = capture.graph

    def refresh(self, scene: WarpScene) -> None:
        wp.copy(self.data.faces, scene.data.faces)
        frame_graph.note(("plan", id(self), *arrays_key(scene.data.faces)), self)

    def launch(self, record) -> None:
        """The graph replayed (or ``record()`` where none was captured, or while a frame graph
        inlines it), then on CUDA the status copied to the pinned host words, all enqueued."""
        if self.graph is not None and not frame_graph.inlined():
            wp.capture_launch(self.graph)
        else:
            record()
        if self.host_status is not self.status_words:
            wp.copy(self.host_status, self.status_words)

    def read_status(self) -> list[int]:
        """The status of the last ``launch``, once the stream has reached it."""
        if self.host_status is not self.status_words:
            wp.synchronize_stream(wp.get_device(self.device).stream)
        return self.host_status.numpy().tolist()

    # -- the steps --------------------------------------------------------------------------

    def start(self, step: Step) -> None:
        """The flags and counters a replay starts from; without root chunks, every root link of
        the plan's faces as they are now (the pairs the root oracle does not cull)."""
        self.overflow.zero_()
        self.final_links = self.links   # the push-down rounds replace it
        self.rounds.zero_()
        self.links.count.zero_()
        if self.one_pass:
            self.cursors.zero_()
        if not self.capacities.chunks:
            fill_root_links(self.initial, self.data, 0, self.pairs, self.root_scratch,
                            self.device)

    def root(self, step: Step) -> None:
        """Root chunk ``step.index``: one-pass, the chunk before closed into the final list's
        length and the rounds (its cursors zeroed); then the chunk's root links, the pairs the
        root oracle does not cull, into round 0's queue (more than its slots: overflow)."""
        if self.one_pass and step.index > 0:
            self._close_chunk()
        fill_root_links(self.initial, self.data, step.start, step.size, self.root_scratch,
                        self.device)

    def round(self, step: Step) -> None:
        """Round ``step.index``: one fused kernel (``kernels.rounds``) on a cursor of its own,
        or the oracle, a scan, the totals, refine and the advance."""
        index = step.index
        queue = self.initial if index == 0 else self.queues[(index - 1) % 2]
        nxt = self.queues[index % 2]
        if self.one_pass:
            self._one_pass_round(step, queue, nxt)
        else:
            self._three_pass_round(step, queue, nxt)

    def _one_pass_round(self, step: Step, queue: WarpLinks, nxt: WarpLinks) -> None:
        planned = len(self.capacities.rounds)
        cursors, counts = self.cursors[:planned], self.cursors[planned:]
        blocks = -(-step.size // kround.ROUND_BLOCK)
        wp.launch(kround.round_kernel, dim=blocks * kround.ROUND_BLOCK,
                  block_dim=kround.ROUND_BLOCK, device=self.device,
                  inputs=[self.data, queue.sender, queue.receiver, self.initial.count,
                          cursors, step.index, self.cursors[step.index:step.index + 1],
                          step.following, self.links.capacity, nxt.sender, nxt.receiver,
                          self.links.sender, self.links.receiver, self.overflow,
                          *self.occupancy(), counts, self.links.count])

    def _three_pass_round(self, step: Step, queue: WarpLinks, nxt: WarpLinks) -> None:
        dim = step.size
        wp.launch(kf.oracle_kernel, dim=dim, device=self.device,
                  inputs=[self.data, queue.sender, queue.receiver, queue.count, self.decision,
                          self.counts])
        wp.utils.array_scan(self.counts[:dim], self.offsets[:dim], inclusive=False)
        wp.launch(kf.totals_kernel, dim=1, device=self.device,
                  inputs=[self.counts, self.offsets, dim, self.links.count, step.following,
                          self.links.capacity, self.totals, self.overflow])
        wp.launch(kf.refine_kernel, dim=dim, device=self.device,
                  inputs=[self.data, queue.sender, queue.receiver, queue.count, self.decision,
                          self.offsets, self.links.count, nxt.sender, nxt.receiver,
                          self.links.sender, self.links.receiver])
        wp.launch(kf.advance_kernel, dim=1, device=self.device,
                  inputs=[queue.count, self.totals, self.overflow, nxt.count,
                          self.links.count, self.rounds, step.index])

    def close_rounds(self, step: Step) -> None:
        """One-pass: the last chunk closed (three-pass rounds keep the final list's length and
        the rounds as they go)."""
        if self.one_pass:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """One-pass, after a chunk's rounds: one thread adds its final links to the list's
        length and keeps the most rounds; the cursors are zeroed for the next chunk."""
        planned = len(self.capacities.rounds)
        self._launch(kround.close_rounds_kernel, 1,
                     [self.cursors[:planned], self.cursors[planned:], planned,
                      self.links.count, self.rounds])
        self.cursors.zero_()

    def occupancy(self) -> tuple[int, wp.array]:
        """(mark, occupied) for the one-pass round: a refinement alone flags nothing."""
        return 0, self.unmarked

    def _launch(self, kernel, dim: int, inputs: list) -> None:
        wp.launch(kernel, dim=dim, device=self.device, inputs=inputs)

    def status(self, step: Step) -> None:
        """The replay's status words in one thread (``ReplayStatus`` field order)."""
        count = self.links.count
        self._write_status(count, count, count)

    def _write_status(self, patches: wp.array, recoded: wp.array, links: wp.array) -> None:
        self._launch(kf.status_kernel, 1, [self.overflow, links, self.rounds, patches, recoded,
                                           self.status_words])

    # -- results ----------------------------------------------------------------------------

    def result(self, status: ReplayStatus) -> tuple[WarpLinks, int]:
        """(links, rounds) of the replay that reported ``status``; the links live in the
        plan's buffers."""
        return self.links_result(status), status.rounds

    def links_result(self, status: ReplayStatus) -> WarpLinks:
        links = self.final_links
        return WarpLinks(links.sender, links.receiver, links.count, status.links)
