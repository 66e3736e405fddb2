"""The OpenCL backend's scene on the device and the array containers the stages pass on: links,
the compact tree and the recoded links. Every array named here lives on the device; indices are
int32 (the upload checks that TREE indices fit, recode that the bins do)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl import patch
from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.kernels.scan import exclusive_scan, scan_total
from framework.toolkit import (EPS_RELATIVE_TO_DIAGONAL, LinkbenchError, Recent, SceneGeometry,
                               num_root_pairs)

INT32_LIMIT = 2 ** 31 - 1
LINK_DTYPE = np.dtype((np.int32, 2))


class IndexRangeError(LinkbenchError, ValueError):
    """A count or index would not fit the kernels' int32 indices."""


def check_int32(what: str, value: int) -> None:
    """Raises IndexRangeError naming ``what`` when ``value`` exceeds int32."""
    if value > INT32_LIMIT:
        raise IndexRangeError(f"{what} is {value}, more than the int32 limit {INT32_LIMIT}")


@dataclass(frozen=True)
class DeviceScene:
    """A scene on the device (float32 / int32) and its host geometry.

    Attributes:
        faces: float4 (F * 8): (origin, area), u, v, normal, tangent, bitangent, box_min,
            box_max per face (``patch.FACE_ROWS``).
        tree_offset: int32 (F + 1); face_levels: int32 (F).
        node_ids: int4 (T), (face, level, i, j) of every TREE node.
        cosine_weight: float32 (n/2), C_fb.
        materials: float4 (F * 2): (albedo, 0), (emission, 0) per face.
        lights: float4 (NLt * 4): (origin, area), (u, 0), (v, 0), (radiance, 0) per light.
        faces64: double4 (F * 6): origin, u, v, normal, tangent, bitangent per face in float64
            (``patch.face_table64``) where the runtime searches bins in double, else a
            one-element placeholder.
    """

    geometry: SceneGeometry
    faces: DeviceArray
    tree_offset: DeviceArray
    face_levels: DeviceArray
    node_ids: DeviceArray
    cosine_weight: DeviceArray
    materials: DeviceArray
    lights: DeviceArray
    faces64: DeviceArray

    @property
    def num_faces(self) -> int:
        return self.geometry.faces.count

    @property
    def args(self) -> tuple:
        """SCENE_ARGS of the kernels."""
        return self.faces, self.tree_offset, self.face_levels, self.node_ids, self.num_faces

    @property
    def method_iv(self) -> bool:
        return self.geometry.config.method == "iv"

    @property
    def tree_size(self) -> int:
        return self.geometry.tree.size


@dataclass(frozen=True)
class Links:
    """A queue or list of links: ``data`` int2 (capacity) (sender, receiver) global TREE
    indices, of which the first ``count`` are valid.

    In the fast path ``count_at`` (int32 (1) on the device) holds the length and ``count`` is
    the launch size (a planned capacity, at least the length); kernels read the length there.
    """

    data: DeviceArray
    count: int
    count_at: DeviceArray | None = None

    @property
    def capacity(self) -> int:
        return self.data.length


@dataclass(frozen=True)
class Tree:
    """Compact tree: ``compact`` int32 (T) compact index per TREE node (-1 if unused); key,
    level, parent, first_child int32 (NP) per compact patch. In the fast path ``num_at``
    (int32 (1) on the device) holds NP too, for launches sized to a room of patches; where
    ``counted`` is False (a link creation whose counts are not read yet), ``num_patches`` is
    only a bound on NP, which the device alone holds."""

    compact: DeviceArray
    key: DeviceArray
    level: DeviceArray
    parent: DeviceArray
    first_child: DeviceArray
    num_patches: int
    num_at: DeviceArray | None = None
    counted: bool = True


@dataclass(frozen=True)
class Recoded:
    """Recoded links: src, dst, sender (compact index of s) int32, kind char, weight and dist
    float32, all (count); ``count_at`` as for ``Links``."""

    src: DeviceArray
    dst: DeviceArray
    kind: DeviceArray
    sender: DeviceArray
    weight: DeviceArray
    dist: DeviceArray
    count: int
    count_at: DeviceArray | None = None


@dataclass(frozen=True)
class Layout:
    """The device arrays of a scene that depend only on its TREE layout and bin table, not on
    where its faces are: tree_offset int32 (F + 1), face_levels int32 (F), node_ids int4 (T),
    cosine_weight float32 (n/2). No kernel writes them, so every scene
    of the layout shares one copy (``Layouts``)."""

    tree_offset: DeviceArray
    face_levels: DeviceArray
    node_ids: DeviceArray
    cosine_weight: DeviceArray


