"""The Warp backend's own objects (device arrays with their lengths), the scene upload and the
queue of root links."""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp.kernels import refine as kf
from backends.warp.kernels.light import AreaLight
from backends.warp.patch import METHOD_AR, METHOD_IV, Face, SceneData
from framework.core.geometry import SceneGeometry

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
    """

    compact: wp.array
    key: wp.array
    level: wp.array
    parent: wp.array
    first_child: wp.array
    count: wp.array
    size: int | None = None

    def length(self) -> int:
        if self.size is None:
            self.size = read_int(self.count)
        return self.size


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


def _face_records(geometry: SceneGeometry) -> np.ndarray:
    """(F,) NumPy records in the layout of the ``Face`` struct (one vectorised fill, no
    per-face Python objects: a dynamic scene uploads its faces every frame)."""
    faces = geometry.faces
    records = np.zeros(faces.count, dtype=np.dtype(Face.numpy_dtype()))
    for name in ("origin", "u", "v", "normal", "tangent", "bitangent"):
        vectors = getattr(faces, name)
        records[name] = vectors
        records[name + "64"] = vectors
    records["area"] = faces.area
    records["levels"] = geometry.tree.levels
    records["box_min"] = faces.box_min
    records["box_max"] = faces.box_max
    return records


class UploadPool:
    """Device arrays of uploaded scenes that are gone, by (device, role, dtype, length), for the
    next upload of that layout to fill in place: the frames of a moving scene then live in the same
    device memory, so a graph captured on one frame's arrays (the fused bounce) replays on the
    next. An array comes back only when the WarpScene that held it has been freed, so no live
    scene's arrays are ever overwritten. At most ``SPARE`` arrays are kept per key."""

    SPARE = 2

    def __init__(self):
        self.spare: dict[tuple, list[wp.array]] = {}

    @staticmethod
    def _key(device: str, role: str, dtype, length: int) -> tuple:
        return (str(device), role, dtype, length)

    def filled(self, role: str, values: np.ndarray, dtype, device: str) -> wp.array:
        """A (len(values),) ``dtype`` array on ``device`` holding ``values``: a spare one of
        the same ``role`` (which scene array it is) filled in place, else a new one."""
        spares = self.spare.get(self._key(device, role, dtype, len(values)))
        if not spares:
            return wp.array(values, dtype=dtype, device=device)
        array = spares.pop()
        array.assign(values)
        return array

    def give_back(self, arrays: dict[str, wp.array]) -> None:
        """The arrays of a freed scene by role (called by its finalizer)."""
        for role, array in arrays.items():
            key = self._key(array.device, role, array.dtype, array.shape[0])
            spares = self.spare.setdefault(key, [])
            if len(spares) < self.SPARE:
                spares.append(array)


def upload(geometry: SceneGeometry, device: str, pool: UploadPool | None = None) -> WarpScene:
    """Copies faces, the TREE layout and the bin table to ``device`` (float32 / int32), into
    spare arrays of ``pool`` where it has them (and back to it when the scene is freed).

    Raises:
        ValueError: the TREE or the bins of the compact tree do not fit int32 indices.
    """
    tree_size = geometry.tree.size
    half = geometry.config.front_bins
    if tree_size * half > INT32_LIMIT:
        raise ValueError(f"TREE of {tree_size} nodes x {half} front bins = {tree_size * half} "
                         f"bins exceeds the int32 indices of the warp backend ({INT32_LIMIT})")
    pool = pool or UploadPool()
    faces = geometry.faces

    arrays: dict[str, wp.array] = {}

    def put(role: str, values: np.ndarray, dtype) -> wp.array:
        arrays[role] = pool.filled(role, values, dtype, device)
        return arrays[role]

    data = SceneData()
    data.faces = put("faces", _face_records(geometry), Face)
    data.offset = put("offset", geometry.tree.offset.astype(np.int32), wp.int32)
    data.num_faces = faces.count
    data.omega_bin = float(geometry.bins.omega_bin)
    data.k = geometry.bins.k
    data.half = half
    data.method = METHOD_AR if geometry.config.method == "ar" else METHOD_IV
    data.cosine_weight = put("cosine_weight", geometry.bins.cosine_weight.astype(np.float32),
                             wp.float32)
    scene = WarpScene(geometry=geometry, data=data, device=device, tree_size=tree_size,
                      albedo=put("albedo", faces.albedo.astype(np.float32), wp.vec3),
                      emission=put("emission", faces.emission.astype(np.float32), wp.vec3),
                      lights=put("lights", _light_records(geometry), AreaLight))
    weakref.finalize(scene, pool.give_back, arrays)
    return scene


def _light_records(geometry: SceneGeometry) -> np.ndarray:
    """(L,) NumPy records in the layout of the ``AreaLight`` struct."""
    lights = geometry.lights
    records = np.zeros(lights.count, dtype=np.dtype(AreaLight.numpy_dtype()))
    for name in ("origin", "u", "v", "normal", "area", "radiance"):
        records[name] = getattr(lights, name)
    return records


def empty_links(capacity: int, device: str) -> WarpLinks:
    """A link list of ``capacity`` slots and length 0."""
    return WarpLinks(wp.empty(capacity, dtype=wp.int32, device=device),
                     wp.empty(capacity, dtype=wp.int32, device=device),
                     device_int(0, device), 0)


def root_links(offset: wp.array, num_faces: int, device: str) -> WarpLinks:
    """All ordered pairs of distinct faces as root patches, sender-major, from the faces' first
    TREE indices ``offset`` (F + 1,) int32 on ``device``."""
    count = num_faces * (num_faces - 1)
    queue = empty_links(max(count, 1), device)
    wp.launch(kf.initial_links_kernel, dim=count, device=device,
              inputs=[offset, num_faces, queue.sender, queue.receiver])
    queue.count.fill_(count)
    queue.size = count
    return queue


def initial_links(scene: WarpScene) -> WarpLinks:
    """All ordered pairs of distinct faces as root patches, sender-major."""
    return root_links(scene.data.offset, scene.num_faces, scene.device)
