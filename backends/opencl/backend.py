"""The OpenCL backend: float32 kernels, one work-item per link, per node or per bin.

Stages enqueue kernels on one in-order profiling queue and return device arrays; only scan
totals (the next queue's length, NP, kept links) are read to the host, once per stage that needs
them. Programs are built once per context and build options (``build`` does it ahead of a run
and reports the seconds apart from run time).
"""

from __future__ import annotations

import numpy as np

from backends.opencl import light, linkgen, recode
from backends.opencl.devices import find_device, named_devices
from backends.opencl.runtime import MarkerClock, Runtime
from framework.core.delegate import delegate_stages
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from framework.core.stages import (
    Backend,
    Capabilities,
    DeviceInfo,
)


def _runtime(backend: "OpenCLBackend") -> tuple:
    """The leading argument of every OpenCL stage function: the backend's runtime."""
    return (backend.runtime,)


@delegate_stages(linkgen, "oracle", "scan", "refine", "mark_used_patches", "compute_topology",
                 context=_runtime)
@delegate_stages(recode, "bin_search", "recode_links", "mark_longer_links", "compact_links",
                 context=_runtime)
@delegate_stages(light, "direct_light", "init_light", "gather", "push", "local", "pull", "render",
                 "render_display", context=_runtime)
class OpenCLBackend(Backend):
    """PyOpenCL on any OpenCL 1.2 device (PoCL on CPUs, NVIDIA's platform on GPUs).

    Args:
        device: ``opencl:<platform>[:<index>]`` (see ``backends.opencl.devices``).
        use_int64_atomics: one-pass IV write minimum with 64-bit atom_min; None decides from
            the device's extensions, False forces the two-pass form.
        use_float_atomic_add: native float atomic add in the AR gather; None decides from the
            device's extensions, False forces the compare-and-swap loop.
        form_factor_double: evaluate ill-conditioned recode form factors (slivers clipped near
            the receiver's plane) again in double (cl_khr_fp64); None: where the device offers
            it; False keeps them float32, which then misses the conformance weight tolerance
            on a few such links.

    Raises:
        BackendUnavailableError: no such device (the message lists those present).
        ValueError: a feature was forced on that the device lacks.
    """

    name = "opencl"
    capabilities = Capabilities(float64=False, atomics=True)
    light_bin_bytes = light.BIN_BYTES  # float4

    def __init__(self, device: str = "opencl", use_int64_atomics: bool | None = None,
                 use_float_atomic_add: bool | None = None,
                 form_factor_double: bool | None = None):
        named = find_device(device)
        super().__init__(named.name)
        self.runtime = Runtime(named, use_int64_atomics, use_float_atomic_add, form_factor_double)

    @classmethod
    def devices(cls) -> list[DeviceInfo]:
        return [entry.info() for entry in named_devices()]

    # ----- build, synchronisation, timing, memory ---------------------------------------------
    def build(self) -> dict[str, float]:
        """Builds every program now (nothing is built again for this device and options in
        this process). Returns the host seconds each program took to build, 0 for programs
        that were already built; the harness reports them apart from run time. Some drivers
        (PoCL) still finish a kernel for its work-group size at its first launch, so a
        warm-up run is needed as well before timing."""
        return self.runtime.programs.build()

    def prepare(self, scene) -> None:
        """Builds every program ahead of the timed run (see ``build``)."""
        self.build()

    def copy_probe(self, nbytes: int):
        """A device-to-device copy of ``nbytes`` between two buffers allocated here."""
        source = self.runtime.full(nbytes, np.uint8, 0)
        target = self.runtime.empty(nbytes, np.uint8)
        return lambda: self.runtime.copy(target, source, nbytes)

    def synchronize(self) -> None:
        self.runtime.finish()

    def clock(self) -> MarkerClock:
        return MarkerClock(self.runtime.queue)

    def peak_memory_bytes(self) -> int | None:
        """Peak bytes in use in the backend's memory pool since the last reset."""
        return self.runtime.peak_bytes

    def reset_peak_memory(self) -> None:
        self.runtime.peak_bytes = self.runtime.pool.active_bytes

    # ----- link creation ----------------------------------------------------------------------
    def upload(self, geometry: SceneGeometry) -> linkgen.DeviceScene:
        return linkgen.upload(self.runtime, geometry)

    def initial_links(self, scene: linkgen.DeviceScene) -> linkgen.Links:
        return scene.roots

    def push_down(self, scene, tree, links):
        return linkgen.push_down(self.runtime, tree, links)

    def write_minimum(self, scene, tree, recoded):
        num_bins = tree.num_patches * scene.geometry.config.front_bins
        return recode.write_minimum(self.runtime, num_bins, recoded)

    def num_links(self, links) -> int:
        return int(links.count)

    def num_patches(self, tree: linkgen.Tree) -> int:
        return tree.num_patches

    def links_to_host(self, links) -> LinkSet:
        pairs = self.runtime.to_host(links.data, links.count).astype(np.int64)
        return LinkSet(pairs[:, 0].copy(), pairs[:, 1].copy())

    def tree_to_host(self, tree: linkgen.Tree) -> CompactTree:
        def host(array):
            return self.runtime.to_host(array, tree.num_patches).astype(np.int64)
        return CompactTree(host(tree.key), host(tree.level), host(tree.parent),
                           host(tree.first_child))

    def recoded_to_host(self, recoded: linkgen.Recoded) -> RecodedLinks:
        def host(array, dtype):
            return self.runtime.to_host(array, recoded.count).astype(dtype)
        return RecodedLinks(host(recoded.src, np.int64), host(recoded.dst, np.int64),
                            host(recoded.kind, np.int8), host(recoded.weight, np.float64),
                            host(recoded.dist, np.float64))

    # ----- light ------------------------------------------------------------------------------
    def light_to_host(self, state, direct) -> LightField:
        return light.to_host(self.runtime, state, direct)
