"""Fast paths: link refinement and whole link creation replayed from capacity plans, and the
bounce on reused buffers, on the CPU and on CUDA.

Link refinement and link creation are ``framework.flow.capacity``'s planned paths: the first
call for a ``plan_key`` runs the framework's staged flow on this backend's own stages (exact,
with host reads), which gives the result and the size of every round; ``plan_capacities`` grows
those sizes, and ``framework.flow.schedule`` writes the steps of the fused path for them once;
``fast_plan.TorchLowering`` lowers each step sized to them, counts kept on the device. On CUDA
the schedule is captured once in a ``torch.cuda.CUDAGraph`` and replayed; on the CPU the same
steps run directly, so the CPU tests cover the logic the graph replays. A replay reads one
small status; on an overflow the plan is regrown, or the staged run repeated and the plan
rebuilt.

No kernel is compiled (an earlier ``torch.compile`` of three stages cost 104 s of ``prepare``).
The returned links, tree and recoded links live in the plan's buffers: the next call on the same
layout overwrites them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import torch

from backends.torch import device_graphs, light_bounce
from backends.torch.device_graphs import Graphs, addresses
from backends.torch.fast_plan import TorchLowering
from backends.torch.light import LightState
from backends.torch.scene import PlannedSlots, Recoded, TorchScene, Tree
from backends.torch.scene_upload import layout_key
from framework.toolkit import (GROWTH, Backend, PlannedLinkCreation, PlannedRefinement, StageGroup,
                               link_creation_build, refinement_build)

FUSED = frozenset({StageGroup.LINK_REFINEMENT, StageGroup.LINK_CREATION, StageGroup.BOUNCE})


def plan_key(scene: TorchScene) -> tuple:
    """What a plan depends on: the scene's layout (``scene_upload.layout_key``: device, TREE layout,
    configuration, lights). A plan copies the scene's posed tables before each replay, so a
    moved scene with the same layout replays the same plan."""
    return layout_key(scene.geometry, scene.device)


CPU_GROWTH = 1.0  # on the CPU a padded slot costs what a real one does; a rebuild is cheap


def fused_paths(backend: Backend) -> dict[StageGroup, Callable[..., Any]]:
    """New fused paths for ``backend`` (a TorchBackend), by group, with empty caches. On the
    CPU the plans are the observed sizes plus the framework's slack (``CPU_GROWTH``): a scene
    that outgrows them costs one staged run and a new plan (no regrown plan, whose padded
    slots would cost what real ones do), and no graph is captured there."""
    cpu = backend.torch_device.type == "cpu"
    sizing = {"growth": CPU_GROWTH, "regrowth": None} if cpu else {"growth": GROWTH}
    refinement = refinement_build(TorchLowering)
    creation = link_creation_build(TorchLowering)
    return {StageGroup.LINK_REFINEMENT: PlannedRefinement(backend, key=plan_key,
                                                          build=refinement, **sizing),
            StageGroup.LINK_CREATION: PlannedLinkCreation(backend, key=plan_key,
                                                          build=creation, **sizing),
            StageGroup.BOUNCE: FusedBounce(slots=not cpu)}


class FusedBounce:
    """``f(scene, tree, recoded, light) -> light``: gather -> push -> local -> pull.

    Gather writes the new Lin into a buffer other than the state's Lin_prev (AR reads it), so
    that a bounce allocates nothing: the state's Lin where it is not Lin_prev (a frame's first
    bounce), else the Lin_prev the previous bounce consumed (``_target``). On CUDA a combination
    of buffers met a second time is captured in a CUDA graph and replayed after; one met once
    runs eagerly (a graph is keyed by every address and size it read, so a replay reads the
    arrays it was given). On the CPU the stages run directly. The most recent ``MAX_GRAPHS``
    graphs are kept.

    With ``slots`` (the default on CUDA), links from a planned link creation are gathered over
    every slot of the plan with the plan's scene (``light_bounce.bounce_into``): with the pooled light
    arrays and walk, the frames of a moving scene then meet the same buffers and replay one
    graph. Without it, only the links themselves are read (the CPU, where a padded slot costs
    what a real one does).
    """

    MAX_GRAPHS = 4
    MAX_SEEN = 64

    def __init__(self, slots: bool = True):
        self.slots = slots
        self.spare: torch.Tensor | None = None
        self.graphs = Graphs(self.MAX_GRAPHS, self.MAX_SEEN)

    def __call__(self, scene: TorchScene, tree: Tree, recoded: Recoded,
                 state: LightState) -> LightState:
        out = self._target(state)
        slots = recoded.planned if self.slots else None
        bounce = functools.partial(light_bounce.bounce_into, scene, tree, recoded, state, out, slots)
        if not device_graphs.captures_on(scene.device):
            return bounce()
        return self.graphs.run(graph_key(scene, recoded, state, out, slots), scene.device,
                               bounce, functools.partial(_warm, scene, tree, recoded, state,
                                                         out, slots))

    def _target(self, state: LightState) -> torch.Tensor:
        """The buffer this bounce's gather writes, never the Lin_prev it reads: the state's
        Lin where that is not Lin_prev (a frame's first bounce, whose Lin_prev is then free
        for the next), else the buffer the previous bounce read."""
        if state.incident_prev is not state.incident:
            self.spare = state.incident_prev
            return state.incident
        spare = self.spare
        if (spare is None or spare.shape != state.incident.shape
                or spare.data_ptr() == state.incident_prev.data_ptr()):
            spare = torch.empty_like(state.incident)
        out, self.spare = spare, state.incident_prev
        return out


def _warm(scene, tree, recoded, state: LightState, out: torch.Tensor, slots) -> None:
    """The warm-up of a bounce's capture: the bounce on copies of the light arrays, so the
    state's own are only written by the captured bounce (each replay then gives the same
    result object)."""
    copies = {name: getattr(state, name).clone() for name in
              ("incident", "exitant", "incident_prev", "dmin") if getattr(state, name) is not None}
    light_bounce.bounce_into(scene, tree, recoded, replace(state, **copies), out.clone(), slots)


def graph_key(scene: TorchScene, recoded: Recoded, state: LightState, out: torch.Tensor,
              slots: PlannedSlots | None = None) -> tuple:
    """Everything a captured bounce reads or writes, as (device, the address and shape of
    each link tensor and scene table, the same of each light array and walk tensor, method).
    The links are the ``slots`` they were cut from where given."""
    count = None
    if slots is not None:
        scene, recoded, count = slots.scene, slots.recoded, slots.count
    walk = state.hierarchy
    links = [scene.faces.emission, scene.faces.albedo, scene.cosine_weight, recoded.src,
             recoded.dst, recoded.kind, recoded.weight, recoded.dist, count]
    arrays = [state.incident, state.exitant, state.incident_prev, state.dmin, state.direct, out,
              walk.face, walk.leaves, *walk.parents, *walk.children]
    return (str(scene.device), addresses(links), addresses(arrays), scene.method)


def fused(backend: Backend, group: StageGroup) -> Callable[..., Any] | None:
    """The fused path of ``group`` where ``backend``'s capabilities declare it, else None."""
    if group not in backend.capabilities.fused:
        return None
    return backend.fused_paths[group]
