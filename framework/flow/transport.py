"""The light half's flow, owned by the framework (ALGORITHM.md sections 5-6), each stage timed.

``transport`` runs direct light -> init light -> K bounces of gather -> push -> local -> pull. In
``fast`` mode a backend's fused ``StageGroup.BOUNCE`` path replaces the four stages of a bounce,
timed as one ``bounce`` row. Besides the per-stage rows, the cumulative time after each bounce is
kept: Table 1's IT1, IT2, IT3 are the times for 1, 2 and 3 bounces.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from framework.core.config import LinkConfig
from framework.core.errors import StorageUnsupportedError
from framework.core.stages import Backend, Stage, StageGroup
from framework.core.timing import StageTimer
from framework.flow.pipeline import Mode, select_fused


@dataclass
class LightTransport:
    """Backend-native outputs of the light half, plus host timings.

    Attributes:
        direct: the backend's E_direct, (NP, 3).
        light: the backend's light state after the last bounce.
        bounces: K.
        marks: the timer clock's marks at the start of bounce 1 and at the end of every
            bounce (empty when the timer is disabled), resolved only when ``cumulative_ms`` is
            read: on a device clock that waits for the last bounce, which a frame must not do
            before it has issued its render.
        clock: the clock the marks are on.
    """

    direct: Any
    light: Any
    bounces: int
    marks: tuple[Any, ...] = ()
    clock: Any = None

    @functools.cached_property
    def cumulative_ms(self) -> tuple[float, ...]:
        """(K,) host floats, ms from the start of bounce 1 to the end of bounce k + 1 (so
        ``cumulative_ms[2]`` is IT3); empty when the timer was disabled. May synchronise."""
        start, *ends = self.marks or (None,)
        return tuple(self.clock.elapsed_ms(start, end) for end in ends)

    def iteration_ms(self) -> dict[str, float]:
        """Table 1's columns: ``{"IT1": ms, "IT2": ms, ...}`` for the bounces that ran."""
        return {f"IT{k + 1}": ms for k, ms in enumerate(self.cumulative_ms)}


def check_storage(backend: Backend, config: LinkConfig) -> None:
    """Refuses a light storage the backend does not declare (``Capabilities.storages``).

    Raises:
        StorageUnsupportedError: naming the backend, the storage and the ones it keeps.
    """
    kept = backend.capabilities.storages
    if config.storage not in kept:
        raise StorageUnsupportedError(
            f"backend {backend.name!r} keeps no {config.storage!r} light storage (it keeps "
            f"{sorted(kept)}); run {config.label()} on a backend that declares it")


def bounce(backend: Backend, scene: Any, tree: Any, recoded: Any, light: Any, direct: Any,
           timer: StageTimer) -> Any:
    """One bounce as four timed stages: gather -> push -> local -> pull."""
    with timer.measure(Stage.GATHER):
        light = backend.gather(scene, recoded, light)
    with timer.measure(Stage.PUSH):
        light = backend.push(scene, tree, light)
    with timer.measure(Stage.LOCAL):
        light = backend.local(scene, tree, light, direct)
    with timer.measure(Stage.PULL):
        return backend.pull(scene, tree, light)


def transport(backend: Backend, scene: Any, tree: Any, recoded: Any, bounces: int,
              timer: StageTimer, mode: Mode = "staged") -> LightTransport:
    """Direct light, initial light and ``bounces`` bounces on ``backend``'s own arrays.

    Args:
        scene, tree, recoded: the backend's outputs of upload and link creation.
        bounces: K >= 0.
    Raises:
        ValueError: ``bounces`` is negative (observed value in the message).
        StorageUnsupportedError: the configuration's light storage is not the backend's.
    """
    if isinstance(bounces, bool) or not isinstance(bounces, int) or bounces < 0:
        raise ValueError(f"bounces: got {bounces!r}, expected an integer >= 0")
    check_storage(backend, scene.geometry.config)
    with timer.measure(Stage.DIRECT_LIGHT):
        direct = backend.direct_light(scene, tree)
    with timer.measure(Stage.INIT_LIGHT):
        light = backend.init_light(scene, tree, direct)
    fused = select_fused(backend, mode, StageGroup.BOUNCE)
    clock = timer.clock
    start = timer.last_end() if timer.enabled else None   # the initial light's: nothing since
    ends = []
    for _ in range(bounces):
        if fused is not None:
            with timer.measure(StageGroup.BOUNCE):
                light = fused(scene, tree, recoded, light)
            end = timer.last_end() if timer.enabled else None
        else:
            light = bounce(backend, scene, tree, recoded, light, direct, timer)
            end = clock.mark() if timer.enabled else None
        if timer.enabled:
            ends.append(end)
    marks = (start, *ends) if timer.enabled else ()
    return LightTransport(direct=direct, light=light, bounces=bounces, marks=marks, clock=clock)
