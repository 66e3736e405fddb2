"""Upload: the TorchScene of a SceneGeometry, with the tables of its TREE layout made once.

A scene's tables are of two kinds. Those that follow from the TREE layout and the configuration
alone (``Layout``: the node columns face, level, parent, child 0 and half size, the level rows,
the bins, the root links, the TREE offsets) are built once per ``layout_key`` and shared, read
only, by every scene of that layout. Those that move with the faces and lights are views of one
device byte buffer per scene (``Layout.posed``): the face and light tables, computed on the host
in float64 and rounded once, arrive in one copy (from pinned memory on CUDA, which the host does
not wait for), and the node centres and split areas follow on the device from the faces'
float64 frames in the host's own operations (``node_arrays``), rounded once.

``Uploads`` keeps the layouts and the posed buffers of freed scenes: a buffer comes back when the
scene that held it is freed and the next upload of its size fills it in place, so the frames of a
moving scene keep their tables at the same addresses; a live scene's buffer is never handed out.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch

from backends.torch.light_direct import plane_arrays
from backends.torch.patch import dot
from backends.torch.render import target_arrays
from backends.torch.scene import (FLOAT, GEOMETRY, INDEX, FaceTable, LightTable, NodeTable,
                                  TorchScene, gather)
from framework.toolkit import Recent, SceneGeometry, decode, level_start, light_samples

_NUMPY = {FLOAT: np.float32, INDEX: np.int64, GEOMETRY: np.float64}
_ALIGN = 8   # bytes: every part of a buffer starts at a multiple of the widest element


class Packing:
    """Named arrays side by side in one byte buffer, each at a multiple of ``_ALIGN``.

    Args:
        entries: (name, shape, dtype) in buffer order; dtype FLOAT, INDEX or GEOMETRY.
    Attributes:
        nbytes: the buffer's length in bytes (at least ``_ALIGN``).
    """

    def __init__(self, entries: list[tuple[str, tuple[int, ...], torch.dtype]]):
        self.entries = [(name, tuple(int(n) for n in shape), dtype)
                        for name, shape, dtype in entries]
        self.starts, self.sizes, total = [], [], 0
        for _, shape, dtype in self.entries:
            self.starts.append(total)
            self.sizes.append(int(np.prod(shape, dtype=np.int64)) * dtype.itemsize)
            total += -(-self.sizes[-1] // _ALIGN) * _ALIGN
        self.nbytes = max(total, _ALIGN)

    def views(self, buffer: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every entry as a view of ``buffer`` ((nbytes,) uint8, any device), by name."""
        return {name: buffer[start:start + size].view(dtype).view(shape)
                for start, size, (name, shape, dtype)
                in zip(self.starts, self.sizes, self.entries)}

    def pack(self, arrays: dict[str, np.ndarray], out: np.ndarray) -> None:
        """Writes ``arrays`` (host, by name, a prefix of the entries) into ``out`` ((>= the
        prefix's bytes,) uint8), each rounded to its entry's dtype (NumPy rounds float64 to
        float32 to nearest even, as torch does).

        Raises:
            ValueError: an array's shape is not its entry's.
        """
        for start, (name, shape, dtype) in zip(self.starts, self.entries[:len(arrays)]):
            array = np.asarray(arrays[name])
            if array.shape != tuple(shape):
                raise ValueError(f"upload: {name} has shape {array.shape}, the layout's is "
                                 f"{tuple(shape)}")
            part = np.asarray(array, dtype=_NUMPY[dtype])
            out[start:start + part.nbytes] = part.reshape(-1).view(np.uint8)


class Batch:
    """Host arrays sent to the device in one copy (``Packing``): an upload is then one transfer
    instead of one (pageable, synchronous) transfer and one cast per array."""

    def __init__(self):
        self.parts: list[np.ndarray] = []
        self.dtypes: list[torch.dtype] = []

    def add(self, array, dtype: torch.dtype) -> int:
        """Queues ``array`` as ``dtype`` (FLOAT, INDEX or GEOMETRY); returns its slot."""
        self.parts.append(np.array(array, dtype=_NUMPY[dtype], order="C"))  # 0-d stays 0-d
        self.dtypes.append(dtype)
        return len(self.parts) - 1

    def send(self, device: torch.device, pack: bool | None = None) -> list[torch.Tensor]:
        """The queued arrays on ``device``, in the order added, each of its own shape. Packed
        into one copy unless ``pack`` is False; by default not on the CPU, which gets the host
        arrays themselves (the batch made them for it)."""
        if not (device.type != "cpu" if pack is None else pack):
            return [torch.from_numpy(part) for part in self.parts]
        names = [str(slot) for slot in range(len(self.parts))]
        packing = Packing([(name, part.shape, dtype) for name, part, dtype
                           in zip(names, self.parts, self.dtypes)])
        buffer = np.zeros(packing.nbytes, np.uint8)
        packing.pack(dict(zip(names, self.parts)), buffer)
        views = packing.views(torch.from_numpy(buffer).to(device))
        return [views[name] for name in names]


