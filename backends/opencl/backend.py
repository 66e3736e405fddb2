"""The OpenCL backend: float32 kernels, one work-item per link, per node or per bin.

Stages enqueue kernels on one in-order profiling queue and return device arrays; only scan
totals (the next queue's length, NP, kept links) are read to the host, once per stage that needs
them. The fast paths (``fast``) keep those counts on the device, launch at planned capacities
and read one status at the end. Programs are built once per context and build options
(``build`` does it ahead of a run and reports the seconds apart from run time).

Every stage function takes the backend's ``Runtime`` (``device.Runtime``) first; the others are
the stage's own arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from backends.opencl import (device, fast, light, light_states, light_storage, recode, reduce,
                             refine, scene, scene_pose, tree)
from backends.opencl.device import find_device
from backends.opencl.device_runtime import Runtime
from backends.opencl.scene import DeviceScene
from framework.toolkit import (Backend, Capabilities, PerRest, SceneGeometry, StageGroup,
                               delegate_stages)


def _runtime(backend: OpenCLBackend) -> tuple:
    """The leading argument of every OpenCL stage function: the backend's runtime."""
    return (backend.runtime,)


@delegate_stages(device, "prepare", "copy_probe", "cache_flusher", "synchronize", "clock",
                 "peak_memory_bytes", "reset_peak_memory", "memory_in_use_bytes",
                 "kernel_times", context=_runtime)
@delegate_stages(scene, "initial_links", "root_links", context=_runtime)
@delegate_stages(scene_pose, "upload_posed", context=lambda b: (b.runtime, b._layouts, b._rests))
@delegate_stages(refine, "oracle", "scan", "refine", "num_links", "links_to_host",
                 context=_runtime)
@delegate_stages(tree, "mark_used_patches", "compute_topology", "push_down", "num_patches",
                 "tree_to_host", context=_runtime)
@delegate_stages(recode, "bin_search", "recode_links", "recoded_to_host", context=_runtime)
@delegate_stages(reduce, "write_minimum", "mark_longer_links", "compact_links", context=_runtime)
@delegate_stages(light_storage, "gather", "push", "local", "pull", "light_to_host",
                 context=_runtime)
@delegate_stages(light_storage, "direct_light", "init_light",
                 context=lambda b: (b.runtime, b._light_states))
@delegate_stages(light_storage, "render", "render_display", "issue_display", context=_runtime)
class OpenCLBackend(Backend):
    """PyOpenCL on any OpenCL 1.2 device (PoCL on CPUs, NVIDIA's platform on GPUs).

    Args:
        device: ``opencl:<platform>[:<index>]`` (see ``backends.opencl.device``).
        use_int64_atomics: one-pass IV write minimum with 64-bit atom_min; None decides from
            the device's extensions, False forces the two-pass form.
        use_float_atomic_add: native float atomic add in the AR gather; None decides from the
            device's extensions, False forces the compare-and-swap loop.
        form_factor_double: evaluate ill-conditioned recode form factors (slivers clipped near
            the receiver's plane) again in double (cl_khr_fp64); None: where the device offers
            it; False keeps them float32, which then misses the conformance weight tolerance
            on a few such links.
        bin_search_double: bin search and link distances in double from float64 face records
            (cl_khr_fp64), as the reference computes them; None: where the device offers it;
            False keeps float32 with a tolerance at sector boundaries, which may put a
            near-tie link in the neighbouring bin.

    Raises:
        BackendUnavailableError: no such device (the message lists those present).
        ValueError: a feature was forced on that the device lacks.
    """

    name = "opencl"
    capabilities = Capabilities(float64=False, atomics=True, fused=fast.FUSED_GROUPS,
                                device_posing=True, storages=frozenset({"dense", "sparse"}))
    light_bin_bytes = light.BIN_BYTES  # float4

    def __init__(self, device: str = "opencl", use_int64_atomics: bool | None = None,
                 use_float_atomic_add: bool | None = None,
                 form_factor_double: bool | None = None, bin_search_double: bool | None = None):
        named = find_device(device)
        super().__init__(named.name)
        self.runtime = Runtime(named, use_int64_atomics, use_float_atomic_add, form_factor_double,
                               bin_search_double)
        self.capabilities = scene_pose.narrowed(type(self).capabilities, self.runtime)  # fp64
        self.release_caches()

    # Backend's device hooks, from the device module: what is present, what is not, and whether
    # a present device can work (one tiny kernel; framework.core.probe calls it once per device).
    devices = staticmethod(device.devices)
    absent_devices = staticmethod(device.absent_devices)
    probe = staticmethod(device.probe)

    def release_caches(self) -> None:
        """Drops the fast paths' capacity plans (``fast.fused_paths``; the bounce takes either
        light storage, ``light_storage.with_sparse_bounce``), the uploaded layouts
        (``scene.Layouts``) and device posing's rest scene (``flow.recent.PerRest``)."""
        self._fused = light_storage.with_sparse_bounce(fast.fused_paths(self, self.runtime),
                                                       self.runtime)
        self._layouts = scene.Layouts()
        self._rests = PerRest()
        self._light_states = light_states.StatePool(grow_first=self.runtime.named.kind == "gpu")

    def upload(self, geometry: SceneGeometry) -> DeviceScene:
        return scene.upload(self.runtime, geometry, self._layouts)

    def fused(self, group: StageGroup) -> Callable[..., Any] | None:
        return self._fused.get(group)

    def build(self) -> dict[str, float]:
        """Builds every program now; the host seconds per program (``device.build``)."""
        return device.build(self.runtime)

