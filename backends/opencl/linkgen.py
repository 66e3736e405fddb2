"""Link creation on OpenCL (ALGORITHM.md section 4): host side of kernels/links.cl and
kernels/recode.cl. Every array named here lives on the device; indices are int32 (the upload
checks that TREE indices and bins fit)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.opencl.runtime import DeviceArray, Runtime
from backends.opencl.scan import exclusive_scan, scan_total
from framework.core.errors import LinkbenchError
from framework.core.geometry import SceneGeometry
from framework.core.stages import ScanResult

INT32_LIMIT = 2 ** 31 - 1
#: Initial capacity (links) of the growing list of final links.
MIN_LINK_CAPACITY = 1 << 12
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
        faces: float4 (F * 6): (origin, area), u, v, normal, tangent, bitangent per face.
        tree_offset: int32 (F + 1); face_levels: int32 (F).
        node_ids: int4 (T), (face, level, i, j) of every TREE node.
        cosine_weight: float32 (n/2), C_fb.
        roots: int2 (F (F - 1)), the initial links.
        materials: float4 (F * 2): (albedo, 0), (emission, 0) per face.
        lights: float4 (NLt * 4): (origin, area), (u, 0), (v, 0), (radiance, 0) per light.
    """

    geometry: SceneGeometry
    faces: DeviceArray
    tree_offset: DeviceArray
    face_levels: DeviceArray
    node_ids: DeviceArray
    cosine_weight: DeviceArray
    roots: Links
    materials: DeviceArray
    lights: DeviceArray

    @property
    def num_faces(self) -> int:
        return self.geometry.faces.count

    @property
    def args(self) -> tuple:
        """SCENE_ARGS of the kernels."""
        return self.faces, self.tree_offset, self.face_levels, self.node_ids, self.num_faces

    @property
    def coordinate_scale(self) -> float:
        """Largest magnitude of a face corner coordinate (m), for rounding bounds."""
        faces = self.geometry.faces
        corners = np.concatenate([faces.origin, faces.origin + faces.u, faces.origin + faces.v,
                                  faces.origin + faces.u + faces.v])
        return float(np.abs(corners).max(initial=0.0))

    @property
    def method_iv(self) -> bool:
        return self.geometry.config.method == "iv"

    @property
    def tree_size(self) -> int:
        return self.geometry.tree.size


@dataclass(frozen=True)
class Links:
    """A queue or list of links: ``data`` int2 (capacity) (sender, receiver) global TREE
    indices, of which the first ``count`` are valid."""

    data: DeviceArray
    count: int

    @property
    def capacity(self) -> int:
        return self.data.length


@dataclass(frozen=True)
class Decisions:
    """Oracle output: ``decision`` char (count), CULL / FINAL / SPLIT_* codes."""

    decision: DeviceArray
    count: int


@dataclass(frozen=True)
class Tree:
    """Compact tree: ``compact`` int32 (T) compact index per TREE node (-1 if unused); key,
    level, parent, first_child int32 (NP) per compact patch."""

    compact: DeviceArray
    key: DeviceArray
    level: DeviceArray
    parent: DeviceArray
    first_child: DeviceArray
    num_patches: int


@dataclass(frozen=True)
class Bins:
    """Bin search output: fb_s, fb_r int32 (count), kind char (count)."""

    fb_s: DeviceArray
    fb_r: DeviceArray
    kind: DeviceArray
    count: int


@dataclass(frozen=True)
class Recoded:
    """Recoded links: src, dst, sender (compact index of s) int32, kind char, weight and dist
    float32, all (count)."""

    src: DeviceArray
    dst: DeviceArray
    kind: DeviceArray
    sender: DeviceArray
    weight: DeviceArray
    dist: DeviceArray
    count: int


def _face_table(geometry: SceneGeometry) -> np.ndarray:
    faces = geometry.faces
    table = np.zeros((faces.count, 6, 4), dtype=np.float32)
    for slot, vectors in enumerate((faces.origin, faces.u, faces.v, faces.normal,
                                    faces.tangent, faces.bitangent)):
        table[:, slot, :3] = vectors
    table[:, 0, 3] = faces.area
    return table


