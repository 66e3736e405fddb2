"""Fast paths: link refinement and whole link creation replayed from capacity plans, and the
bounce as one CUDA graph.

Link refinement and link creation are ``framework.flow.capacity``'s planned paths: the first
call for a ``plan_key`` runs the framework's staged flow on this backend's own stages (exact,
with host reads), which gives the result and the size of every round; ``plan_capacities`` grows
those sizes, and ``fast_plan`` lowers the framework's schedule of steps (``flow.schedule``) to
Warp's kernels, every launch sized to them, counts kept on the device. On
CUDA the recording is captured once in a CUDA graph and replayed; on the CPU the same launches
run directly. A replay reads one small status (overflow flag and lengths); if a capacity
overflowed (or the queue was not empty after the planned rounds), the staged run is repeated and
the plan rebuilt from what it saw.

The returned links, tree and recoded links live in the plan's buffers: the next call on the
same layout overwrites them. The bounce (``FusedBounce``) needs no plan: its launch sizes are
known (NP, the recoded links), and on CUDA its four stages are captured once per set of arrays
(in the sparse storage once the state's layout of the links is resolved).
"""

from __future__ import annotations

import dataclasses

from collections.abc import Callable
from typing import Any

import warp as wp

from backends.warp.fast_creation import WarpLinkCreation
from backends.warp.fast_plan import WarpRefinement, gather_form, round_form
from backends.warp.device_graphs import Graphs
from backends.warp.light import WarpLight
from backends.warp import light_sparse
from backends.warp.light_storage import stages
from backends.warp.scene import WarpRecoded, WarpScene, WarpTree
from framework.toolkit import (Backend, PlannedLinkCreation, PlannedRefinement, StageGroup,
                               link_creation_build, refinement_build,
                               run_bounce)


def plan_key(scene: WarpScene) -> tuple:
    """What a plan's graph depends on: device, TREE layout, configuration, round and gather
    form.

    The face records (geometry, bounding boxes and so the oracle's tolerances) are not part of
    it: a plan copies them from the scene before every replay, so a moved scene with the same
    layout replays the same graph, and a replay that outgrows its capacities is planned anew.
    """
    geometry = scene.geometry
    return (scene.device, geometry.tree.offset.tobytes(), geometry.config,
            round_form(scene.device), gather_form(scene.device))


def fused_paths(backend: Backend) -> dict[StageGroup, Callable[..., Any]]:
    """New fused paths for ``backend`` (a WarpBackend), by group, with empty plan and graph
    caches: the planned LINK_REFINEMENT and LINK_CREATION, and the BOUNCE graph."""
    return {StageGroup.LINK_REFINEMENT: PlannedRefinement(
                backend, key=plan_key, build=refinement_build(WarpRefinement)),
            StageGroup.LINK_CREATION: PlannedLinkCreation(
                backend, key=plan_key, build=link_creation_build(WarpLinkCreation)),
            StageGroup.BOUNCE: FusedBounce()}


class FusedBounce:
    """``f(scene, tree, recoded, light) -> light``: gather -> push -> local -> pull as one call.

    On CUDA the four stages are captured in a CUDA graph the first time a combination of light
    state, recoded links and tree arrays is seen, and replayed afterwards (later bounces, and
    later frames whose init_light reused the state's arrays: a moving scene's frames upload
    into the same arrays, its plan returns the same tree and link arrays, and every launch is
    sized by a capacity with the length read on the device); on the CPU they run directly. A
    graph is keyed by every device address and launch size it captured, so a replay reads
    exactly the arrays it was given. The most recent ``MAX_GRAPHS`` graphs are kept. A sparse
    state's layout of the links (``light_sparse.prepare``: allocations, AR's read of its
    lengths) is resolved before, outside the graph; its bounce then allocates and reads nothing.
    """

    MAX_GRAPHS = 4

    def __init__(self):
        self.graphs = Graphs(self.MAX_GRAPHS)

    def __call__(self, scene: WarpScene, tree: WarpTree, recoded: WarpRecoded,
                 state: WarpLight) -> WarpLight:
        if stages.is_sparse(state):  # its layout resolved first, outside the graph
            light_sparse.prepare(scene, recoded, state)
        elif wp.get_device(scene.device).is_cuda:
            recoded = self.sized_by_capacity(recoded)
        self.graphs.run(scene.device, graph_key(scene, tree, recoded, state),
                        lambda: self._bounce(scene, tree, recoded, state))
        return state

    @staticmethod
    def sized_by_capacity(recoded: WarpRecoded) -> WarpRecoded:
        """The links launched over their capacity (the gather reads the length on the device),
        so the frames of a moving scene, whose link counts differ, replay one graph."""
        return dataclasses.replace(recoded, size=None)

    @staticmethod
    def _bounce(scene, tree, recoded, state):
        return run_bounce(WarpBounce(scene, tree, recoded), state)


@dataclasses.dataclass(frozen=True)
class WarpBounce:
    """The framework's bounce steps (``BOUNCE_STEPS``) on one scene, tree and recoded links."""

    scene: WarpScene
    tree: WarpTree
    recoded: WarpRecoded

    def gather(self, state: WarpLight) -> WarpLight:
        return stages.gather(self.scene, self.recoded, state)

    def push(self, state: WarpLight) -> WarpLight:
        return stages.push(self.scene, self.tree, state)

    def local(self, state: WarpLight) -> WarpLight:
        return stages.local(self.scene, self.tree, state, state.direct)

    def pull(self, state: WarpLight) -> WarpLight:
        return stages.pull(self.scene, self.tree, state)


def graph_key(scene: WarpScene, tree: WarpTree, recoded: WarpRecoded, state: WarpLight) -> tuple:
    """Everything a captured bounce depends on: array addresses and lengths, launch sizes,
    scalars."""
    return ("bounce", scene.graph_key(), tree.graph_key(), recoded.graph_key(),
            state.graph_key())
