"""The NumPy reference backend: float64, vectorised, the living definition of ALGORITHM.md.

It is also the template of a backend (``docs/writing-a-backend.md``): one module per stage group
whose functions have the stage signatures of ``framework.core.stages.Backend``, and this class,
which only declares what the backend is and forwards each stage to its module.
"""

from __future__ import annotations

from backends.reference import (device, light, light_storage, recode, reduce, refine, render,
                                scene, tree)
from framework.toolkit import Backend, Capabilities, DeviceInfo, delegate_stages


@delegate_stages(scene, "upload", "initial_links", "root_links")
@delegate_stages(refine, "oracle", "scan", "refine", "num_links", "links_to_host")
@delegate_stages(tree, "mark_used_patches", "compute_topology", "push_down", "num_patches",
                 "tree_to_host")
@delegate_stages(recode, "bin_search", "recode_links", "recoded_to_host")
@delegate_stages(reduce, "write_minimum", "mark_longer_links", "compact_links")
@delegate_stages(light, "direct_light")
@delegate_stages(light_storage, "init_light")
@delegate_stages(light_storage.stages, "gather", "push", "local", "pull", "light_to_host")
@delegate_stages(render, "render")
class ReferenceBackend(Backend):
    """NumPy on the host CPU, float64; synchronous, so the default host clock times it."""

    name = "reference"
    capabilities = Capabilities(float64=True, atomics=False,
                                storages=frozenset({"dense", "sparse"}))

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        return device.devices()

    def __init__(self, device: str = "cpu"):
        super().__init__(device)