def vec4(array: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 4) float32 with a zero fourth component."""
    out = np.zeros((array.shape[0], 4), dtype=np.float32)
    out[:, :3] = array
    return out


def _material_table(geometry: SceneGeometry) -> np.ndarray:
    faces = geometry.faces
    return np.stack([vec4(faces.albedo), vec4(faces.emission)], axis=1)


def _light_table(geometry: SceneGeometry) -> np.ndarray:
    lights = geometry.lights
    table = np.stack([vec4(lights.origin), vec4(lights.u), vec4(lights.v),
                      vec4(lights.radiance)], axis=1)
    table[:, 0, 3] = lights.area
    return table


def upload(runtime: Runtime, geometry: SceneGeometry) -> DeviceScene:
    """Copies faces, materials, lights, TREE layout, bin weights and the root links to the
    device.

    Raises:
        IndexRangeError: the TREE has more nodes than int32 indices reach.
    """
    check_int32("the TREE size", geometry.tree.size)
    sender, receiver = geometry.initial_links
    roots = np.stack([sender, receiver], axis=1).astype(np.int32)
    tree_offset = runtime.upload(geometry.tree.offset.astype(np.int32))
    node_ids = runtime.empty(geometry.tree.size, np.dtype((np.int32, 4)))
    runtime.launch("links", "node_ids", geometry.tree.size, tree_offset, geometry.faces.count,
                   geometry.tree.size, node_ids)
    return DeviceScene(
        geometry=geometry,
        faces=runtime.upload(_face_table(geometry)),
        tree_offset=tree_offset,
        node_ids=node_ids,
        face_levels=runtime.upload(geometry.tree.levels.astype(np.int32)),
        cosine_weight=runtime.upload(geometry.bins.cosine_weight.astype(np.float32)),
        roots=Links(_upload_links(runtime, roots), roots.shape[0]),
        materials=runtime.upload(_material_table(geometry)),
        lights=runtime.upload(_light_table(geometry)))


def _upload_links(runtime: Runtime, pairs: np.ndarray) -> DeviceArray:
    array = runtime.upload(pairs.reshape(-1))
    return DeviceArray(array.buffer, LINK_DTYPE, pairs.shape[0])


def empty_links(runtime: Runtime, capacity: int) -> DeviceArray:
    """An uninitialised int2 (capacity) link buffer."""
    return runtime.empty(capacity, LINK_DTYPE)


def oracle(runtime: Runtime, scene: DeviceScene, queue: Links) -> Decisions:
    """Decision per queued link (ALGORITHM.md 4, Oracle)."""
    decision = runtime.empty(queue.count, np.int8)
    bins = scene.geometry.bins
    runtime.launch("links", "oracle", queue.count, queue.data, queue.count, *scene.args,
                   float(scene.geometry.faces.eps), float(bins.omega_bin), scene.method_iv,
                   decision)
    return Decisions(decision, queue.count)


def scan(runtime: Runtime, decisions: Decisions) -> ScanResult:
    """Exclusive scan of (children << 32 | final) per link; reads the two totals.

    Raises:
        IndexRangeError: the next queue would exceed int32 indices.
    """
    offsets = exclusive_scan(runtime, "decision", decisions.decision, decisions.count)
    total = scan_total(runtime, offsets)
    num_children, num_final = total >> 32, total & 0xFFFFFFFF
    check_int32("the next queue's length", num_children)
    return ScanResult(offsets=offsets, num_children=num_children, num_final=num_final)


def _grown(runtime: Runtime, links: Links | None, extra: int) -> Links:
    """``links`` with room for ``extra`` more (a copy into a larger buffer when needed; the
    capacity at least doubles, so appending is amortised linear)."""
    count = links.count if links is not None else 0
    needed = count + extra
    check_int32("the number of final links", needed)
    if links is not None and needed <= links.capacity:
        return links
    capacity = max(needed, MIN_LINK_CAPACITY, 2 * (links.capacity if links else 0))
    data = empty_links(runtime, min(capacity, INT32_LIMIT))
    if links is not None:
        runtime.copy(data, links.data, count)
    return Links(data, count)


def refine(runtime: Runtime, scene: DeviceScene, queue: Links, decisions: Decisions,
           scanned: ScanResult, links: Links | None) -> tuple[Links, Links]:
    """Children at their offsets (next queue) and FINAL links appended to ``links``."""
    output = _grown(runtime, links, scanned.num_final)
    next_queue = empty_links(runtime, scanned.num_children)
    runtime.launch("links", "refine", queue.count, queue.data, queue.count, decisions.decision,
                   scanned.offsets, scene.tree_offset, scene.num_faces, next_queue,
                   output.data, output.count)
    return (Links(next_queue, scanned.num_children),
            Links(output.data, output.count + scanned.num_final))


def mark_used_patches(runtime: Runtime, scene: DeviceScene, links: Links) -> DeviceArray:
    """TREE marks, char (T): linked patches, closed level by level from the deepest up."""
    size = scene.tree_size
    marks = runtime.full(size, np.int8, 0)
    runtime.launch("links", "mark_linked", links.count, links.data, links.count, marks)
    for level in range(scene.geometry.tree.depth, 0, -1):
        runtime.launch("links", "close_marks", size, marks, size, scene.tree_offset,
                       scene.num_faces, level)
    return marks


def compute_topology(runtime: Runtime, scene: DeviceScene, marks: DeviceArray) -> Tree:
    """Compact indices by an exclusive scan of the marks, then per patch key, level, parent,
    first child."""
    size = scene.tree_size
    offsets = exclusive_scan(runtime, "flag", marks, size)
    num_patches = scan_total(runtime, offsets)
    compact = runtime.empty(size, np.int32)
    key, level, parent, first_child = (runtime.empty(num_patches, np.int32) for _ in range(4))
    runtime.launch("links", "topology", size, marks, offsets, size, scene.tree_offset,
                   scene.face_levels, scene.num_faces, compact, key, level, parent, first_child)
    return Tree(compact, key, level, parent, first_child, num_patches)


def push_down(runtime: Runtime, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them."""
    counts = runtime.empty(links.count, np.int32)
    runtime.launch("links", "push_count", links.count, links.data, links.count, tree.compact,
                   tree.first_child, counts)
    offsets = exclusive_scan(runtime, "count", counts, links.count)
    total = scan_total(runtime, offsets)
    check_int32("the number of pushed-down links", total)
    out = empty_links(runtime, total)
    runtime.launch("links", "push_write", links.count, links.data, links.count, tree.compact,
                   tree.first_child, tree.key, offsets, out)
    return Links(out, total)
