"""Link creation issued without waiting for its counts, for the frames of a moving scene.

A fast frame reads two things to the host: the link-creation status (overflow flag, NP, NL) and
its pixels. Read in line, the status stops the host until link creation has run, and the device
then idles while the host issues the light transport. A plan that can be issued apart from its
status (``DeferredPlan``) hands the frame its links, tree and recoded links at once: sized by
the plan's capacities, their lengths on the device, which is all the light transport and the
render read. The status is read after the pixels, at the frame's one synchronisation
(``PendingCreation.settle``). If the replay overflowed, the plan is regrown then and the frame
runs again on it: the frame that outgrew its plan costs one more recording and one more frame,
and no frame shows a result computed past a capacity.

A backend opts in through its plans; ``start_link_creation`` falls back to ``create_links`` for
every other case (staged modes, no plan cached yet, plans without ``issue``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from framework.core.geometry import SceneGeometry
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.flow import frame_graph
from framework.flow.capacity import PlannedLinkCreation, ReplayStatus
from framework.flow.pipeline import LinkCreation, Mode, create_links, fused_creation, select_fused


@runtime_checkable
class DeferredPlan(Protocol):
    """A link-creation plan whose replay and status read are apart (``replay`` = ``issue`` then
    ``settle``)."""

    def issue(self, scene: Any) -> None:
        """Refreshes the scene's arrays in the plan and enqueues its replay and the copy of its
        status to the host, without waiting for either."""

    def pending(self) -> tuple:
        """(links, tree, recoded) of the issued replay in the plan's buffers, their lengths on
        the device only; the tree's patch count is at most the plan's ``capacities.patches``,
        which the replay checks (a larger one overflows)."""

    def settle(self) -> ReplayStatus:
        """Waits for the issued replay's status and reads it."""


@dataclass
class PendingCreation:
    """A link creation issued on ``scene`` whose counts are not read yet: ``links``, ``tree`` and
    ``recoded`` as ``DeferredPlan.pending`` gives them."""

    backend: Backend
    geometry: SceneGeometry
    scene: Any
    path: PlannedLinkCreation
    plan: DeferredPlan
    links: Any
    tree: Any
    recoded: Any

    def settle(self) -> LinkCreation | None:
        """The LinkCreation with its counts, once the status is read; None if the replay
        overflowed (the path then holds a regrown plan: run the work again)."""
        result = self.path.settled(self.scene, self.plan, self.plan.settle())
        if result is None:
            return None
        return fused_creation(self.backend, self.geometry, self.scene, result)


def start_link_creation(backend: Backend, geometry: SceneGeometry, timer: StageTimer,
                        mode: Mode, scene: Any = None) -> PendingCreation | LinkCreation:
    """Uploads ``geometry`` (timed as ``upload``) unless ``scene`` is its upload already, and
    issues its link creation: a PendingCreation where ``mode`` fuses link creation through a
    cached plan that can be issued apart from its status (timed as ``link_creation``, the
    device's time on a device clock), else the finished ``create_links``."""
    if scene is None:
        with timer.measure(Stage.UPLOAD):
            scene = backend.upload(geometry)
    fused = select_fused(backend, mode, StageGroup.LINK_CREATION)
    plan = fused.cached(scene) if isinstance(fused, PlannedLinkCreation) else None
    if not isinstance(plan, DeferredPlan):
        frame_graph.refuse("link creation reads its counts (no plan issued apart from them)")
        return create_links(backend, geometry, timer, mode, scene)
    with timer.measure(StageGroup.LINK_CREATION):
        plan.issue(scene)
    return PendingCreation(backend, geometry, scene, fused, plan, *plan.pending())