class Layouts(Recent[Layout]):
    """The ``Layout`` of the most recent layouts by ``layout_key``, so that the frames of a
    moving scene upload only their face, material and light records."""

    SIZE = 4

    def __init__(self):
        super().__init__(self.SIZE)


def layout_key(geometry: SceneGeometry) -> tuple:
    """What a ``Layout`` is made of: the TREE offsets and levels and the bins' weights."""
    return (geometry.tree.offset.tobytes(), geometry.tree.levels.tobytes(),
            geometry.bins.cosine_weight.tobytes())


def upload_layout(runtime: Runtime, geometry: SceneGeometry) -> Layout:
    """The layout arrays of ``geometry`` on the device (``node_ids`` computed there)."""
    tree_offset = runtime.upload(geometry.tree.offset.astype(np.int32))
    return Layout(tree_offset=tree_offset,
                  face_levels=runtime.upload(geometry.tree.levels.astype(np.int32)),
                  node_ids=patch.node_ids(runtime, geometry, tree_offset),
                  cosine_weight=runtime.upload(geometry.bins.cosine_weight.astype(np.float32)))


def upload(runtime: Runtime, geometry: SceneGeometry,
           layouts: Layouts | None = None) -> DeviceScene:
    """Copies faces, materials, lights, TREE layout, bin weights and the root links to the
    device; the layout arrays come from ``layouts`` where it holds them (shared with the
    scenes uploaded before), and are added to it otherwise.

    Raises:
        IndexRangeError: the TREE has more nodes than int32 indices reach.
    """
    check_int32("the TREE size", geometry.tree.size)
    if layouts is None:
        layout = upload_layout(runtime, geometry)
    else:
        layout = layouts.take(layout_key(geometry), lambda: upload_layout(runtime, geometry))
    return DeviceScene(
        geometry=geometry,
        faces=runtime.upload(patch.face_table(geometry)),
        tree_offset=layout.tree_offset,
        node_ids=layout.node_ids,
        face_levels=layout.face_levels,
        cosine_weight=layout.cosine_weight,
        materials=runtime.upload(patch.material_table(geometry)),
        lights=runtime.upload(patch.light_table(geometry)),
        faces64=(runtime.upload(patch.face_table64(geometry)) if runtime.bin_search_double
                 else runtime.full(1, np.float32, 0.0)))


def initial_links(runtime: Runtime, scene: DeviceScene) -> Links:
    """The root links of all ordered pairs of distinct faces that the root oracle does not
    cull: int2 (N) on the device, N <= F (F - 1)."""
    return root_links(runtime, scene, 0, num_root_pairs(scene.num_faces))


def root_links(runtime: Runtime, scene: DeviceScene, start: int, count: int,
               out: DeviceArray | None = None, count_at: DeviceArray | None = None,
               overflow: DeviceArray | None = None) -> Links:
    """The root links of pairs ``start .. start + count - 1`` (``framework.flow.roots``) that
    pass the oracle's two CULL tests (``root_flags``: ``refine.cl``'s ``culled``), made on the
    device in pair order (flags, their exclusive scan, the writes): int2, written into ``out``
    where given (its slots; more root links: none, and ``overflow`` raised). Their number
    goes to ``count_at`` (int32 (1)) where given, with no host read (the Links' count is then
    the launch size); else it is read to the host.

    Raises:
        IndexRangeError: ``count`` exceeds int32 indices.
    """
    check_int32("a root chunk's links", count)
    flags = runtime.empty(max(count, 1), np.int8)
    runtime.launch("links", "root_flags", count, *scene.args, start, count,
                   EPS_RELATIVE_TO_DIAGONAL, scene.method_iv, flags)
    slots = exclusive_scan(runtime, "flag", flags, count)
    data = empty_links(runtime, max(count, 1)) if out is None else out
    runtime.launch("links", "root_links", max(count, 1), scene.tree_offset, scene.num_faces,
                   start, count, flags, slots, data.length, data, count_at, overflow)
    if count_at is not None:
        return Links(data, min(count, data.length), count_at)
    return Links(data, scan_total(runtime, slots), None)


def empty_links(runtime: Runtime, capacity: int) -> DeviceArray:
    """An uninitialised int2 (capacity) link buffer."""
    return runtime.empty(capacity, LINK_DTYPE)
