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
from framework.geometry import SceneGeometry
from framework.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from framework.scene import Camera
from framework.stages import (
    Backend,
    Capabilities,
    DeviceInfo,
    RenderOptions,
    ScanResult,
    StageGroup,
)
from framework.timing import Clock, HostClock


def _host(tensor: torch.Tensor, dtype: type) -> np.ndarray:
    return tensor.detach().cpu().numpy().astype(dtype, copy=True)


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

    def initial_links(self, scene: TorchScene) -> linkgen.Links:
        return linkgen.initial_links(scene)

    def oracle(self, scene: TorchScene, queue: linkgen.Links) -> linkgen.Decisions:
        return linkgen.oracle(scene, queue)

    def scan(self, decisions: linkgen.Decisions) -> ScanResult:
        return linkgen.scan(decisions)

    def refine(self, scene, queue, decisions, scan, links):
        return linkgen.refine(scene, queue, decisions, scan, links)

    def mark_used_patches(self, scene: TorchScene, links: linkgen.Links) -> torch.Tensor:
        return linkgen.mark_used_patches(scene, links)

    def compute_topology(self, scene: TorchScene, marks: torch.Tensor) -> linkgen.Tree:
        return linkgen.compute_topology(scene, marks)

    def push_down(self, scene, tree, links):
        return linkgen.push_down(scene, tree, links)

    def bin_search(self, scene, links):
        return recode.bin_search(scene, links)

    def recode_links(self, scene, tree, links, bins):
        return recode.recode_links(scene, tree, links, bins)

    def write_minimum(self, scene, tree, recoded):
        return recode.write_minimum(scene, tree, recoded)

    def mark_longer_links(self, recoded, minimum):
        return recode.mark_longer_links(recoded, minimum)

    def compact_links(self, recoded, keep):
        return recode.compact_links(recoded, keep)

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
    def direct_light(self, scene, tree):
        return light.direct_light(scene, tree)

    def init_light(self, scene, tree, direct):
        return light.init_light(scene, tree, direct)

    def gather(self, scene, recoded, state):
        return light.gather(scene, recoded, state)

    def push(self, scene, tree, state):
        return light.push(scene, tree, state)

    def local(self, scene, tree, state, direct):
        return light.local(scene, tree, state, direct)

    def pull(self, scene, tree, state):
        return light.pull(scene, tree, state)

    def light_to_host(self, state, direct) -> LightField:
        return light.to_host(state, direct)

    def render(self, scene, tree, state, camera: Camera, options: RenderOptions) -> np.ndarray:
        return light.render(scene, tree, state, camera, options)
