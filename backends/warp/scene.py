"""The Warp backend's own objects (device arrays with their lengths, and the keys of the graphs
captured on them) and the queue of root links; the upload is in ``scene_upload``."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import refine as kf
from backends.warp.patch import SceneData
from framework.toolkit import SceneGeometry, num_root_pairs

INT32_LIMIT = 2 ** 31 - 1


def device_int(value: int, device: str) -> wp.array:
    """A one-element int32 device array holding ``value`` (a device-side count)."""
    return wp.array([value], dtype=wp.int32, device=device)


def read_int(array: wp.array) -> int:
    """The first element of a small int32 device array, read to the host (synchronises)."""
    return int(array.numpy()[0])


@dataclass
class WarpScene:
    """An uploaded scene: the kernels' SceneData and the host geometry it came from.

    Attributes:
        geometry: the host SceneGeometry (float64).
        data: SceneData struct whose arrays live on ``device``.
        device: Warp device name.
        tree_size: T, nodes of the global TREE.
        albedo, emission: (F,) vec3 per face.
        lights: (NLt,) AreaLight.
    """

    geometry: SceneGeometry
    data: SceneData
    device: str
    tree_size: int
    albedo: wp.array
    emission: wp.array
    lights: wp.array

    @property
    def num_faces(self) -> int:
        return self.geometry.faces.count

    def graph_key(self) -> tuple:
        """What a launch captured with this scene's arrays depends on: their addresses and
        lengths, and the SceneData scalars (passed by value)."""
        data = self.data
        return (str(self.device), *arrays_key(data.faces, data.offset, data.cosine_weight,
                                              self.albedo, self.emission, self.lights),
                data.num_faces, data.omega_bin, data.k, data.half, data.method)


def _counted_length(self) -> int:
    """Host length of a device list with a ``count`` array (read once, then kept in ``size``)."""
    if self.size is None:
        self.size = read_int(self.count)
    return self.size


def _counted_launch_dim(self) -> int:
    """Threads to launch over a device list: its length if known, else its capacity."""
    return self.size if self.size is not None else self.capacity


@dataclass
class WarpLinks:
    """A queue or list of links on the device.

    Attributes:
        sender, receiver: (capacity,) int32 global TREE indices; the first ``count[0]`` valid.
        count: (1,) int32 device-side length.
        size: the length on the host, or None until read from ``count``.
    """

    sender: wp.array
    receiver: wp.array
    count: wp.array
    size: int | None = None

    @property
    def capacity(self) -> int:
        return int(self.sender.shape[0])

    length = _counted_length
    launch_dim = _counted_launch_dim


@dataclass
class WarpDecisions:
    """Oracle output: decision (N,) int32 code, counts (N,) vec2i (children, is FINAL)."""

    decision: wp.array
    counts: wp.array
    length: int


@dataclass
class WarpTree:
    """The compact tree on the device.

    Attributes:
        compact: (T,) int32 compact index of each TREE node, -1 if unused.
        key, level, parent, first_child: (T,) int32, the first NP entries valid.
        count: (1,) int32 NP on the device.
        size: NP on the host, or None until read.
        bound: a bound of NP known without a read (a plan's patch capacity, which its replay
            checks), or None.
    """

    compact: wp.array
    key: wp.array
    level: wp.array
    parent: wp.array
    first_child: wp.array
    count: wp.array
    size: int | None = None
    bound: int | None = None

    def length(self) -> int:
        if self.size is None:
            self.size = read_int(self.count)
        return self.size

    def slots(self) -> int:
        """Patch slots that serve this tree without reading NP: NP where known, else the
        bound, else NP read."""
        if self.size is None and self.bound is not None:
            return self.bound
        return self.length()

    def graph_key(self) -> tuple:
        """The addresses and lengths of the tree's arrays (NP is read on the device)."""
        return arrays_key(self.compact, self.key, self.level, self.parent, self.first_child,
                          self.count)


@dataclass
class WarpBins:
    """Bin search output per final link: fb_s, fb_r, kind, (N,) int32 each."""

    fb_s: wp.array
    fb_r: wp.array
    kind: wp.array


