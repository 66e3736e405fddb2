"""The PyTorch backend: float32 tensors on the CPU or a CUDA device, every stage vectorised."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from backends.torch import device as devices
from backends.torch import fused as fast_path
from backends.torch import light, linkgen, recode
from backends.torch.scene import TorchScene, upload
from framework.core.delegate import delegate_stages
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from framework.core.stages import (
    Backend,
    Capabilities,
    DeviceInfo,
    StageGroup,
)
from framework.core.timing import Clock, HostClock


def _host(tensor: torch.Tensor, dtype: type) -> np.ndarray:
    return tensor.detach().cpu().numpy().astype(dtype, copy=True)


@delegate_stages(linkgen, "initial_links", "oracle", "scan", "refine", "mark_used_patches",
                 "compute_topology", "push_down")
@delegate_stages(recode, "bin_search", "recode_links", "write_minimum", "mark_longer_links",
                 "compact_links")
@delegate_stages(light, "direct_light", "init_light", "gather", "push", "local", "pull", "render",
                 "render_display")
class TorchBackend(Backend):
    """PyTorch on ``cpu`` or ``cuda:N``; each stage calls ``linkgen``, ``recode`` or ``light``.

    Raises:
        BackendUnavailableError: (on construction) the device is not present.
    """

    name = "torch"
    capabilities = Capabilities(float64=False, atomics=True)
    # On CUDA devices the instance declares the compiled fast path (``fused``); not on the CPU.
    cuda_capabilities = Capabilities(float64=False, atomics=True,
                                     fused=frozenset({StageGroup.LINK_CREATION}))
    light_bin_bytes = 12  # (N, 3) float32

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        return devices.present_devices()

    def __init__(self, device: str = "cpu"):
        super().__init__(device)
        self.torch_device = devices.resolve(device)
        self.is_cuda = self.torch_device.type == "cuda"
        if self.is_cuda:
            self.capabilities = self.cuda_capabilities

    # ----- synchronisation, timing, memory ----------------------------------------------------
    def synchronize(self) -> None:
        if self.is_cuda:
            torch.cuda.synchronize(self.torch_device)

    def clock(self) -> Clock:
        if self.is_cuda:
            return devices.CudaEventClock(self.torch_device)
        return HostClock(self.synchronize)

    def peak_memory_bytes(self) -> int | None:
        if self.is_cuda:
            return int(torch.cuda.max_memory_allocated(self.torch_device))
        return None

    def reset_peak_memory(self) -> None:
        if self.is_cuda:
            torch.cuda.reset_peak_memory_stats(self.torch_device)

    def prepare(self, scene: TorchScene) -> None:
        """On CUDA, compiles the fast path's kernels for ``scene`` (one fused link creation)."""
        if StageGroup.LINK_CREATION in self.capabilities.fused:
            fast_path.link_creation(fast_path.compiled_kernels(), scene)
            self.synchronize()

    def fused(self, group: StageGroup) -> Callable[..., Any] | None:
        if group in self.capabilities.fused:
            return functools.partial(fast_path.link_creation, fast_path.compiled_kernels())
        return None

    def copy_probe(self, nbytes: int) -> Callable[[], None]:
        source = torch.empty(nbytes, dtype=torch.uint8, device=self.torch_device)
        target = torch.empty_like(source)
        return lambda: target.copy_(source)

    # ----- link creation ----------------------------------------------------------------------
    def upload(self, geometry: SceneGeometry) -> TorchScene:
        return upload(geometry, self.torch_device)

    def num_links(self, links) -> int:
        return len(links) if isinstance(links, linkgen.Links) else int(links.src.shape[0])

    def num_patches(self, tree: linkgen.Tree) -> int:
        return tree.num_patches

    def links_to_host(self, links: linkgen.Links) -> LinkSet:
        return LinkSet(_host(links.sender, np.int64), _host(links.receiver, np.int64))

    def tree_to_host(self, tree: linkgen.Tree) -> CompactTree:
        return CompactTree(*(_host(getattr(tree, name), np.int64)
                             for name in ("key", "level", "parent", "first_child")))

    def recoded_to_host(self, recoded: recode.Recoded) -> RecodedLinks:
        return RecodedLinks(_host(recoded.src, np.int64), _host(recoded.dst, np.int64),
                            _host(recoded.kind, np.int8), _host(recoded.weight, np.float64),
                            _host(recoded.dist, np.float64))

    # ----- light ------------------------------------------------------------------------------
    def light_to_host(self, state, direct) -> LightField:
        return light.to_host(state, direct)
