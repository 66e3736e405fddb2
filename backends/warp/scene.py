"""The Warp backend's own objects (device arrays with their lengths, and the keys of the graphs
captured on them) and the queue of root links; the upload is in ``scene_upload``."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from backends.warp.device_graphs import arrays_key
from backends.warp.kernels import refine as kf
from backends.warp.patch import SceneData
from framework.toolkit import SceneGeometry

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


def root_queue(offset: wp.array, num_faces: int, device: str, start: int = 0,
               count: int | None = None, out: WarpLinks | None = None) -> WarpLinks:
    """The root links of pairs ``start .. start + count - 1`` of the ordered pairs of distinct
    faces (all where ``count`` is None; ``framework.flow.roots``), from the faces' first TREE
    indices ``offset`` (F + 1,) int32 on ``device``; written into ``out`` (at least ``count``
    slots) where given, its length set on the device."""
    count = num_faces * (num_faces - 1) - start if count is None else count
    queue = empty_links(max(count, 1), device) if out is None else out
    fill_root_links(queue, offset, num_faces, start, count, device)
    queue.size = count
    return queue


def fill_root_links(queue: WarpLinks, offset: wp.array, num_faces: int, start: int,
                    count: int, device: str) -> None:
    """Writes the root links of pairs ``start .. start + count - 1`` into ``queue``'s first
    slots and ``count`` into its device length (both enqueued; capturable)."""
    if count > 0:
        wp.launch(kf.root_links_kernel, dim=count, device=device,
                  inputs=[offset, num_faces, wp.int64(start), queue.sender, queue.receiver])
    queue.count.fill_(count)


def initial_links(scene: WarpScene) -> WarpLinks:
    """All ordered pairs of distinct faces as root patches, sender-major."""
    return root_queue(scene.data.offset, scene.num_faces, scene.device)


def root_links(scene: WarpScene, start: int, count: int) -> WarpLinks:
    """The root links of pairs ``start .. start + count - 1`` (``Backend.root_links``)."""
    return root_queue(scene.data.offset, scene.num_faces, scene.device, start, count)
