"""The work-group size of element-wise kernels, chosen per device by measurement.

At prepare time the bin search (a typical per-link kernel: patch geometry, a few dozen flops,
int and char stores) runs over ``PROBE_LINKS`` links of the scene at each candidate size that
the device allows, and the fastest size (``measure``) is kept for every later launch.
The choice is cached per device (its platform and name) and build options for the process, so
a second backend or scene on the same device measures nothing. Results do not depend on the
size: every kernel guards ``gid < count`` and none shares work within a group.

On a busy machine the probe is noisy (PoCL on 2 cores: 10-30 % between runs), so a size must
beat the kind's default (``device_runtime.LOCAL_SIZE``) by ``MARGIN`` to replace it.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from backends.opencl import recode
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.scene import LINK_DTYPE, DeviceScene, Links

CANDIDATES = (32, 64, 128, 256)
PROBE_LINKS = 1 << 16
PROBE_REPEATS = 5
#: A size must beat the device kind's default by this fraction to replace it (timing noise of
#: a few percent would otherwise flip the choice from run to run).
MARGIN = 0.05
_CHOSEN: dict[tuple, int] = {}


def probe_key(runtime: Runtime) -> tuple:
    """What a measured choice depends on: the device (platform and name) and build options."""
    device = runtime.device
    return (device.platform.name.strip(), device.name.strip(), runtime.programs.options)


def candidates(max_work_group_size: int) -> tuple[int, ...]:
    """The candidate sizes a device allows (at least one: the largest it allows if smaller)."""
    allowed = tuple(size for size in CANDIDATES if size <= max_work_group_size)
    return allowed or (max_work_group_size,)


def _probe_links(runtime: Runtime, scene: DeviceScene) -> Links:
    """PROBE_LINKS (sender, receiver) pairs of TREE nodes of two different faces (fixed seed)."""
    offset = scene.geometry.tree.offset
    faces = scene.num_faces
    rng = np.random.default_rng(0)
    face_s = rng.integers(0, faces, PROBE_LINKS)
    face_r = (face_s + rng.integers(1, max(faces, 2), PROBE_LINKS)) % max(faces, 1)

    def node(face):
        return offset[face] + (rng.random(PROBE_LINKS) * (offset[face + 1] - offset[face]))
    pairs = np.stack([node(face_s), node(face_r)], axis=1).astype(np.int32)
    data = runtime.upload(pairs.reshape(-1))
    return Links(DeviceArray(data.buffer, LINK_DTYPE, PROBE_LINKS), PROBE_LINKS)


def _launch_ms(runtime: Runtime, launch) -> float:
    start = cl.enqueue_marker(runtime.queue)
    launch()
    end = cl.enqueue_marker(runtime.queue)
    end.wait()
    return (end.profile.end - start.profile.end) * 1e-6


def measure(runtime: Runtime, scene: DeviceScene) -> dict[int, float]:
    """Device ms of the probe at each candidate size, the best of PROBE_REPEATS launches taken
    in turns over the sizes (so that a slow phase of the machine hits every size alike), after
    one untimed launch per size; the runtime's size is restored."""
    if scene.num_faces < 2:
        return {}
    links = _probe_links(runtime, scene)
    sizes = candidates(runtime.device.max_work_group_size)
    kept, times = runtime.local_size, dict.fromkeys(sizes, np.inf)

    def launch():
        recode.bin_search(runtime, scene, links)
    try:
        for repeat in range(PROBE_REPEATS + 1):
            for size in sizes:
                runtime.local_size = size
                elapsed = _launch_ms(runtime, launch)
                if repeat:                     # launch 0: PoCL specialises for the size
                    times[size] = min(times[size], elapsed)
    finally:
        runtime.local_size = kept
    return times


def pick(times: dict[int, float], default: int) -> int:
    """The fastest size of ``times`` (ms per size), or ``default`` if it was measured and is
    within ``MARGIN`` of the fastest."""
    fastest = min(times, key=times.get)
    if default in times and times[default] <= (1.0 + MARGIN) * times[fastest]:
        return default
    return fastest


def choose_local_size(runtime: Runtime, scene: DeviceScene) -> int:
    """Sets and returns the runtime's work-group size: the cached choice for its device, else
    the fastest measured on ``scene``, unless the kind's default is within ``MARGIN`` of it
    (the default where nothing could be measured)."""
    key = probe_key(runtime)
    if key not in _CHOSEN:
        times = measure(runtime, scene)
        if not times:
            return runtime.local_size
        _CHOSEN[key] = pick(times, runtime.local_size)
    runtime.local_size = _CHOSEN[key]
    return runtime.local_size
