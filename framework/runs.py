"""One-call helpers: run link creation (and light) for one configuration, return host results."""

from __future__ import annotations

from framework.conformance import HostLinkCreation
from framework.config import LinkConfig
from framework.geometry import SceneGeometry
from framework.pipeline import LinkCreation, create_links
from framework.registry import create_backend
from framework.scene import Scene
from framework.stages import Backend
from framework.timing import StageTimer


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
