"""The PyTorch backend: float32 tensors on the CPU or a CUDA device, every stage vectorised.

A declaration only: each stage is a function of the module named for it (``refine``, ``tree``,
``recode``, ``reduce``, ``light_storage`` (the dense ``light`` or the sparse ``light_sparse``)
and ``light_direct``, ``render``), the device methods are ``device``'s with the instance's torch
device, and the fast paths are ``fast``'s (the bounce in either storage: ``light_storage``).
"""

from __future__ import annotations

from backends.torch import device as devices
from backends.torch import (device_graphs, fast, light, light_direct, light_storage, recode,
                            reduce, refine, render, scene_pose, scene_roots, scene_upload, tree)
from backends.torch.scene import TorchScene
from framework.toolkit import (Backend, Capabilities, DeviceInfo, PoseTable, SceneGeometry,
                               StageGroup, delegate_stages)


def _torch_device(backend: TorchBackend) -> tuple:
    return (backend.torch_device,)


def _itself(backend: TorchBackend) -> tuple:
    return (backend,)


@delegate_stages(devices, "synchronize", "clock", "peak_memory_bytes", "reset_peak_memory",
                 "memory_in_use_bytes", "copy_probe", "cache_flusher", "kernel_times",
                 context=_torch_device)
@delegate_stages(fast, "fused", context=_itself)
@delegate_stages(scene_roots, "initial_links", "root_links")
@delegate_stages(refine, "oracle", "scan", "refine", "num_links", "links_to_host")
@delegate_stages(tree, "mark_used_patches", "compute_topology", "push_down", "num_patches",
                 "tree_to_host")
@delegate_stages(recode, "bin_search", "recode_links", "recoded_to_host")
@delegate_stages(reduce, "write_minimum", "mark_longer_links", "compact_links")
@delegate_stages(light_direct, "direct_light", context=lambda self: (self.light_states,))
@delegate_stages(light_storage, "init_light", context=lambda self: (self.light_states,))
@delegate_stages(light_storage.stages, "gather", "push", "local", "pull", "light_to_host")
@delegate_stages(render, "render", "render_display", "issue_display",
                 context=lambda self: (self.render_graphs,))
class TorchBackend(Backend):
    """PyTorch on ``cpu`` or ``cuda:N``.

    Raises:
        BackendUnavailableError: (on construction) the device is not present.
    """

    name = "torch"
    # The fast paths (``fast``: planned refinement and link creation, the bounce) on every
    # device: the CPU runs what CUDA captures in graphs.
    capabilities = Capabilities(float64=False, atomics=True, fused=fast.FUSED,
                                storages=frozenset({"dense", "sparse"}), device_posing=True)
    light_bin_bytes = 12  # (N, 3) float32

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        return devices.devices()

    @classmethod
    def absent_devices(cls) -> list[str]:
        return devices.absent_devices()

    @classmethod
    def probe(cls, device: str) -> None:
        devices.probe(device)

    def __init__(self, device: str = "cpu"):
        super().__init__(device)
        self.torch_device = devices.resolve(device)
        devices.use_cpu_threads(self.torch_device)
        self.is_cuda = self.torch_device.type == "cuda"
        self.release_caches()

    def release_caches(self) -> None:
        """Drops the fast paths' plans, graphs and spare light buffers (the bounce in either
        storage: ``light_storage.StorageBounce``), the pooled light
        states (``light.StatePool``), the layouts and spare posed buffers of uploads
        (``scene_upload.Uploads``), the rest scene and graphs of device posing
        (``scene_pose.Posing``) and the render's graphs."""
        paths = fast.fused_paths(self)
        paths[StageGroup.BOUNCE] = light_storage.StorageBounce(paths[StageGroup.BOUNCE])
        self.fused_paths = paths
        self.light_states = light.StatePool(padded=self.is_cuda)
        self.uploads = scene_upload.Uploads()
        self.posing = scene_pose.Posing()
        self.render_graphs = device_graphs.Graphs()

    def upload(self, geometry: SceneGeometry) -> TorchScene:
        return self.uploads.upload(geometry, self.torch_device)

    def upload_posed(self, rest: SceneGeometry, poses: PoseTable) -> TorchScene:
        return self.posing.upload_posed(self.uploads, self.torch_device, rest, poses)
