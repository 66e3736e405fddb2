"""Fast paths: link refinement and whole link creation replayed from capacity plans, and the
bounce as one call.

Link refinement and link creation are ``framework.flow.capacity``'s planned paths: the first
call for a ``plan_key`` runs the framework's staged flow on this backend's own stages (exact,
with a host read per round), which gives the result and the size of every round;
``plan_capacities`` grows those sizes, and ``fast_plan`` enqueues every launch sized to them on
the one in-order queue, counts kept on the device, and reads one small status at the end. If a
capacity overflowed (or the queue was not empty after the planned rounds), the staged run is
repeated and the plan rebuilt from what it saw.

The bounce (``fused_bounce``) has no host read to remove: its launch sizes (NP, the recoded
links, the inner patches per level) are known on the host since link creation and init light.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from backends.opencl import light
from backends.opencl.device_runtime import Runtime
from backends.opencl.fast_plan import LinkCreationPlan, RefinementPlan
from backends.opencl.scene import DeviceScene, Recoded, Tree
from framework.core.stages import Backend, StageGroup
from framework.flow.capacity import PlannedLinkCreation, PlannedRefinement

#: The groups the backend fuses.
FUSED_GROUPS = frozenset({StageGroup.LINK_REFINEMENT, StageGroup.LINK_CREATION,
                          StageGroup.BOUNCE})


def plan_key(runtime: Runtime, scene: DeviceScene) -> tuple:
    """What a plan depends on: device, TREE layout and configuration. The face records are
    not part of it: a replay reads the scene's buffers, so a moved scene with the same layout
    replays the same plan (and one that outgrows its capacities is planned anew)."""
    geometry = scene.geometry
    return (runtime.named.name, geometry.tree.offset.tobytes(), geometry.config)


def fused_paths(backend: Backend, runtime: Runtime) -> dict[StageGroup, Callable[..., Any]]:
    """New fused paths for ``backend`` (an OpenCLBackend on ``runtime``), by group, with empty
    plan caches."""
    key = functools.partial(plan_key, runtime)
    return {StageGroup.LINK_REFINEMENT: PlannedRefinement(
                backend, key=key, build=functools.partial(RefinementPlan, runtime)),
            StageGroup.LINK_CREATION: PlannedLinkCreation(
                backend, key=key, build=functools.partial(LinkCreationPlan, runtime)),
            StageGroup.BOUNCE: functools.partial(fused_bounce, runtime)}


def fused_bounce(runtime: Runtime, scene: DeviceScene, tree: Tree, recoded: Recoded,
                 state: light.LightState) -> light.LightState:
    """``f(scene, tree, recoded, light) -> light``: gather -> push -> local -> pull, enqueued
    back to back (the direct light rides in the state since ``init_light``)."""
    state = light.gather(runtime, scene, recoded, state)
    state = light.push(runtime, scene, tree, state)
    state = light.local(runtime, scene, tree, state, state.direct)
    return light.pull(runtime, scene, tree, state)
