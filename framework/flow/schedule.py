"""The fused schedules: one description of each fused path, which every backend lowers.

A fused link creation runs without host reads: every launch is sized by a ``CapacityPlan`` and
the lengths stay on the device. What it computes, and in which order, is written here once, as
a ``Schedule`` of ``Step`` records: the refinement rounds with their queue capacities, the
compact tree, the push-down rounds, the bin search and recode, and for Implicit Visibility the
reduction before the recode (the minimum per receiver bin is written from the bin search of the
final links, the longer links are dropped, and only the kept links are recoded: the form factor
of a dropped link is never computed).

A backend supplies a ``Lowering``: one method per step name (its kernels for that step, over the
buffers of one plan) and the way its framework records and replays work (a CUDA graph, Warp's
graph capture, OpenCL's recorded command sequence, or nothing on a CPU, where the steps run
again). ``ScheduledPlan`` walks the steps in order, which is the only place the order lives, and
keeps the trace of the steps it recorded; the trace's steps are equal across backends
(``tests/test_schedule.py``). A new fused variant is a change to
``link_creation_schedule`` and one step method per backend.

The fused bounce is described here too (``BOUNCE_STEPS``): a backend's ``BounceLowering`` binds
its four steps to one scene, tree and set of links, and ``run_bounce`` calls them in order.

A frame of a moving scene is a schedule too (``FRAME_STEPS``, ``frame_schedule``): pose,
upload, link creation, light, render, settle; ``framework.dynamic.frames`` walks its steps and
records them in each frame's result, so that every backend's frames are seen to run the same
steps in the same order, posed on the host or on the device, staged, fast or as one graph.

The memory of a plan comes in phases (``MEMORY_PHASES``): the arrays of one phase are used in
no other, so a backend may lay every phase over the same allocation.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from framework.flow.capacity import CapacityPlan, ReplayStatus


@dataclass(frozen=True)
class Step:
    """One step of a fused schedule.

    Attributes:
        name: the ``Lowering`` method that runs it (``STEPS``).
        index: the refinement round or push-down round it is (0 for other steps).
        size: its launch size: a round's queue slots (round 0: the root links; ``root``: the
            chunk's pairs), a push-down
            round's output slots, the kept links' slots (0 where the plan's arrays say it).
        following: a refinement round: the slots of the next round's queue (0 after the
            last: any child then raises the overflow flag).
        start: a root chunk (``root``, ``index`` the chunk): its first pair.
    """

    name: str
    index: int = 0
    size: int = 0
    following: int = 0
    start: int = 0

    def label(self) -> str:
        """The step as the trace writes it, e.g. ``round[2](4096->1024)``, ``root[1](272+16)``."""
        if self.name == "root":
            return f"root[{self.index}]({self.start}+{self.size})"
        if self.name == "round":
            return f"round[{self.index}]({self.size}->{self.following})"
        if self.name == "push_down":
            return f"push_down[{self.index}]({self.size})"
        return f"{self.name}({self.size})" if self.size else self.name


#: Every step a schedule may hold, in the order a link creation runs them, with what it does.
STEPS: dict[str, str] = {
    "start": "reset the plan's counters and overflow flag",
    "root": "chunk `index` of the root round: the pairs `start` .. `start` + `size` - 1 "
            "(`framework.flow.roots`) that the root oracle does not cull become round 0's "
            "queue, compacted in pair order by a scan (more than its slots: overflow); the "
            "final links and rounds of the chunks before it stay (the rounds that follow "
            "refine this chunk)",
    "round": "one refinement round: oracle, scan and refine of the queue into the next queue "
             "and the final links; children past `following` raise the overflow flag",
    "close_rounds": "the final links' length and the number of rounds that had links (the "
                    "most of any chunk)",
    "mark": "mark used patches: every patch of a final link and its ancestors",
    "topology": "scan of the marks, NP (past capacities.patches: overflow), the compact tree",
    "push_down": "one push-down round of the final links into `size` slots (more: overflow)",
    "recode": "AR: bin search and recode (bins, form-factor weight, distance) of every final "
              "link",
    "write_minimum": "IV: bin search of every final link (its receiver and sender bins kept) "
                     "and the minimum (distance, sender) per receiver bin",
    "keep_shortest": "IV: mark the longer links and compact the indices of the kept ones into "
                     "`size` slots (more: overflow)",
    "recode_kept": "IV: recode only the kept links, from their kept bins",
    "status": "the replay's status words (overflow, links, rounds, NP, recoded links)",
}

#: The phases of a link-creation plan's memory: the arrays of each phase are dead in the others.
MEMORY_PHASES: dict[str, str] = {
    "refinement": "the two queues of the rounds (the largest round after the first, each) and "
                  "a backend's per-link decisions, counts and offsets",
    "tree": "the marks and their scan (T each)",
    "after_tree": "the push-down rounds' counts and offsets, and for IV each final link's "
                  "receiver and sender bin, the minimum per receiver bin (NP bound x n/2) and "
                  "the kept links' indices",
}


@dataclass(frozen=True)
class Schedule:
    """The steps of one fused path for one CapacityPlan.

    Attributes:
        kind: ``refinement`` or ``link_creation``.
        method: ``ar`` or ``iv`` (link creation), ``""`` for a refinement.
        capacities: the plan the steps are sized by.
        steps: the steps in the order they run.
    """

    kind: str
    method: str
    capacities: CapacityPlan
    steps: tuple[Step, ...]

    def trace(self) -> tuple[str, ...]:
        """Every step's label, in order."""
        return tuple(step.label() for step in self.steps)


