"""Fast paths: link refinement and whole link creation replayed from capacity plans, and the
bounce as one call.

Link refinement and link creation are ``framework.flow.capacity``'s planned paths: the first
call for a ``plan_key`` runs the framework's staged flow on this backend's own stages (exact,
with a host read per round), which gives the result and the size of every round;
``plan_capacities`` grows those sizes, and the framework's schedule of the path
(``framework.flow.schedule``) is lowered step by step by ``fast_plan.OpenCLLowering``, which
records every launch sized to them for the one in-order queue, counts kept on the device, and
reads one small status at the end. If a capacity overflowed (or the queue was not empty after
the planned rounds), a regrown plan is recorded, or the staged run is repeated and the plan
rebuilt from what it saw.

The bounce (``FusedBounce``) has no host read to remove. After a planned link creation its
launch sizes are rooms, not counts: the recoded links' capacity, the light state's patch room
and each level's room (``light_states.StatePool``), while the kernels read the counts on the
device (``Recoded.count_at``, ``Tree.num_at``, ``light.Levels.counters``). It is recorded
(``device_recording``) for a set of buffers and launch sizes met a second time and replayed
after (``framework.flow.capture.SecondUse``), gathering into the Lin buffer of the state's
pair that is not Lin_prev, so that it allocates nothing; a moving scene's frames meet the same
key while their sizes fit the rooms, and replay one recording.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from backends.opencl import light
from backends.opencl.device_recording import Recording
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.fast_plan import OpenCLLowering
from backends.opencl.scene import DeviceScene, Recoded, Tree
from framework.toolkit import (Backend, PlannedLinkCreation, PlannedRefinement, SecondUse,
                               StageGroup, link_creation_build, refinement_build, run_bounce)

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
    lower = functools.partial(OpenCLLowering, runtime)
    return {StageGroup.LINK_REFINEMENT: PlannedRefinement(
                backend, key=key, build=refinement_build(lower)),
            StageGroup.LINK_CREATION: PlannedLinkCreation(
                backend, key=key, build=link_creation_build(lower)),
            StageGroup.BOUNCE: FusedBounce(runtime)}


def bounce_into(runtime: Runtime, scene: DeviceScene, tree: Tree, recoded: Recoded,
                state: light.LightState, incident: DeviceArray) -> light.LightState:
    """The framework's bounce steps (``run_bounce``) with the gather into ``incident`` (IV's
    dmin in the state's own), enqueued back to back (the direct light rides in the state since
    ``init_light``)."""
    return run_bounce(OpenCLBounce(runtime, scene, tree, recoded, incident), state)


@dataclass(frozen=True)
class OpenCLBounce:
    """The bounce steps (``BOUNCE_STEPS``) on one scene, tree and recoded links, gathering into
    ``incident``."""

    runtime: Runtime
    scene: DeviceScene
    tree: Tree
    recoded: Recoded
    incident: DeviceArray

    def gather(self, state: light.LightState) -> light.LightState:
        return light.gather_into(self.runtime, self.scene, self.recoded, state, self.incident,
                                 state.dmin)

    def push(self, state: light.LightState) -> light.LightState:
        return light.push(self.runtime, self.scene, self.tree, state)

    def local(self, state: light.LightState) -> light.LightState:
        return light.local(self.runtime, self.scene, self.tree, state, state.direct)

    def pull(self, state: light.LightState) -> light.LightState:
        return light.pull(self.runtime, self.scene, self.tree, state)


class FusedBounce:
    """``f(scene, tree, recoded, light) -> light``: ``bounce_into`` the state's other Lin
    buffer (``LightState.other_incident``), recorded under ``bounce_key`` on the key's second
    use (``DIRECT_USES``) and replayed after; a replay returns the state the recording
    returned, its buffers overwritten. ``uses`` counts direct runs, recordings and replays."""

    #: Uses of a key run directly before it is recorded: 1, a recording on the second use, as
    #: a CUDA graph is captured. A recording makes a kernel object per launch, and PyOpenCL
    #: sets up each new object's argument handling from its on-disk cache (about 0.5 ms an
    #: object, with its scalars declared, on a 2-core CPU host), so one costs several live
    #: bounces; but an AR frame's three bounces are three keys (each reads another Lin_prev),
    #: and at 2 the dynamic box, whose first warm-up frame plans its link creation,
    #: met its keys in warm-up frames 2 and 3 and recorded them in the first timed frame
    #: (25.7 ms against a median of 3.7 ms on an H200).
    DIRECT_USES = 1

    def __init__(self, runtime: Runtime, kept: int = 8):
        self.runtime = runtime
        self.uses: SecondUse[tuple[Recording, light.LightState]] = SecondUse(
            kept, direct_uses=self.DIRECT_USES)

    def __call__(self, scene: DeviceScene, tree: Tree, recoded: Recoded,
                 state: light.LightState) -> light.LightState:
        incident = state.other_incident()
        run = functools.partial(bounce_into, self.runtime, scene, tree, recoded, state, incident)
        return self.uses.run(bounce_key(scene, tree, recoded, state, incident), run,
                             functools.partial(self._record, run),
                             functools.partial(_replay, state=state))

    def _record(self, run: Callable[[], light.LightState]
                ) -> tuple[Recording, light.LightState]:
        with self.runtime.recording() as recorded:
            result = run()
        return recorded, result


def _replay(made: tuple[Recording, light.LightState],
            state: light.LightState) -> light.LightState:
    """The recording's result state, with the host counts of ``state`` (the same buffers and
    launch sizes, perhaps another frame's NP and level counts)."""
    recorded, result = made
    recorded.replay()
    return replace(result, levels=state.levels, num_patches=state.num_patches,
                   counted=state.counted)


def bounce_key(scene: DeviceScene, tree: Tree, recoded: Recoded, state: light.LightState,
               incident: DeviceArray) -> tuple:
    """Everything a bounce reads or writes: the handle and length of every buffer (scene,
    tree, recoded links, light state, the Lin written, the counts on the device), the launch
    sizes, the host counts a launch passes where the device holds none, and the method."""
    arrays = (scene.materials, scene.tree_offset, scene.cosine_weight, tree.key,
              tree.first_child, tree.num_at, recoded.src, recoded.dst, recoded.kind,
              recoded.weight, recoded.dist, recoded.count_at, state.incident, state.exitant,
              state.incident_prev, state.dmin, state.direct, state.levels.parents,
              state.levels.counters, incident)
    handles = tuple(None if a is None else (a.buffer.int_ptr, a.length) for a in arrays)
    counts = (recoded.count if recoded.count_at is None else None,
              tree.num_patches if tree.num_at is None else None)
    return (handles, light.gather_launch(recoded), light.patch_launch(tree, state),
            state.levels.rooms, counts, scene.num_faces, state.front_bins, scene.method_iv)