def face_entries(faces) -> dict[str, np.ndarray | torch.Tensor]:
    """The faces' posed tables by name, in the posed buffer's order: FaceTable's per-face
    columns ``faces.*`` (float32 in the buffer; the plane ``n . o`` among them), the float64
    ``faces.*64`` and the faces' float64 ``frame.*`` (origin, u, v, area: for the node centres
    and split areas, ``derive``). ``faces``: FaceArrays, or anything with its attributes
    (``scene_pose`` passes device tensors), (F, 3) or (F,) float64 each."""
    columns = {name: getattr(faces, name) for name in ("origin", "u", "v", "normal", "tangent",
                                                       "bitangent")}
    columns["plane"] = dot(faces.normal, faces.origin)
    columns.update({name: getattr(faces, name) for name in ("albedo", "emission", "box_min",
                                                            "box_max")})
    entries = {f"faces.{name}": value for name, value in columns.items()}
    entries.update({f"faces.{name}64": getattr(faces, name)
                    for name in ("normal", "tangent", "bitangent")})
    entries.update({f"frame.{name}": getattr(faces, name)
                    for name in ("origin", "u", "v", "area")})
    return entries


def posed_arrays(geometry: SceneGeometry) -> dict[str, tuple[np.ndarray, torch.dtype]]:
    """The host part of a scene's posed tables: FaceTable's columns, the faces' float64
    ``frame.*`` (for the node centres) and LightTable, by name: (host array, dtype)."""
    arrays = {name: (a, GEOMETRY if name.endswith("64") or name.startswith("frame.") else FLOAT)
              for name, a in face_entries(geometry.faces).items()}
    point, normal, radiance, area = light_samples(geometry.lights)
    columns, offsets = plane_arrays(geometry)
    origin, u, v = target_arrays(geometry)
    arrays.update({"lights.sample_point": (point, FLOAT), "lights.sample_normal": (normal, FLOAT),
                   "lights.sample_radiance": (radiance, FLOAT),
                   "lights.sample_area": (area, FLOAT), "lights.sample_point64": (point, GEOMETRY),
                   "lights.face_planes": (columns, GEOMETRY),
                   "lights.face_offsets": (offsets, GEOMETRY),
                   "lights.target_origin": (origin, FLOAT), "lights.target_u": (u, FLOAT),
                   "lights.target_v": (v, FLOAT),
                   "lights.light_radiance": (geometry.lights.radiance, FLOAT)})
    return arrays


