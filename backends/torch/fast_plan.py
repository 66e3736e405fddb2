"""Link refinement and link creation sized to a ``CapacityPlan``, counts kept on the device.

Every tensor of a replay has a length fixed by the plan; the counts (queue, final links, NP,
pushed and kept links) are 0-dim int64 tensors, and slots past a count hold placeholders that
name valid TREE nodes. Nothing is read to the host until the one status read at the end, so on
CUDA the whole recording is captured once in a ``torch.cuda.CUDAGraph`` and replayed; on the
CPU the same operations run directly. A plan is the ``Plan`` of ``framework.flow.capacity``.
"""

from __future__ import annotations

import dataclasses

import torch

from backends.torch import kernels, light, recode, refine, tree
from backends.torch.fast_compact import (kernel_push_down, planned_marks, planned_reduce,
                                         planned_tree)
from backends.torch.kernels.refine import advance_kernel, refine_kernel
from backends.torch.scene_upload import owned, refresh
from backends.torch.scene import (INDEX, Links, PlannedSlots, Recoded, TorchScene, Tree, gather,
                                  slots_below)
from framework.flow.capacity import STATUS_WORDS, CapacityPlan, ReplayStatus
from framework.flow.capture import collector_paused


def _expand(counts: torch.Tensor, ends: torch.Tensor,
            capacity: int) -> tuple[torch.Tensor, torch.Tensor]:
    """For ``capacity`` output slots of a list where item i fills ``counts[i]`` slots up to
    ``ends[i]`` (its inclusive scan; (N,) int64 each, N >= 1): the item of each slot and the
    slot's rank within it, (capacity,) int64 each. A binary search of each slot in ``ends``
    finds its item (``repeat_interleave`` without a host size; a running maximum, cummax,
    took 0.66 ms a round on an H100 against tens of microseconds); slots past the total
    belong to the last item with slots."""
    starts = ends - counts
    slots = torch.arange(capacity, device=counts.device)
    last = torch.clamp(ends[-1] - 1, min=-1)  # the last filled slot (-1: none, item 0)
    item = torch.searchsorted(ends, torch.minimum(slots, last), right=True)
    return item, slots - gather(starts, item)


def _root_pair(scene: TorchScene) -> torch.Tensor:
    """(2,) int64: the first root link's sender and receiver (a scene file has 2 faces at
    least); node 0 twice for a scene built with one face, which has no link to place."""
    pair = torch.stack([scene.initial_sender[:1], scene.initial_receiver[:1]]).view(-1)
    return pair if pair.shape[0] == 2 else torch.zeros(2, dtype=INDEX, device=scene.device)


def _placeholder(links: Links, valid: torch.Tensor) -> Links:
    """``links`` with the slots past ``valid`` replaced by slot 0 (a real link when any)."""
    s, r = links.sender, links.receiver
    return Links.of(torch.where(valid, s, s[:1]), torch.where(valid, r, r[:1]))


