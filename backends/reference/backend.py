"""The NumPy reference backend: float64, vectorised, the living definition of ALGORITHM.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference import light, linkgen
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from framework.core.scene import Camera
from framework.core.stages import Backend, Capabilities, DeviceInfo, RenderOptions, ScanResult


@dataclass(frozen=True)
class ReferenceScene:
    """The reference keeps the host geometry as it is (float64)."""

    geometry: SceneGeometry


class ReferenceBackend(Backend):
    """NumPy on the host CPU; every stage is a call into ``linkgen`` or ``light``."""

    name = "reference"
    capabilities = Capabilities(float64=True, atomics=False)

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        return [DeviceInfo("cpu", "cpu", f"NumPy {np.__version__}, float64")]

    def __init__(self, device: str = "cpu"):
        super().__init__(device)

    # ----- link creation ----------------------------------------------------------------------
    def upload(self, geometry: SceneGeometry) -> ReferenceScene:
        return ReferenceScene(geometry)

    def initial_links(self, scene: ReferenceScene) -> linkgen.Links:
        return linkgen.Links(*scene.geometry.initial_links)

    def oracle(self, scene: ReferenceScene, queue: linkgen.Links) -> linkgen.Decisions:
        return linkgen.oracle(scene.geometry, queue)

    def scan(self, decisions: linkgen.Decisions) -> ScanResult:
        return linkgen.scan(decisions)

    def refine(self, scene, queue, decisions, scan, links):
        return linkgen.refine(scene.geometry, queue, decisions, scan, links)

    def mark_used_patches(self, scene: ReferenceScene, links: linkgen.Links) -> np.ndarray:
        return linkgen.mark_used_patches(scene.geometry, links)

    def compute_topology(self, scene: ReferenceScene, marks: np.ndarray) -> linkgen.Tree:
        return linkgen.compute_topology(scene.geometry, marks)

    def push_down(self, scene, tree, links):
        return linkgen.push_down(scene.geometry, tree, links)

    def bin_search(self, scene, links):
        return linkgen.bin_search(scene.geometry, links)

    def recode_links(self, scene, tree, links, bins):
        return linkgen.recode_links(scene.geometry, tree, links, bins)

    def write_minimum(self, scene, tree, recoded):
        return linkgen.write_minimum(tree.key.shape[0] * scene.geometry.config.front_bins, recoded)

    def mark_longer_links(self, recoded, minimum):
        return linkgen.mark_longer_links(recoded, minimum)

    def compact_links(self, recoded: linkgen.Recoded, keep: np.ndarray) -> linkgen.Recoded:
        return recoded.take(keep)

    def num_links(self, links) -> int:
        return int(links.sender.shape[0])

    def num_patches(self, tree: linkgen.Tree) -> int:
        return int(tree.key.shape[0])

    def links_to_host(self, links: linkgen.Links) -> LinkSet:
        return LinkSet(links.sender.copy(), links.receiver.copy())

    def tree_to_host(self, tree: linkgen.Tree) -> CompactTree:
        return CompactTree(tree.key.copy(), tree.level.copy(), tree.parent.copy(),
                           tree.first_child.copy())

    def recoded_to_host(self, recoded: linkgen.Recoded) -> RecodedLinks:
        return RecodedLinks(recoded.src.copy(), recoded.dst.copy(), recoded.kind.copy(),
                            recoded.weight.copy(), recoded.dist.copy())

    # ----- light ------------------------------------------------------------------------------
    def direct_light(self, scene, tree):
        return light.direct_light(scene.geometry, tree)

    def init_light(self, scene, tree, direct):
        return light.init_light(scene.geometry, tree, direct)

    def gather(self, scene, recoded, state):
        return light.gather(scene.geometry, recoded, state)

    def push(self, scene, tree, state):
        return light.push(scene.geometry, tree, state)

    def local(self, scene, tree, state, direct):
        return light.local(scene.geometry, tree, state, direct)

    def pull(self, scene, tree, state):
        return light.pull(scene.geometry, tree, state)

    def light_to_host(self, state, direct) -> LightField:
        return light.to_host(state, direct)

    def render(self, scene, tree, state, camera: Camera, options: RenderOptions) -> np.ndarray:
        return light.render(scene.geometry, tree, state, camera, options)