def _rounds(capacities: CapacityPlan) -> list[Step]:
    """Every planned round; with root chunks, a ``root`` step per chunk (launched over the
    chunk's pairs) and its rounds (round 0 over the chunk's root links: at most its pairs and
    the plan's root slots; every later round at the plan's capacity)."""
    rounds = capacities.rounds
    steps = [Step("round", index, size, rounds[index + 1] if index + 1 < len(rounds) else 0)
             for index, size in enumerate(rounds)]
    if not capacities.chunks:
        return steps
    chunked = []
    for chunk, (start, count) in enumerate(capacities.chunks):
        first = Step("round", 0, min(count, rounds[0]), steps[0].following)
        chunked += [Step("root", chunk, count, start=start), first, *steps[1:]]
    return chunked


def refinement_schedule(capacities: CapacityPlan) -> Schedule:
    """Oracle -> scan -> refine for every planned round, then the status."""
    steps = [Step("start"), *_rounds(capacities), Step("close_rounds"), Step("status")]
    return Schedule("refinement", "", capacities, tuple(steps))


def link_creation_schedule(capacities: CapacityPlan, method: str) -> Schedule:
    """The whole link creation of ``method`` (``ar`` or ``iv``): the rounds, mark and topology,
    one push-down round per ``capacities.pushed``, then AR's recode or IV's reduction before
    its recode.

    Raises:
        ValueError: for a method other than ``ar`` or ``iv``.
    """
    if method not in ("ar", "iv"):
        raise ValueError(f"a link creation's method is 'ar' or 'iv', got {method!r}")
    steps = [Step("start"), *_rounds(capacities), Step("close_rounds"), Step("mark"),
             Step("topology")]
    steps += [Step("push_down", index, size) for index, size in enumerate(capacities.pushed)]
    if method == "iv":
        steps += [Step("write_minimum"), Step("keep_shortest", size=capacities.kept),
                  Step("recode_kept", size=capacities.kept)]
    else:
        steps.append(Step("recode"))
    steps.append(Step("status"))
    return Schedule("link_creation", method, capacities, tuple(steps))


class Lowering(abc.ABC):
    """A backend's form of a schedule: its kernels for each step over the buffers of one plan,
    and how its framework records and replays them.

    A subclass is made for one ``Schedule`` (``lower(scene, schedule)``), allocates its buffers
    from ``schedule.capacities`` and implements every step the schedules use. Step methods take
    the ``Step`` and return nothing: what a step makes stays in the lowering's buffers for the
    steps after it. A lowering never loops over rounds, orders steps or sizes a capacity; the
    ``ScheduledPlan`` that drives it does.
    """

    #: Whether ``issue``, ``pending`` and ``settle`` are apart (a frame may issue the link
    #: creation and read its status after the pixels: ``flow.deferred``).
    deferred = False

    @abc.abstractmethod
    def capture(self, record: Callable[[], None]) -> None:
        """Records ``record()``, which issues every step, once: a device graph or a recorded
        command sequence; on a device without one, nothing (``launch`` then runs it)."""

    @abc.abstractmethod
    def launch(self, record: Callable[[], None]) -> None:
        """Enqueues the captured work, or runs ``record()`` where nothing was captured."""

    @abc.abstractmethod
    def refresh(self, scene: Any) -> None:
        """Copies ``scene``'s posed arrays (same TREE layout) into the plan's own."""

    @abc.abstractmethod
    def read_status(self) -> Sequence[int]:
        """The status words of the last launch (``ReplayStatus`` field order), once done."""

    @abc.abstractmethod
    def result(self, status: ReplayStatus) -> tuple:
        """What the fused path returns after a launch that reported ``status`` without an
        overflow: ``(links, rounds)`` or ``(links, tree, recoded, rounds)``."""

    def pending(self) -> tuple:
        """``deferred`` lowerings: (links, tree, recoded) of the launch not yet settled."""
        raise NotImplementedError(f"{type(self).__name__} does not defer its status")

    def run(self, step: Step) -> None:
        """Runs ``step`` by its name."""
        method = getattr(self, step.name, None)
        if step.name not in STEPS or method is None:
            raise NotImplementedError(f"{type(self).__name__} lowers no step {step.name!r}")
        method(step)