def _eager_rounds(scene: TorchScene, queue: Links, final: torch.Tensor,
                  sizes: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The planned rounds in tensor ops (``_eager_round`` each), from the root links ``queue``:
    (final links, rounds, overflow) as ``_kernel_rounds`` returns them."""
    device = scene.device
    count = torch.full((), queue.sender.shape[0], dtype=INDEX, device=device)
    num_final = torch.zeros((), dtype=INDEX, device=device)
    rounds = torch.zeros((), dtype=INDEX, device=device)
    overflow = torch.zeros((), dtype=torch.bool, device=device)
    for index, dim in enumerate(sizes):
        if dim == 0:   # no root links (one face): every round is empty
            break
        following = sizes[index + 1] if index + 1 < len(sizes) else 0
        rounds = rounds + (count > 0).to(INDEX)
        queue, children, num_final = _eager_round(scene, queue, count, final, num_final,
                                                  following)
        overflow = overflow | (children > following)
        count = torch.minimum(children, torch.full_like(children, following))
    return num_final, rounds, overflow


def _eager_round(scene: TorchScene, queue: Links, count: torch.Tensor, final: torch.Tensor,
                 num_final: torch.Tensor, following: int
                 ) -> tuple[Links, torch.Tensor, torch.Tensor]:
    """One planned round in tensor ops: oracle of the first ``count`` queued links (0-dim
    int64), FINAL links into ``final`` ((2, capacity + 1) int64, the last slot a spare) after
    the ``num_final`` there, children into a queue of ``following`` slots.

    Returns:
        (next queue, children made, final links after this round), the counts 0-dim int64
        (either may exceed its capacity: the caller raises the overflow flag).
    """
    capacity = final.shape[1] - 1
    decision = refine.oracle(scene, queue, count).decision
    is_final = decision == refine.FINAL
    final_end = num_final + torch.cumsum(is_final, 0)
    slot = torch.where(is_final & (final_end <= capacity), final_end - 1, capacity)
    final[0].index_copy_(0, slot, queue.sender)
    final[1].index_copy_(0, slot, queue.receiver)
    counts = refine.child_counts(decision)
    ends = torch.cumsum(counts, 0)
    if following:
        parent, rank = _expand(counts, ends, following)
        queue = refine.children_at(scene, queue, decision, parent, rank)
    return queue, ends[-1], final_end[-1]


def _kernel_rounds(scene: TorchScene, queue: Links, final: torch.Tensor,
                   sizes: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The planned rounds in Triton kernels (CUDA), three a round and a scan: the oracle writes
    the packed counts ``children << 32 | final``, ``torch.cumsum`` scans them, ``refine_kernel``
    writes finals into ``final`` ((2, capacity + 1) int64) and children at their offsets, and
    ``advance_kernel`` updates the round's state (count, final links, rounds, overflow: one
    int64 tensor) in place. Slots of the next queue past its count are left as they are (the
    next oracle does not read them).

    Returns:
        (final links, rounds, overflow) as 0-dim tensors, int64, int64 and bool, the final
        links unclamped.
    """
    device = scene.device
    state = torch.zeros(4, dtype=INDEX, device=device)
    state[0].fill_(queue.sender.shape[0])   # a fill, not a host copy (graph capture)
    count, num_final = state[0:1], state[1:2]
    for index, dim in enumerate(sizes):
        if dim == 0:   # no root links (one face): every round is empty
            break
        following = sizes[index + 1] if index + 1 < len(sizes) else 0
        packed = torch.empty(dim, dtype=INDEX, device=device)
        decision = refine._oracle_kernel(scene, queue, count, packed).decision
        ends = torch.cumsum(packed, 0)
        nxt = Links.of(torch.empty(following, dtype=INDEX, device=device),
                       torch.empty(following, dtype=INDEX, device=device))
        kernels.launch(refine_kernel, dim, queue.sender, queue.receiver, decision, ends, count,
                       dim, num_final, final.shape[1] - 1, scene.nodes.child0, final[0],
                       final[1], nxt.sender, nxt.receiver, following)
        kernels.launch(advance_kernel, 1, ends, dim - 1, state, following)
        queue = nxt
    return state[1], state[2], state[3] != 0


def planned_push_down(compact_tree: Tree, links: Links, count: torch.Tensor,
                      capacity: int) -> tuple[Links, torch.Tensor]:
    """One push-down round of the first ``count`` links (0-dim int64) into ``capacity`` slots,
    in Triton kernels where ``kernels.enabled`` (``fast_compact.kernel_push_down``). Returns
    the (capacity,) int64 links, slots past the pushed ones holding slot 0's, and their total
    (0-dim int64; it may pass ``capacity``)."""
    device = links.sender.device
    if kernels.enabled(device):
        return kernel_push_down(compact_tree, links, count, capacity)
    valid = slots_below(links.sender.shape[0], count, device)
    first, repeats = tree.push_repeats(compact_tree, links.receiver)
    repeats = torch.where(valid, repeats, 0)
    ends = torch.cumsum(repeats, 0)
    parent, rank = _expand(repeats, ends, capacity)
    pushed = tree.pushed_links(compact_tree, links, first, parent, rank.clamp(0, 3))
    total = ends[-1]
    return _placeholder(pushed, slots_below(capacity, total, device)), total


#: The word of a status (``ReplayStatus`` field order) holding the recoded links' count.
STATUS_RECODED = [f.name for f in dataclasses.fields(ReplayStatus)].index("recoded")


class RefinementPlan:
    """Oracle -> scan -> refine for ``len(capacities.rounds)`` rounds.

    Args:
        scene: the scene whose layout this plan serves; the plan keeps a copy of its posed
            tables (``scene_upload.owned``) and refreshes it from the scene of each replay.
        capacities: ``rounds``, the queue slots of each round (round 0: the root links;
            children past the next round's slots, or any after the last round, raise the
            overflow flag), and ``links``, the slots of the final link list.
    """

    def __init__(self, scene: TorchScene, capacities: CapacityPlan):
        self.scene = owned(scene)
        self.device = scene.device
        self.capacities = capacities
        self.graph = None
        self.outputs: dict[str, torch.Tensor] | None = None
        self.extra: list[int] = []   # the last status read's words past ReplayStatus's
        if self.device.type == "cuda":
            self._capture()

    def _capture(self) -> None:
        """Records ``record`` in a CUDA graph after one warm-up run on a side stream (it makes
        the constant tables and warms the allocator)."""
        stream = torch.cuda.Stream(self.device)
        stream.wait_stream(torch.cuda.current_stream(self.device))
        with torch.cuda.stream(stream):
            self.record()
        torch.cuda.current_stream(self.device).wait_stream(stream)
        self.graph = torch.cuda.CUDAGraph()
        with collector_paused(), torch.cuda.graph(self.graph):
            self.outputs = self.record()

    def record(self) -> dict[str, torch.Tensor]:
        """Every operation of the plan; returns its output tensors, the status last."""
        out = self.record_refinement()
        none = torch.zeros_like(out["count"])   # no tree, no recoded links
        out["status"] = torch.stack([out["overflow"].to(INDEX), out["count"], out["rounds"],
                                     none, none])
        return out

    def record_refinement(self) -> dict[str, torch.Tensor]:
        """The refinement rounds: final links (``links`` + 1 slots, the last a spare), their
        count, the rounds run and the overflow flag (0-dim tensors)."""
        scene, capacity, device = self.scene, self.capacities.links, self.device
        queue = Links.of(scene.initial_sender, scene.initial_receiver)
        # Free slots hold a root link (distinct faces, so every later gather and direction is
        # finite) until a final link is written there.
        final = _root_pair(scene).unsqueeze(1).repeat(1, capacity + 1)
        sizes = self.capacities.rounds
        if kernels.enabled(device):
            num_final, rounds, overflow = _kernel_rounds(scene, queue, final, sizes)
        else:
            num_final, rounds, overflow = _eager_rounds(scene, queue, final, sizes)
        overflow = overflow | (num_final > capacity)
        num_final = torch.minimum(num_final, torch.full_like(num_final, capacity))
        links = _placeholder(Links.of(final[0, :capacity], final[1, :capacity]),
                             slots_below(capacity, num_final, device))
        return {"sender": links.sender, "receiver": links.receiver, "count": num_final,
                "rounds": rounds.clamp(min=1), "overflow": overflow}

    def replay(self, scene: TorchScene) -> ReplayStatus:
        """Refreshes the plan's copy of the scene (one copy), runs the plan, reads its status
        (one read; the words past ReplayStatus's are kept in ``extra`` for ``result``)."""
        refresh(self.scene, scene)
        if self.graph is not None:
            self.graph.replay()
        else:
            self._keep(self.record())
        values = self.outputs["status"].tolist()
        self.extra = values[STATUS_WORDS:]
        return ReplayStatus.from_words(values[:STATUS_WORDS])

    def _keep(self, outputs: dict[str, torch.Tensor]) -> None:
        """The outputs of a run without a graph, copied into the first run's tensors: as a
        graph's outputs do, every replay's results live at the same addresses (so the light
        arrays and bounce keyed by them are reused on the CPU as on CUDA)."""
        if self.outputs is None:
            self.outputs = outputs
            return
        for name, value in outputs.items():
            self.outputs[name].copy_(value)

    def result(self, status: ReplayStatus) -> tuple[Links, int]:
        """(links, rounds) of the replay that reported ``status``, in the plan's buffers."""
        return self.links_result(status), status.rounds

    def links_result(self, status: ReplayStatus) -> Links:
        out = self.outputs
        return Links.of(out["sender"][:status.links], out["receiver"][:status.links])


class LinkCreationPlan(RefinementPlan):
    """Refinement followed by mark, topology, push-down, bin search, recode and IV reduction.

    Args:
        capacities: as for ``RefinementPlan``, and ``pushed``, the link slots after each
            push-down round; ``patches``, the NP bound of the compact arrays (at most T);
            ``kept``, IV: the slots of the reduced links (more raise the overflow flag).
    """

    def record(self) -> dict[str, torch.Tensor]:
        out = self.record_refinement()
        overflow, links, count = out["overflow"], Links.of(out["sender"], out["receiver"]), out["count"]
        compact_tree, num_patches, walk = planned_tree(self.scene, planned_marks(
            self.scene, links, count), self.capacities.patches)
        overflow = overflow | (num_patches > self.capacities.patches)
        for capacity in self.capacities.pushed:
            links, count, overflow = self.record_push_down(compact_tree, links, count, capacity,
                                                           overflow)
        recoded = recode.recode_links(self.scene, compact_tree, links,
                                      recode.bin_search(self.scene, links, count))
        recoded_count = count
        if self.scene.method == "iv":
            recoded, recoded_count, overflow = self.record_reduce(recoded, count, overflow)
        status = torch.cat([torch.stack([overflow.to(INDEX), count, out["rounds"], num_patches,
                                         recoded_count]), walk])
        fields = {f"tree.{name}": getattr(compact_tree, name)
                  for name in ("compact", "key", "level", "parent", "first_child")}
        fields.update({f"recoded.{name}": getattr(recoded, name) for name in Recoded.COLUMNS})
        return {"sender": links.sender, "receiver": links.receiver, "status": status, **fields}

    def record_push_down(self, compact_tree: Tree, links: Links, count: torch.Tensor,
                         capacity: int, overflow: torch.Tensor
                         ) -> tuple[Links, torch.Tensor, torch.Tensor]:
        """One push-down round of the first ``count`` links into ``capacity`` slots."""
        pushed, total = planned_push_down(compact_tree, links, count, capacity)
        limit = torch.full_like(total, capacity)
        return pushed, torch.minimum(total, limit), overflow | (total > capacity)

    def record_reduce(self, recoded: Recoded, count: torch.Tensor, overflow: torch.Tensor
                      ) -> tuple[Recoded, torch.Tensor, torch.Tensor]:
        """IV: the shortest link per receiver bin among the first ``count``, in ``kept`` slots."""
        capacity = self.capacities.kept
        kept, total = planned_reduce(recoded, count,
                                     self.capacities.patches * self.scene.front_bins, capacity)
        limit = torch.full_like(total, capacity)
        return kept, torch.minimum(total, limit), overflow | (total > capacity)

    def result(self, status: ReplayStatus) -> tuple[Links, Tree, Recoded, int]:
        """(links, tree, recoded, rounds) of the replay that reported ``status``, views of the
        plan's buffers cut to the counts read; the tree has its walk's sizes (``extra``)."""
        out, patches = self.outputs, status.patches
        compact_tree = Tree(compact=out["tree.compact"], num_patches=patches,
                            walk_sizes=light.walk_sizes(self.extra),
                            **{name: out[f"tree.{name}"][:patches]
                               for name in ("key", "level", "parent", "first_child")})
        slots = Recoded(**{name: out[f"recoded.{name}"] for name in Recoded.COLUMNS})
        planned = PlannedSlots(self.scene, slots, out["status"][STATUS_RECODED])
        recoded = Recoded(**{name: getattr(slots, name)[:status.recoded]
                             for name in Recoded.COLUMNS}, planned=planned)
        return self.links_result(status), compact_tree, recoded, status.rounds
