"""The Warp backend: every stage as Warp kernels (float32) on ``cpu`` or ``cuda:N``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import warp as wp

from backends.warp import light, linkgen
from backends.warp.arrays import WarpLinks, WarpRecoded, WarpScene, WarpTree, upload_scene
from backends.warp.device import CudaEventClock, MempoolPeak, init_warp
from backends.warp.fused import FusedLinkCreation, FusedRefinement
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

KERNEL_MODULES = ("backends.warp.kernels_refine", "backends.warp.kernels_tree",
                  "backends.warp.kernels_recode", "backends.warp.kernels_light",
                  "backends.warp.kernels_render")


@delegate_stages(linkgen, "initial_links", "oracle", "scan", "refine", "mark_used_patches",
                 "compute_topology", "push_down", "bin_search", "recode_links", "write_minimum",
                 "mark_longer_links", "compact_links")
@delegate_stages(light, "gather", "push", "local", "pull", "render", "render_display")
class WarpBackend(Backend):
    """NVIDIA Warp kernels, one thread per link or per tree node, float32.

    ``fused(LINK_REFINEMENT)`` and ``fused(LINK_CREATION)`` run with preallocated capacities
    and device-side counts; on CUDA the rounds are captured once per scene layout and
    configuration in a CUDA graph and replayed. ``fused(BOUNCE)`` replays a graph of one
    bounce per light state. ``warmup()`` loads (JIT-compiles) the kernel
    modules so that the harness can time it apart.
    """

    name = "warp"
    capabilities = Capabilities(float64=False, atomics=True,
                                fused=frozenset({StageGroup.LINK_REFINEMENT,
                                                 StageGroup.LINK_CREATION, StageGroup.BOUNCE}))
    light_bin_bytes = 12  # wp.vec3

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        init_warp()
        found = [DeviceInfo("cpu", "cpu", f"Warp {wp.__version__} on the host CPU, float32")]
        for device in wp.get_cuda_devices():
            found.append(DeviceInfo(device.alias, "gpu",
                                    f"Warp {wp.__version__} on {device.name} "
                                    f"(sm_{device.arch}), float32"))
        return found

    def __init__(self, device: str = "cpu"):
        init_warp()
        super().__init__(device)
        self._device = wp.get_device(device)
        self._peak = MempoolPeak(device)
        self.release_caches()

    # ----- devices, synchronisation, timing, memory -------------------------------------------
    def synchronize(self) -> None:
        wp.synchronize_device(self._device)

    def clock(self) -> Clock:
        if self._device.is_cuda:
            return CudaEventClock(self.device)
        return HostClock(self.synchronize)

    def peak_memory_bytes(self) -> int | None:
        return self._peak.peak()

    def reset_peak_memory(self) -> None:
        self._peak.reset()

    def release_caches(self) -> None:
        """Drops the fused paths' plans and graphs and the pooled light states."""
        self._refinement = FusedRefinement()
        self._creation = FusedLinkCreation()
        self._bounce = light.FusedBounce()
        self._light_states = light.StatePool()

    def warmup(self) -> float:
        """Loads (compiling if not cached) every kernel module of this backend on the device.

        Returns:
            Seconds taken, host clock (the JIT / module load time, apart from stage times).
        """
        start = time.perf_counter()
        for module in KERNEL_MODULES:
            wp.load_module(module, device=self._device)
        self.synchronize()
        return time.perf_counter() - start

    def prepare(self, scene: WarpScene) -> None:
        """Loads every kernel module on the device (``warmup``); the harness times it as
        ``build``."""
        self.warmup()

    def copy_probe(self, nbytes: int) -> Callable[[], None]:
        """A device-to-device copy of ``nbytes`` bytes between two buffers allocated here."""
        source = wp.zeros(nbytes, dtype=wp.uint8, device=self._device)
        target = wp.empty(nbytes, dtype=wp.uint8, device=self._device)
        return lambda: wp.copy(target, source)

    def fused(self, group: StageGroup) -> Callable[..., Any] | None:
        if group == StageGroup.LINK_REFINEMENT:
            return self._refinement
        if group == StageGroup.LINK_CREATION:
            return self._creation
        if group == StageGroup.BOUNCE:
            return self._bounce
        return None

    # ----- link creation ----------------------------------------------------------------------
    def upload(self, geometry: SceneGeometry) -> WarpScene:
        return upload_scene(geometry, self.device)

    def num_links(self, links: WarpLinks | WarpRecoded) -> int:
        return links.length()

    def num_patches(self, tree: WarpTree) -> int:
        return tree.length()

    def links_to_host(self, links: WarpLinks) -> LinkSet:
        n = links.length()
        return LinkSet(links.sender.numpy()[:n].astype(np.int64),
                       links.receiver.numpy()[:n].astype(np.int64))

    def tree_to_host(self, tree: WarpTree) -> CompactTree:
        n = tree.length()
        return CompactTree(*(getattr(tree, name).numpy()[:n].astype(np.int64)
                             for name in ("key", "level", "parent", "first_child")))

    def recoded_to_host(self, recoded: WarpRecoded) -> RecodedLinks:
        n = recoded.length()
        return RecodedLinks(recoded.src.numpy()[:n].astype(np.int64),
                            recoded.dst.numpy()[:n].astype(np.int64),
                            recoded.kind.numpy()[:n].astype(np.int8),
                            recoded.weight.numpy()[:n].astype(np.float64),
                            recoded.dist.numpy()[:n].astype(np.float64))

    # ----- light ------------------------------------------------------------------------------
    def direct_light(self, scene, tree):
        return light.direct_light(scene, tree, self._light_states)

    def init_light(self, scene, tree, direct):
        return light.init_light(scene, tree, direct, self._light_states)

    def light_to_host(self, state, direct) -> LightField:
        return light.to_host(state, direct)