class ScheduledPlan:
    """A ``capacity.Plan``: a schedule's steps recorded once by a lowering, replayed after.

    Attributes:
        schedule: the steps it runs.
        lowering: the backend's kernels and recording.
        capacities: the schedule's CapacityPlan.
        trace: the steps of the last recording (or direct run), in the order they ran.
    """

    def __init__(self, schedule: Schedule, lowering: Lowering):
        self.schedule = schedule
        self.lowering = lowering
        self.capacities = schedule.capacities
        self.trace: tuple[Step, ...] = ()
        lowering.capture(self.record)

    def record(self) -> None:
        """Issues every step of the schedule, in order, through the lowering."""
        trace = []
        for step in self.schedule.steps:
            self.lowering.run(step)
            trace.append(step)
        self.trace = tuple(trace)

    def replay(self, scene: Any) -> ReplayStatus:
        """Refreshes the scene's arrays, runs the plan and reads its status."""
        self.issue(scene)
        return self.settle()

    def issue(self, scene: Any) -> None:
        self.lowering.refresh(scene)
        self.lowering.launch(self.record)

    def settle(self) -> ReplayStatus:
        return ReplayStatus.from_words(self.lowering.read_status())

    def result(self, status: ReplayStatus) -> tuple:
        return self.lowering.result(status)


class DeferredScheduledPlan(ScheduledPlan):
    """A ScheduledPlan whose issue and status read are apart (``flow.deferred.DeferredPlan``)."""

    def pending(self) -> tuple:
        return self.lowering.pending()


def scheduled_plan(schedule: Schedule, lowering: Lowering) -> ScheduledPlan:
    """The plan that drives ``lowering`` through ``schedule``, deferred where it can be."""
    kind = DeferredScheduledPlan if lowering.deferred else ScheduledPlan
    return kind(schedule, lowering)


Lower = Callable[[Any, Schedule], Lowering]


def refinement_build(lower: Lower) -> Callable[[Any, CapacityPlan], ScheduledPlan]:
    """``build(scene, capacities)`` for ``capacity.PlannedRefinement``: the refinement schedule
    lowered by ``lower(scene, schedule)``."""
    def build(scene: Any, capacities: CapacityPlan) -> ScheduledPlan:
        schedule = refinement_schedule(capacities)
        return scheduled_plan(schedule, lower(scene, schedule))
    return build


def link_creation_build(lower: Lower) -> Callable[[Any, CapacityPlan], ScheduledPlan]:
    """``build(scene, capacities)`` for ``capacity.PlannedLinkCreation``: the link-creation
    schedule of the scene's method (``scene.geometry.config.method``) lowered by
    ``lower(scene, schedule)``."""
    def build(scene: Any, capacities: CapacityPlan) -> ScheduledPlan:
        schedule = link_creation_schedule(capacities, scene.geometry.config.method)
        return scheduled_plan(schedule, lower(scene, schedule))
    return build


#: The fused bounce (ALGORITHM.md section 6), in order; each step takes the light state the one
#: before returned and returns the state the next reads.
BOUNCE_STEPS = ("gather", "push", "local", "pull")


class BounceLowering(Protocol):
    """A backend's four bounce steps over one scene, tree and recoded links (bound when it is
    made), each ``state -> state``; the direct light rides in the state since ``init_light``."""

    def gather(self, state: Any) -> Any: ...

    def push(self, state: Any) -> Any: ...

    def local(self, state: Any) -> Any: ...

    def pull(self, state: Any) -> Any: ...


def run_bounce(lowering: BounceLowering, state: Any) -> Any:
    """One fused bounce: ``BOUNCE_STEPS`` through ``lowering``, in order."""
    for name in BOUNCE_STEPS:
        state = getattr(lowering, name)(state)
    return state


#: One frame of a moving scene (ALGORITHM.md section 8), in the order ``frame_schedule`` gives
#: and ``framework.dynamic.frames`` runs them, with what each does.
FRAME_STEPS: dict[str, str] = {
    "pose": "the scene at time t: its host geometry (posed a frame ahead where it can be) or, "
            "posed on the device, the poses of its groups",
    "upload": "the posed scene on the device: Backend.upload, or Backend.upload_posed of the "
              "rest scene and the poses",
    "link_creation": "links, compact tree and recoded links (flow.pipeline; in fast mode "
                     "through a plan whose counts are read at settle where it can be)",
    "light": "direct light, initial light and the `size` bounces (flow.transport)",
    "render": "render and tone mapping issued (Backend.issue_display)",
    "settle": "the pixels and the link creation's counts waited for; a plan that overflowed is "
              "regrown, and link creation, light and render run again on it",
}


def frame_schedule(bounces: int) -> tuple[Step, ...]:
    """The steps of one frame with ``bounces`` bounces (``FRAME_STEPS``, in order).

    Raises:
        ValueError: ``bounces`` is not an integer >= 0.
    """
    if isinstance(bounces, bool) or not isinstance(bounces, int) or bounces < 0:
        raise ValueError(f"bounces: got {bounces!r}, expected an integer >= 0")
    return (Step("pose"), Step("upload"), Step("link_creation"), Step("light", size=bounces),
            Step("render"), Step("settle"))
