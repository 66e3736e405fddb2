"""The Warp backend: every stage as Warp kernels (float32) on ``cpu`` or ``cuda:N``.

This class declares the backend and forwards each stage to its module (``refine``, ``tree``,
``recode``, ``reduce``, ``light``, ``render``); fused paths: ``fast``, frames: ``device_graphs``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import warp as wp

from backends.warp import device as warp_device
from backends.warp import (device_graphs, fast, light, light_storage, recode, reduce, refine,
                           render, scene, scene_pose, scene_upload, tree)
from backends.warp.scene import WarpScene
from framework.toolkit import (Backend, Capabilities, Clock, FrameGraphs, HostClock, PerRest,
                               SceneGeometry, StageGroup,
                               delegate_stages)


@delegate_stages(scene, "initial_links", "root_links")
@delegate_stages(scene_pose, "upload_posed",
                 context=lambda self: (self.device, self._uploads, self._rests))
@delegate_stages(refine, "oracle", "scan", "refine", "num_links", "links_to_host")
@delegate_stages(tree, "mark_used_patches", "compute_topology", "push_down", "num_patches",
                 "tree_to_host")
@delegate_stages(recode, "bin_search", "recode_links", "recoded_to_host")
@delegate_stages(reduce, "write_minimum", "mark_longer_links", "compact_links")
@delegate_stages(light, "direct_light", context=lambda self: (self._light_states,))
@delegate_stages(light_storage, "init_light", context=lambda self: (self._light_states,))
@delegate_stages(light_storage.stages, "gather", "push", "local", "pull", "light_to_host")
@delegate_stages(render, "render", "render_display", "issue_display",
                 context=lambda self: (self._canvases,))
@delegate_stages(warp_device, "kernel_times", context=lambda self: (self._device,))
class WarpBackend(Backend):
    """NVIDIA Warp kernels, one thread per link or per tree node, float32.

    ``fused(LINK_REFINEMENT)`` and ``fused(LINK_CREATION)`` run with preallocated capacities
    and device-side counts; on CUDA the rounds are captured once per scene layout and
    configuration in a CUDA graph and replayed. ``fused(BOUNCE)`` replays a graph of one
    bounce per light state; ``frame_graphs()`` a moving scene's whole frame (CUDA).
    """

    name = "warp"
    capabilities = Capabilities(float64=False, atomics=True,
                                fused=frozenset({StageGroup.LINK_REFINEMENT,
                                                 StageGroup.LINK_CREATION, StageGroup.BOUNCE}),
                                device_posing=True, storages=frozenset({"dense", "sparse"}))
    light_bin_bytes = 12  # wp.vec3

    # Backend's device hooks, from the device module: what is present, what is not, and whether
    # a present device can work (one tiny kernel; framework.core.probe calls it once per device).
    devices = staticmethod(warp_device.devices)
    absent_devices = staticmethod(warp_device.absent_devices)
    probe = staticmethod(warp_device.probe)

    def __init__(self, device: str = "cpu"):
        warp_device.init_warp()
        super().__init__(device)
        self._device = wp.get_device(device)
        self._peak = warp_device.MempoolPeak(device)
        self.release_caches()

    # ----- devices, synchronisation, timing, memory -------------------------------------------
    def synchronize(self) -> None:
        wp.synchronize_device(self._device)

    def clock(self) -> Clock:
        if self._device.is_cuda:
            return warp_device.CudaEventClock(self.device)
        return HostClock(self.synchronize)

    def peak_memory_bytes(self) -> int | None:
        return self._peak.peak()

    def reset_peak_memory(self) -> None:
        self._peak.reset()

    def memory_in_use_bytes(self) -> int | None:
        return self._peak.in_use()

    def release_caches(self) -> None:
        """Drops the fused paths' plans and graphs, the pooled light states, image buffers,
        spare scene arrays and frame graphs, and their graphs."""
        self._fused = fast.fused_paths(self)
        self._light_states = light.StatePool()
        self._canvases = render.Canvases()
        self._uploads = scene_upload.UploadPool()
        self._rests = PerRest()
        self._frames = device_graphs.frame_graphs(self.device)

    def warmup(self) -> float:
        """Loads (compiling if not cached) every kernel module on the device; returns the
        seconds taken, host clock (the JIT / module load time, apart from stage times)."""
        return warp_device.warmup(self._device)

    def prepare(self, scene: WarpScene) -> None:
        """``warmup``, which the harness times as ``build``."""
        self.warmup()

    def copy_probe(self, nbytes: int) -> Callable[[], None]:
        """A device-to-device copy of ``nbytes`` bytes between two buffers allocated here."""
        return warp_device.copy_probe(self._device, nbytes)

    def cache_flusher(self, nbytes: int) -> Callable[[], None]:
        return warp_device.cache_flusher(self._device, nbytes)

    def fused(self, group: StageGroup) -> Callable[..., Any] | None:
        return self._fused.get(group)

    def frame_graphs(self) -> FrameGraphs | None:
        return self._frames

    def upload(self, geometry: SceneGeometry) -> WarpScene:
        return scene_upload.upload(geometry, self.device, self._uploads)

