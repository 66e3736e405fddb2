"""A fake backend for the harness and flow logic: the reference's stages, with every StageGroup
declared fused and the fast paths built on ``framework.flow.capacity`` like a GPU backend's.

Its "plan" records the capacities it was built with; a replay runs the reference's staged flow
(the work a device would do in one graph) and raises the overflow flag where an observed size
exceeds a capacity, exactly as device-side counts would. So the replay / overflow / rebuild
logic, the harness's fast mode and the gates run here without a GPU.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from backends.reference import ReferenceBackend
from framework.core.stages import Capabilities, StageGroup
from framework.flow import capacity
from framework.flow.capacity import CapacityPlan, ReplayStatus, Sizes


def _fits(sizes: Sizes, plan: CapacityPlan) -> bool:
    rounds_fit = len(sizes.rounds) <= len(plan.rounds) and all(
        n <= c for n, c in zip(sizes.rounds, plan.rounds))
    pushed_fit = all(n <= c for n, c in zip(sizes.pushed, plan.pushed))
    return rounds_fit and pushed_fit and sizes.links <= plan.links and sizes.kept <= plan.kept


@dataclass
class FakePlan:
    """Stands for a backend's recorded launches sized to ``capacities``."""

    backend: "FusedReference"
    capacities: CapacityPlan
    link_creation: bool
    replays: int = 0
    last: tuple = field(default=())

    def replay(self, scene) -> ReplayStatus:
        self.replays += 1
        observe = (capacity.observe_link_creation if self.link_creation
                   else lambda backend, geometry, s: capacity.observe_refinement(backend, s))
        self.last, sizes = observe(self.backend.stages, scene.geometry, scene)
        return ReplayStatus(overflow=not _fits(sizes, self.capacities), links=sizes.links,
                            rounds=len(sizes.rounds), patches=sizes.patches, recoded=sizes.kept)

    def result(self, status: ReplayStatus) -> tuple:
        return self.last


class FusedReference(ReferenceBackend):
    """The reference with fused LINK_REFINEMENT, LINK_CREATION and BOUNCE paths.

    ``capacity_scale`` multiplies every planned capacity (below 1: the next replay overflows,
    to exercise the rebuild). ``fused_calls`` counts calls per group.
    """

    name = "fused-reference"
    capabilities = Capabilities(float64=True, atomics=False, fused=frozenset(StageGroup))

    def __init__(self, device: str = "cpu", capacity_scale: float = 1.0):
        super().__init__(device)
        self.stages = ReferenceBackend(device)  # the staged flow a plan's replay runs
        self.capacity_scale = capacity_scale
        self.fused_calls: dict[StageGroup, int] = {group: 0 for group in StageGroup}
        self.release_caches()

    def release_caches(self) -> None:
        self.refinement = capacity.PlannedRefinement(self.stages, self._key,
                                                     self._builder(link_creation=False))
        self.creation = capacity.PlannedLinkCreation(self.stages, self._key,
                                                     self._builder(link_creation=True))

    @staticmethod
    def _key(scene) -> tuple:
        geometry = scene.geometry
        return (geometry.tree.offset.tobytes(), geometry.config)

    def _builder(self, link_creation: bool):
        def build(scene, capacities: CapacityPlan) -> FakePlan:
            return FakePlan(self, _scaled(capacities, self.capacity_scale), link_creation)
        return build

    def fused(self, group: StageGroup):
        paths = {StageGroup.LINK_REFINEMENT: self.refinement,
                 StageGroup.LINK_CREATION: self.creation, StageGroup.BOUNCE: self._bounce}

        def counted(*args):
            self.fused_calls[group] += 1
            return paths[group](*args)
        return counted

    def init_light(self, scene, tree, direct):
        self._direct = direct  # a fused bounce gets no E_direct argument
        return super().init_light(scene, tree, direct)

    def _bounce(self, scene, tree, recoded, state):
        state = self.push(scene, tree, self.gather(scene, recoded, state))
        return self.pull(scene, tree, self.local(scene, tree, state, self._direct))


def _scaled(plan: CapacityPlan, scale: float) -> CapacityPlan:
    def s(n: int) -> int:
        return int(n * scale)
    return CapacityPlan(rounds=tuple(s(n) for n in plan.rounds), links=s(plan.links),
                        pushed=tuple(s(n) for n in plan.pushed), patches=s(plan.patches),
                        kept=s(plan.kept))