def node_arrays(geometry: SceneGeometry) -> dict[str, tuple[np.ndarray, torch.dtype]]:
    """The layout's node columns of every TREE node: host array and dtype. ``face``, ``level``,
    ``parent``, ``child0`` and ``half`` are NodeTable's; ``a``, ``b`` ((T, 1) float64) place
    the centre ``origin + a u + b v`` on its face, and ``split_size`` ((T,) float64) is the
    side in face parameters where the node may be split, else 0, so that the split area is
    ``area split_size split_size`` (``derive``)."""
    tree = geometry.tree
    index = np.arange(tree.size, dtype=np.int64)
    face, level, i, j = decode(tree, index)
    t = index - tree.offset[face]
    size = 1.0 / (1 << level).astype(np.float64)
    splittable = level < tree.levels[face]
    parent = np.where(t > 0, tree.offset[face] + (t - 1) // 4, -1)
    child0 = np.where(splittable, tree.offset[face] + 4 * t + 1, -1)
    return {"face": (face, INDEX), "level": (level, INDEX), "parent": (parent, INDEX),
            "child0": (child0, INDEX), "half": (0.5 * size, FLOAT),
            "a": (((i + 0.5) * size)[:, None], GEOMETRY),
            "b": (((j + 0.5) * size)[:, None], GEOMETRY),
            "split_size": (np.where(splittable, size, 0.0), GEOMETRY)}


def level_rows(geometry: SceneGeometry) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per level l = 1..depth: the level-l nodes (int64, face-major, child order) of the faces
    with L_f >= l, and the parent of each row of 4 (int64)."""
    tree = geometry.tree
    nodes, parents = [], []
    for level in range(1, tree.depth + 1):
        faces = np.flatnonzero(tree.levels >= level)
        first, count = level_start(level), 1 << (2 * level)
        local = first + np.arange(count, dtype=np.int64)
        rows = (tree.offset[faces][:, None] + local[None, :]).reshape(-1)
        nodes.append(rows)
        parents.append(tree.offset[faces].repeat(count // 4)
                       + np.tile((local[::4] - 1) // 4, faces.shape[0]))
    return nodes, parents


def _derived_entries(nodes: int) -> list[tuple[str, tuple[int, ...], torch.dtype]]:
    """The posed tables computed on the device (``derive``), after the host's part."""
    return [("nodes.centre64", (nodes, 3), GEOMETRY), ("nodes.centre", (nodes, 3), FLOAT),
            ("nodes.split_area", (nodes,), FLOAT)]


@dataclass(frozen=True)
class Layout:
    """The tables of one TREE layout and configuration on one device, read only (T nodes).

    Attributes:
        nodes: ``node_arrays``' columns by name: face, level, parent, child0 (T,) int64,
            half (T,) float32, a, b (T, 1) and split_size (T,) GEOMETRY.
        level_nodes, level_parents, cosine_weight, omega_bin, tree_offset: TorchScene's.
        posed: where every posed table lies in a scene's posed buffer: the host's part
            (``posed_arrays``) in its first ``sent`` bytes, then ``_derived_entries``.
    """

    nodes: dict[str, torch.Tensor]
    level_nodes: tuple[torch.Tensor, ...]
    level_parents: tuple[torch.Tensor, ...]
    cosine_weight: torch.Tensor
    omega_bin: torch.Tensor
    tree_offset: torch.Tensor
    posed: Packing
    sent: int


def layout_key(geometry: SceneGeometry, device: torch.device) -> tuple:
    """What a Layout depends on: device, TREE layout, configuration and the number of lights
    (the posed buffer's light tables); a plan is keyed by it too (``fast.plan_key``)."""
    return (str(device), geometry.tree.offset.tobytes(), geometry.config, geometry.lights.count)


def build_layout(geometry: SceneGeometry, device: torch.device) -> Layout:
    """The Layout of ``geometry`` on ``device``, its tables sent in one copy (``Batch``)."""
    nodes, parents = level_rows(geometry)
    batch = Batch()
    node = {name: batch.add(a, dtype) for name, (a, dtype) in node_arrays(geometry).items()}
    rows = [batch.add(n, INDEX) for n in nodes]
    row_parents = [batch.add(p, INDEX) for p in parents]
    rest = [batch.add(geometry.bins.cosine_weight, FLOAT),
            batch.add(np.float64(geometry.bins.omega_bin), FLOAT),
            batch.add(geometry.tree.offset, INDEX)]
    sent = batch.send(device)
    host = [(name, np.shape(a), dtype) for name, (a, dtype) in posed_arrays(geometry).items()]
    posed = Packing(host + _derived_entries(geometry.tree.size))
    return Layout({name: sent[k] for name, k in node.items()}, tuple(sent[k] for k in rows),
                  tuple(sent[k] for k in row_parents), *(sent[k] for k in rest),
                  posed=posed, sent=posed.starts[len(host)])


def _send(layout: Layout, geometry: SceneGeometry, buffer: torch.Tensor) -> None:
    """Writes the host's part of the posed tables of ``geometry`` into ``buffer`` ((B,) uint8):
    directly on the CPU, else through pinned memory in one copy that the host does not wait
    for (torch's pinned allocator reuses the staging memory only once the copy is done)."""
    arrays = {name: a for name, (a, _) in posed_arrays(geometry).items()}
    if buffer.device.type == "cpu":
        layout.posed.pack(arrays, buffer.numpy())
        return
    staging = torch.empty(layout.sent, dtype=torch.uint8, pin_memory=True)
    layout.posed.pack(arrays, staging.numpy())
    buffer[:layout.sent].copy_(staging, non_blocking=True)


def derive(layout: Layout, posed: dict[str, torch.Tensor]) -> None:
    """The device's part of the posed tables, in place: the node centres ``origin + a u + b v``
    and split areas ``area split_size split_size`` in float64 (the host's operations in its
    order: the same values), rounded once."""
    face, nodes = layout.nodes["face"], layout.nodes
    origin, u, v, area = (gather(posed[f"frame.{name}"], face)
                          for name in ("origin", "u", "v", "area"))
    centre = origin + nodes["a"] * u + nodes["b"] * v
    posed["nodes.centre64"].copy_(centre)
    posed["nodes.centre"].copy_(centre)
    posed["nodes.split_area"].copy_(area * nodes["split_size"] * nodes["split_size"])


def _table(cls: type, group: str, posed: dict[str, torch.Tensor]):
    """The dataclass ``cls`` (FaceTable, LightTable) of the posed tables ``group.<field>``."""
    return cls(**{name: posed[f"{group}.{name}"] for name in cls.__dataclass_fields__})


def assemble(geometry: SceneGeometry, layout: Layout, buffer: torch.Tensor,
             posed: dict[str, torch.Tensor]) -> TorchScene:
    """The TorchScene of ``layout``'s tables and the posed tables ``posed`` (views of
    ``buffer``, ``Layout.posed``)."""
    nodes = layout.nodes
    node_table = NodeTable(**{name: nodes[name] for name in ("face", "level", "parent",
                                                              "child0", "half")},
                           **{name: posed[f"nodes.{name}"] for name in
                              ("centre", "centre64", "split_area")})
    return TorchScene(geometry=geometry, device=buffer.device, faces=_table(FaceTable, "faces", posed),
                      nodes=node_table, lights=_table(LightTable, "lights", posed),
                      level_nodes=layout.level_nodes, level_parents=layout.level_parents,
                      cosine_weight=layout.cosine_weight, omega_bin=layout.omega_bin,
                      tree_offset=layout.tree_offset,
                      posed=buffer, layout=layout)


class Uploads:
    """The Layouts of the most recent ``MAX_LAYOUTS`` layout keys, and per key up to ``SPARE``
    posed buffers (with their views) of freed scenes, which the next upload of that key fills
    in place. A buffer comes back only when the TorchScene that held it has been freed."""

    MAX_LAYOUTS = 4
    SPARE = 2

    def __init__(self):
        self.layouts: Recent[Layout] = Recent(self.MAX_LAYOUTS)
        self.spare: dict[tuple, list[tuple[torch.Tensor, dict[str, torch.Tensor]]]] = {}

    def upload(self, geometry: SceneGeometry, device: torch.device) -> TorchScene:
        """The TorchScene of ``geometry`` on ``device``: the key's Layout (built on its first
        upload), and the posed tables in a spare buffer of the key, else a new one.

        Raises:
            ValueError: a posed table's shape is not the layout's.
        """
        scene = self.take(geometry, device)
        _send(scene.layout, geometry, scene.posed)
        derive(scene.layout, scene.layout.posed.views(scene.posed))
        return scene

    def take(self, geometry: SceneGeometry, device: torch.device) -> TorchScene:
        """A TorchScene of ``geometry``'s layout on ``device`` whose posed tables are yet to be
        written: a spare buffer of the key, else a new one; it comes back once the scene is
        freed."""
        key = layout_key(geometry, device)
        layout = self.layouts.take(key, lambda: build_layout(geometry, device))
        spares = self.spare.get(key)
        if spares:
            buffer, posed = spares.pop()
        else:
            buffer = torch.empty(layout.posed.nbytes, dtype=torch.uint8, device=device)
            posed = layout.posed.views(buffer)
        scene = assemble(geometry, layout, buffer, posed)
        weakref.finalize(scene, self._give_back, key, buffer, posed).atexit = False
        return scene

    def _give_back(self, key: tuple, buffer: torch.Tensor,
                   posed: dict[str, torch.Tensor]) -> None:
        spares = self.spare.setdefault(key, [])
        if len(spares) < self.SPARE:
            spares.append((buffer, posed))


def upload(geometry: SceneGeometry, device: torch.device,
           uploads: Uploads | None = None) -> TorchScene:
    """``uploads.upload(geometry, device)``; with no ``uploads``, a scene of its own tables."""
    return (uploads or Uploads()).upload(geometry, device)


def owned(scene: TorchScene) -> TorchScene:
    """``scene`` with a posed buffer of its own (a copy) and the shared layout tables: what a
    plan records on and refreshes before each replay (``refresh``)."""
    buffer = scene.posed.clone()
    return assemble(scene.geometry, scene.layout, buffer, scene.layout.posed.views(buffer))


def refresh(own: TorchScene, new: TorchScene) -> None:
    """Copies the posed tables of ``new`` into ``own`` (one device copy), scenes of one layout.

    Raises:
        ValueError: the two scenes' layouts differ.
    """
    if own.posed.shape != new.posed.shape:
        raise ValueError(f"refresh: posed buffers of {own.posed.shape[0]} and "
                         f"{new.posed.shape[0]} bytes (scenes of different layouts)")
    own.posed.copy_(new.posed)