@dataclass
class WarpRecoded:
    """Recoded links: src, dst, kind, sender (compact index) (N,) int32; weight, dist (N,)
    float32; count (1,) int32 device length and its host copy ``size`` (None until read).
    ``ends``: where the links are sorted by receiver bin (a planned link creation with the
    segmented gather), (B,) int32 the slot where each bin's links end; else None."""

    src: wp.array
    dst: wp.array
    kind: wp.array
    weight: wp.array
    dist: wp.array
    sender: wp.array
    count: wp.array
    size: int | None = None
    ends: wp.array | None = None

    @property
    def capacity(self) -> int:
        return int(self.src.shape[0])

    length = _counted_length
    launch_dim = _counted_launch_dim

    def graph_key(self) -> tuple:
        """The addresses and lengths of the links' arrays, and the threads launched over them."""
        return (*arrays_key(self.src, self.dst, self.kind, self.weight, self.dist, self.sender,
                            self.count, self.ends), self.launch_dim())


def empty_links(capacity: int, device: str) -> WarpLinks:
    """A link list of ``capacity`` slots and length 0."""
    return WarpLinks(wp.empty(capacity, dtype=wp.int32, device=device),
                     wp.empty(capacity, dtype=wp.int32, device=device),
                     device_int(0, device), 0)


@dataclass
class RootScratch:
    """What the root round's face-level cull needs beside the queue: ``flags`` and ``slots``
    (pairs,) int32 (a pair kept, its slot: the exclusive scan of the flags) and ``overflow``
    (1,) int32, raised where the kept pairs exceed the queue's slots."""

    flags: wp.array
    slots: wp.array
    overflow: wp.array


def root_scratch(pairs: int, device: str, overflow: wp.array | None = None) -> RootScratch:
    """Scratch for chunks of up to ``pairs`` root pairs on ``device`` (a flag of its own
    where ``overflow`` is None)."""
    size = max(pairs, 1)
    return RootScratch(wp.empty(size, dtype=wp.int32, device=device),
                       wp.empty(size, dtype=wp.int32, device=device),
                       device_int(0, device) if overflow is None else overflow)


def root_queue(data: SceneData, device: str, start: int = 0, count: int | None = None
               ) -> WarpLinks:
    """The root links of pairs ``start .. start + count - 1`` of the ordered pairs of distinct
    faces (all where ``count`` is None; ``framework.flow.roots``) that the root oracle does
    not cull (``fill_root_links``), on ``device``; its length read to the host."""
    count = num_root_pairs(data.num_faces) - start if count is None else count
    queue = empty_links(max(count, 1), device)
    fill_root_links(queue, data, start, count, root_scratch(count, device), device)
    queue.size = read_int(queue.count)
    return queue


def fill_root_links(queue: WarpLinks, data: SceneData, start: int, count: int,
                    scratch: RootScratch, device: str) -> None:
    """Writes the root links of pairs ``start .. start + count - 1`` that pass the oracle's
    two CULL tests (``kernels.refine.culled``) into ``queue``'s first slots, in pair order
    (flags, their exclusive scan, the writes), and their number into its device length; more
    than its slots: length 0 and ``scratch.overflow`` raised. All enqueued (capturable)."""
    if count <= 0:
        queue.count.zero_()
        return
    wp.launch(kf.root_flags_kernel, dim=count, device=device,
              inputs=[data, wp.int64(start), scratch.flags])
    wp.utils.array_scan(scratch.flags[:count], scratch.slots[:count], inclusive=False)
    wp.launch(kf.root_links_kernel, dim=count, device=device,
              inputs=[data.offset, data.num_faces, wp.int64(start), count, scratch.flags,
                      scratch.slots, queue.sender, queue.receiver, queue.count,
                      scratch.overflow])


def initial_links(scene: WarpScene) -> WarpLinks:
    """The root links of all ordered pairs of distinct faces that the root oracle does not
    cull, sender-major."""
    return root_queue(scene.data, scene.device)


def root_links(scene: WarpScene, start: int, count: int) -> WarpLinks:
    """The root links of pairs ``start .. start + count - 1`` that the root oracle does not
    cull, in pair order (``Backend.root_links``)."""
    return root_queue(scene.data, scene.device, start, count)
