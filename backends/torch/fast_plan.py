"""The Torch lowering of the framework's fused schedules (``framework.flow.schedule``): each
step of a refinement or link creation in tensor ops, or in Triton kernels where
``kernels.enabled``, over buffers sized by the schedule's ``CapacityPlan``.

The steps hand each other their tensors on the lowering (the queue, the round state, the final
links, the compact tree, IV's bins and kept indices, the recoded links); the counts are 0-dim
int64 tensors, and slots past a count hold placeholders that name valid TREE nodes. Nothing is
read to the host until the one status read at the end, so on CUDA the whole schedule is
captured once in a ``torch.cuda.CUDAGraph`` and replayed; on the CPU the same steps run again
at every launch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import torch

from backends.torch import kernels, light, recode
from backends.torch.fast_compact import planned_marks, planned_push_down, planned_tree
from backends.torch.fast_reduce import planned_keep, planned_minimum
from backends.torch.fast_rounds import (FINALS, OVERFLOW, ROUNDS, eager_round, root_state,
                                        kernel_round, placeholder, root_pair, start_state)
from backends.torch.scene import (INDEX, Links, PlannedSlots, PlannedTree, Recoded, TorchScene,
                                  Tree, slots_below)
from backends.torch.scene_roots import planned_root_links
from backends.torch.scene_upload import owned, refresh
from framework.toolkit import (STATUS_WORDS, Lowering, ReplayStatus, Schedule, Step,
                               collector_paused, num_root_pairs)

#: The word of a status (``ReplayStatus`` field order) holding the recoded links' count.
STATUS_RECODED = [f.name for f in dataclasses.fields(ReplayStatus)].index("recoded")
TREE_COLUMNS = ("compact", "key", "level", "parent", "first_child")
#: What one step hands the next and the outputs do not hold.
TRANSIENT = ("queue", "state", "most", "final", "marks", "dst", "key", "minimum", "kept")


class TorchLowering(Lowering):
    """One schedule's steps on the plan's own copy of the scene.

    Args:
        scene: the scene whose layout the plan serves; the lowering keeps a copy of its posed
            tables (``scene_upload.owned``), refreshed from the scene of each launch.
        schedule: the steps and the CapacityPlan that sizes them: ``rounds`` (the queue slots
            of each round), ``links`` (the final link slots), ``patches`` (the NP bound),
            ``pushed`` (the slots after each push-down round), ``kept`` (IV: the reduced
            links' slots).

    Attributes:
        outputs: the tensors of the recorded launch, by name (the status words last written
            to ``status``); on CUDA the graph's, on the CPU the first launch's, into which
            later launches are copied (``_keep``).
        extra: the last status read's words past ReplayStatus's (the tree walk's counts).
    """

    def __init__(self, scene: TorchScene, schedule: Schedule):
        self.scene = owned(scene)
        self.device = scene.device
        self.schedule = schedule
        self.capacities = schedule.capacities
        self.graph: torch.cuda.CUDAGraph | None = None
        self.outputs: dict[str, torch.Tensor] | None = None
        self.made: dict[str, torch.Tensor] = {}
        self.extra: list[int] = []

    # Recording and replay.

    def capture(self, record: Callable[[], None]) -> None:
        """On CUDA: ``record()`` once on a side stream (it makes the constant tables and warms
        the allocator), then recorded in a CUDA graph. Elsewhere nothing: ``launch`` runs it."""
        if self.device.type != "cuda":
            return
        stream = torch.cuda.Stream(self.device)
        stream.wait_stream(torch.cuda.current_stream(self.device))
        with torch.cuda.stream(stream):
            record()
        torch.cuda.current_stream(self.device).wait_stream(stream)
        self.graph = torch.cuda.CUDAGraph()
        with collector_paused(), torch.cuda.graph(self.graph):
            record()
        self.outputs = self.made

    def launch(self, record: Callable[[], None]) -> None:
        if self.graph is not None:
            self.graph.replay()
        else:
            record()
            self._keep(self.made)

    def _keep(self, outputs: dict[str, torch.Tensor]) -> None:
        """The outputs of a launch without a graph, copied into the first launch's tensors: as
        a graph's outputs do, every launch's results live at the same addresses (so the light
        arrays and bounce keyed by them are reused on the CPU as on CUDA)."""
        if self.outputs is None:
            self.outputs = outputs
            return
        for name, value in outputs.items():
            self.outputs[name].copy_(value)

    def refresh(self, scene: TorchScene) -> None:
        refresh(self.scene, scene)

    def read_status(self) -> Sequence[int]:
        """The first STATUS_WORDS words of the status (one read); the rest, the walk's
        counts, are kept in ``extra`` for ``result``."""
        values = self.outputs["status"].tolist()
        self.extra = values[STATUS_WORDS:]
        return values[:STATUS_WORDS]

    def result(self, status: ReplayStatus) -> tuple:
        """Refinement: (links, rounds); link creation: (links, tree, recoded, rounds), views of
        the plan's buffers cut to the counts of ``status``; the tree has its walk's sizes."""
        out = self.outputs
        links = Links.of(out["sender"][:status.links], out["receiver"][:status.links])
        if self.schedule.kind == "refinement":
            return links, status.rounds
        patches = status.patches
        whole = PlannedTree(out["tree.key"], out["tree.level"], out["tree.first_child"],
                            out["status"])
        compact_tree = Tree(compact=out["tree.compact"], num_patches=patches,
                            walk_sizes=light.walk_sizes(self.extra), planned=whole,
                            **{name: out[f"tree.{name}"][:patches] for name in TREE_COLUMNS[1:]})
        slots = Recoded(**{name: out[f"recoded.{name}"] for name in Recoded.COLUMNS})
        planned = PlannedSlots(self.scene, slots, out["status"][STATUS_RECODED])
        recoded = Recoded(**{name: getattr(slots, name)[:status.recoded]
                             for name in Recoded.COLUMNS}, planned=planned)
        return links, compact_tree, recoded, status.rounds

    # The steps (``framework.flow.schedule.STEPS``).

    def start(self, step: Step) -> None:
        """The round state, the final list: ``links`` + 1 slots (the last a spare) holding a
        root link (distinct faces, so every later gather and direction is finite) until a
        final link is written there; without root chunks, every root link (the pairs the root
        oracle does not cull) as round 0's queue."""
        scene = self.scene
        self.queue = Links.of(*(torch.empty(0, dtype=INDEX, device=self.device),) * 2)
        self.state = start_state(self.queue)
        if not self.capacities.chunks:
            pairs = num_root_pairs(scene.num_faces)
            self.queue, kept = planned_root_links(scene, 0, pairs, pairs)
            self.state = root_state(self.state, kept, pairs)
        self.most = torch.zeros((), dtype=INDEX, device=self.device)
        self.final = root_pair(scene).unsqueeze(1).repeat(1, self.capacities.links + 1)

    def root(self, step: Step) -> None:
        """Root chunk ``step.index``: its root links (the pairs the root oracle does not cull,
        compacted into round 0's slots; more raise the overflow flag) as round 0's queue, the
        state after the chunks before (their final links kept; their most rounds in
        ``most``)."""
        self.most = torch.maximum(self.most, self.state[ROUNDS])
        slots = min(step.size, self.capacities.rounds[0])
        self.queue, kept = planned_root_links(self.scene, step.start, step.size, slots)
        self.state = root_state(self.state, kept, slots)

    def round(self, step: Step) -> None:
        """Oracle, scan and refine of the queue (``step.size`` slots) into the next queue
        (``step.following`` slots) and the final list. A queue without slots (a scene of one
        face has no root link) makes nothing, nor do the rounds after it."""
        if self.queue.sender.shape[0] == 0:
            return
        if kernels.enabled(self.device):
            self.queue = kernel_round(self.scene, self.queue, self.state, self.final,
                                      step.following)
        else:
            self.queue, self.state = eager_round(self.scene, self.queue, self.state,
                                                 self.final, step.following)

    def close_rounds(self, step: Step) -> None:
        """The final links (``links`` slots, placeholders past their count), their count
        clamped to the slots (more: overflow) and the rounds that had links (at least 1)."""
        capacity, state = self.capacities.links, self.state
        num_final = state[FINALS]
        self.overflow = (state[OVERFLOW] != 0) | (num_final > capacity)
        self.count = torch.minimum(num_final, torch.full_like(num_final, capacity))
        self.rounds = torch.maximum(self.most, state[ROUNDS]).clamp(min=1)
        self.links = placeholder(Links.of(self.final[0, :capacity], self.final[1, :capacity]),
                                 slots_below(capacity, self.count, self.device))

    def mark(self, step: Step) -> None:
        self.marks = planned_marks(self.scene, self.links, self.count)

    def topology(self, step: Step) -> None:
        """The compact tree in ``patches`` slots; NP past them raises the overflow flag."""
        self.tree, self.num_patches, self.walk = planned_tree(self.scene, self.marks,
                                                              self.capacities.patches)
        self.overflow = self.overflow | (self.num_patches > self.capacities.patches)

    def push_down(self, step: Step) -> None:
        """One push-down round of the final links into ``step.size`` slots."""
        pushed, total = planned_push_down(self.tree, self.links, self.count, step.size)
        self.links, self.count = pushed, torch.minimum(total, torch.full_like(total, step.size))
        self.overflow = self.overflow | (total > step.size)

    def recode(self, step: Step) -> None:
        """AR: bin search and recode of every final link slot."""
        bins = recode.bin_search(self.scene, self.links, self.count)
        self.recoded = recode.recode_links(self.scene, self.tree, self.links, bins)
        self.recoded_count = self.count

    def write_minimum(self, step: Step) -> None:
        """IV: each final link's receiver bin and order key, and the minimum per bin of the
        plan's NP x n/2 (``fast_reduce.planned_minimum``)."""
        bins = self.capacities.patches * self.scene.front_bins
        self.dst, self.key, self.minimum = planned_minimum(self.scene, self.tree, self.links,
                                                           self.count, bins)

    def keep_shortest(self, step: Step) -> None:
        """IV: the indices of the kept links in ``step.size`` slots (more: overflow)."""
        self.kept, total = planned_keep(self.dst, self.key, self.minimum, self.count, step.size)
        self.recoded_count = torch.minimum(total, torch.full_like(total, step.size))
        self.overflow = self.overflow | (total > step.size)

    def recode_kept(self, step: Step) -> None:
        """IV: bin search and recode of the kept links alone, in link order."""
        self.recoded = recode.recode_indexed(self.scene, self.tree, self.links, self.kept,
                                             self.recoded_count)

    def status(self, step: Step) -> None:
        """The status words (ReplayStatus field order; no tree or recoded links for a
        refinement), then a link creation's walk counts, and the outputs of the launch."""
        made = {"sender": self.links.sender, "receiver": self.links.receiver}
        if self.schedule.kind == "refinement":
            none = torch.zeros_like(self.count)
            words = [self.overflow.to(INDEX), self.count, self.rounds, none, none]
            made["status"] = torch.stack(words)
        else:
            words = [self.overflow.to(INDEX), self.count, self.rounds, self.num_patches,
                     self.recoded_count]
            made["status"] = torch.cat([torch.stack(words), self.walk])
            made.update({f"tree.{name}": getattr(self.tree, name) for name in TREE_COLUMNS})
            made.update({f"recoded.{name}": getattr(self.recoded, name)
                         for name in Recoded.COLUMNS})
        self.made = made
        for name in TRANSIENT:   # what no later launch reads: freed as a recording's locals were
            self.__dict__.pop(name, None)
