"""One-call helpers: run link creation (and light) for one configuration, return host results."""

from __future__ import annotations

from dataclasses import dataclass

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.outputs import LightField
from framework.core.registry import create_backend
from framework.core.scene import Scene
from framework.core.stages import Backend
from framework.core.timing import StageTimer
from framework.flow.pipeline import LinkCreation, create_links
from framework.flow.transport import LightTransport, transport
from framework.harness.gate.conformance import HostLinkCreation


def link_creation(backend: Backend, scene: Scene, config: LinkConfig,
                  mode: str = "staged") -> tuple[LinkCreation, HostLinkCreation]:
    """Link creation on ``backend``; returns the native result and its host copy."""
    geometry = SceneGeometry.build(scene, config)
    result = create_links(backend, geometry, StageTimer(backend.clock(), enabled=False), mode)
    host = HostLinkCreation(links=backend.links_to_host(result.links),
                            tree=backend.tree_to_host(result.tree),
                            recoded=backend.recoded_to_host(result.recoded))
    return result, host


def host_link_creation(name: str, device: str, scene: Scene, config: LinkConfig,
                       mode: str = "staged") -> tuple[LinkCreation, HostLinkCreation]:
    """``link_creation`` on a backend created by registry name and device."""
    return link_creation(create_backend(name, device), scene, config, mode)


@dataclass
class LightRun:
    """One configuration's link creation and light transport: native results and host copies."""

    creation: LinkCreation
    light: LightTransport
    host: HostLinkCreation
    field: LightField


def light_run(backend: Backend, scene: Scene, config: LinkConfig, bounces: int,
              mode: str = "staged") -> LightRun:
    """Link creation then ``bounces`` bounces on ``backend``; untimed (timer disabled)."""
    creation, host = link_creation(backend, scene, config, mode)
    timer = StageTimer(backend.clock(), enabled=False)
    light = transport(backend, creation.scene, creation.tree, creation.recoded, bounces, timer,
                      mode)
    return LightRun(creation=creation, light=light, host=host,
                    field=backend.light_to_host(light.light, light.direct))
