"""The uploaded scene (per-face, per-face-pair and per-TREE-node tables as torch tensors), the
root links, and the containers the stages pass on: links, compact tree, recoded links.

Patch geometry follows from a TREE index alone (ALGORITHM.md section 2); on the device it is
looked up from node tables built once per upload instead of being decoded per link in every
round. The tables are computed in float64 on the host and rounded to float32 once, so patch
centres carry one rounding instead of the several of an on-device float32 evaluation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch

from framework.core.geometry import EPS_RELATIVE_TO_DIAGONAL, SceneGeometry, level_start
from framework.core.treeindex import decode

FLOAT = torch.float32
INDEX = torch.int64
# The bin search's centre offsets d = c_s - c_r, directions and kinds: float32 centres of a
# large scene (20-24 random faces) put links across a sector or band boundary, and receivers
# almost in the sender's plane on the wrong side of it (23 of 162k bins, 6 kinds, against the
# reference); from float64 centres every bin and kind matches.
GEOMETRY = torch.float64


@dataclass(frozen=True)
class FaceTable:
    """Per-face arrays, F faces, float32 on the scene's device.

    Attributes:
        origin, u, v: (F, 3) parallelogram ``origin + a u + b v``.
        normal, tangent, bitangent: (F, 3) the local frame (t, b, n).
        plane: (F,) ``n . origin``, the offset of the face's plane.
        albedo, emission: (F, 3) linear RGB.
        box_min, box_max: (F, 3) the axis-aligned bounding box of each face, from which the
            oracle's tolerances (``eps``) are made.
        extent: (F * F,) for the pair ``p = f_s * F + f_r``: ``|n_r . u_s| + |n_r . v_s|``, so
            that the highest corner of a sender patch of half-size h above the receiver's plane
            is ``n_r . c_s - plane_r + h extent[p]``.
        u_in_receiver, v_in_receiver: (F * F, 3) for the pair p: u_s and v_s in the receiver's
            frame (t_r, b_r, n_r).
        eps: (F * F,) for the pair p: the oracle's plane tolerance, 1e-5 times the diagonal of
            the bounding box of both faces (ALGORITHM.md 4), from box_min and box_max.
        normal64: (F, 3) the normal in GEOMETRY (the bin search's kind).
        pair_sides: (F * F, 6) u_in_receiver, v_in_receiver side by side, so that recode
            takes both in one gather (on the CPU, one (N, 6) gather costs what one (N, 3)
            gather does).
    """

    origin: torch.Tensor
    u: torch.Tensor
    v: torch.Tensor
    normal: torch.Tensor
    tangent: torch.Tensor
    bitangent: torch.Tensor
    plane: torch.Tensor
    albedo: torch.Tensor
    emission: torch.Tensor
    box_min: torch.Tensor
    box_max: torch.Tensor
    extent: torch.Tensor
    u_in_receiver: torch.Tensor
    v_in_receiver: torch.Tensor
    eps: torch.Tensor
    pair_sides: torch.Tensor
    normal64: torch.Tensor


@dataclass(frozen=True)
class NodeTable:
    """Per-TREE-node arrays, T nodes, on the scene's device.

    Attributes:
        face: (T,) int64 face of the node.
        level: (T,) int64 level l.
        parent: (T,) int64 global TREE index of the parent, -1 for roots.
        child0: (T,) int64 global TREE index of child 0, -1 at level L_f.
        centre: (T, 3) float32 patch centre.
        centre64: (T, 3) the same in GEOMETRY (the bin search's).
        half: (T,) float32 half the patch's side in face parameters, ``0.5 / 2^l``.
        split_area: (T,) float32 patch area where the patch may be split (level < L_f), else 0,
            so that the oracle's split test ``w > Omega_bin`` fails for unsplittable patches.
    """

    face: torch.Tensor
    level: torch.Tensor
    parent: torch.Tensor
    child0: torch.Tensor
    centre: torch.Tensor
    centre64: torch.Tensor
    half: torch.Tensor
    split_area: torch.Tensor


@dataclass(frozen=True)
class TorchScene:
    """Everything the stages read, on one device.

    Attributes:
        geometry: the host SceneGeometry this was built from.
        device: the torch device.
        faces: FaceTable.
        nodes: NodeTable.
        level_nodes: per level l >= 1 of the deepest face, (n_l,) int64 global TREE indices of
            the level-l nodes of every face with L_f >= l, face-major and in child order, so
            that rows of 4 are the children of one parent.
        level_parents: per level l >= 1, (n_l / 4,) int64 the parent of each such row.
        cosine_weight: (n/2,) float32 C_fb.
        omega_bin: () float32 Omega_bin, a tensor rather than a Python float so that a
            compiled oracle takes it as an input.
        initial_sender, initial_receiver: (F (F - 1),) int64 root links.
    """

    geometry: SceneGeometry
    device: torch.device
    faces: FaceTable
    nodes: NodeTable
    level_nodes: tuple[torch.Tensor, ...]
    level_parents: tuple[torch.Tensor, ...]
    cosine_weight: torch.Tensor
    omega_bin: torch.Tensor
    initial_sender: torch.Tensor
    initial_receiver: torch.Tensor

    @property
    def num_faces(self) -> int:
        return self.geometry.faces.count

    @property
    def method(self) -> str:
        return self.geometry.config.method

    @property
    def front_bins(self) -> int:
        return self.geometry.config.front_bins


@dataclass(frozen=True)
class Links:
    """A queue or list of links as global TREE indices, int64 on the scene's device.

    The final list grows by one chunk per refinement round; ``sender``/``receiver`` join the
    chunks (refine joins them once, in the last round).

    Attributes:
        senders, receivers: tuples of (N_c,) int64 chunks, N = sum of the N_c.
    """

    senders: tuple[torch.Tensor, ...]
    receivers: tuple[torch.Tensor, ...]

    @classmethod
    def of(cls, sender: torch.Tensor, receiver: torch.Tensor) -> Links:
        return cls((sender,), (receiver,))

    def __len__(self) -> int:
        return sum(int(c.shape[0]) for c in self.senders)

    @property
    def sender(self) -> torch.Tensor:
        """(N,) int64 sender TREE indices."""
        return self.senders[0] if len(self.senders) == 1 else torch.cat(self.senders)

    @property
    def receiver(self) -> torch.Tensor:
        """(N,) int64 receiver TREE indices."""
        return self.receivers[0] if len(self.receivers) == 1 else torch.cat(self.receivers)

    def joined(self) -> Links:
        return Links.of(self.sender, self.receiver)

    def extended(self, sender: torch.Tensor, receiver: torch.Tensor) -> Links:
        return Links(self.senders + (sender,), self.receivers + (receiver,))


@dataclass(frozen=True)
class Tree:
    """The compact tree on the scene's device (NP patches, T TREE nodes).

    Attributes:
        compact: (T,) int64 compact index of each TREE node, -1 where unused.
        key, level, parent, first_child: (NP,) int64, as in framework.core.outputs.CompactTree.
        num_patches: NP (host int).
    """

    compact: torch.Tensor
    key: torch.Tensor
    level: torch.Tensor
    parent: torch.Tensor
    first_child: torch.Tensor
    num_patches: int


@dataclass(frozen=True)
class Recoded:
    """Recoded links on the scene's device, NL links.

    Attributes:
        src, dst: (NL,) int64 sender and receiver bins.
        kind: (NL,) int8 RADIANCE or ANTIRADIANCE.
        weight, dist: (NL,) float32.
        dist2: (NL,) float32 squared distance, the exact ordering key of the IV reduction.
        sender: (NL,) int64 compact index of the sender (the IV tie rule).
        planned: where a planned link creation's links were cut from (None otherwise).
    """

    COLUMNS: ClassVar[tuple[str, ...]] = ("src", "dst", "kind", "weight", "dist", "dist2",
                                          "sender")

    src: torch.Tensor
    dst: torch.Tensor
    kind: torch.Tensor
    weight: torch.Tensor
    dist: torch.Tensor
    dist2: torch.Tensor
    sender: torch.Tensor
    planned: PlannedSlots | None = field(default=None, compare=False, repr=False)

    def take(self, index: torch.Tensor) -> Recoded:
        """The links at ``index`` ((M,) int64)."""
        return Recoded(*(gather(getattr(self, name), index) for name in self.COLUMNS))


@dataclass(frozen=True)
class PlannedSlots:
    """The buffers a planned link creation's result lives in, valid until the plan's next
    replay: what a bounce needs to run on the same tensors every frame.

    Attributes:
        scene: the plan's own copy of the scene (its face table refreshed before every replay).
        recoded: every slot of the recoded links, (S,) per column, S the plan's link slots;
            slots past ``count`` hold placeholders (valid bins, real weights).
        count: 0-dim int64, the recoded links on the device.
    """

    scene: TorchScene
    recoded: Recoded
    count: torch.Tensor


def gather(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Rows ``table[index]`` for a (N,) int64 index. On the CPU, ``index_select`` is 3 to 10
    times faster than advanced indexing for a 1-D table, and ``embedding`` twice as fast again
    for the rows of a 2-D one (0.46 ms against 1.0 ms per million (N, 3) float32 rows, one
    thread); both copy the same values."""
    if table.dim() == 2:
        return torch.nn.functional.embedding(index, table)
    return torch.index_select(table, 0, index)


def slots_below(capacity: int, count: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(capacity,) bool: the slots below ``count`` (0-dim int64), as a planned launch of
    ``capacity`` slots tells its real items from its padding."""
    return torch.arange(capacity, device=device) < count


@functools.lru_cache(maxsize=64)
def constant(values: tuple, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A small constant table on ``device``, made once (a fresh host-to-device copy per call
    would sit in every kernel's stream on CUDA). Callers must not modify it."""
    return torch.tensor(values, dtype=dtype, device=device)


_NUMPY = {FLOAT: np.float32, INDEX: np.int64, GEOMETRY: np.float64}
_ALIGN = 8   # bytes: every part of a batch starts at a multiple of the widest element


class Batch:
    """Host arrays sent to the device in one copy: each is rounded to its dtype on the host
    (NumPy rounds float64 to float32 to nearest even, as torch does) and packed into one byte
    buffer; ``send`` copies it once and returns views of the device copy. An upload is then
    one transfer instead of one (pageable, synchronous) transfer and one cast per array."""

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
        starts, total = [], 0
        for part in self.parts:
            starts.append(total)
            total += -(-part.nbytes // _ALIGN) * _ALIGN
        buffer = np.zeros(max(total, _ALIGN), np.uint8)
        for start, part in zip(starts, self.parts):
            buffer[start:start + part.nbytes] = part.reshape(-1).view(np.uint8)
        sent = torch.from_numpy(buffer).to(device)
        return [sent[start:start + part.nbytes].view(dtype).view(part.shape)
                for start, part, dtype in zip(starts, self.parts, self.dtypes)]


def face_arrays(geometry: SceneGeometry) -> dict[str, np.ndarray]:
    """The float32 columns of FaceTable as float64 host arrays, by field name."""
    f = geometry.faces
    along_u = np.abs(f.normal @ f.u.T).T   # [s, r] = |n_r . u_s|
    along_v = np.abs(f.normal @ f.v.T).T
    plane = np.einsum("fi,fi->f", f.normal, f.origin)
    frame = np.stack([f.tangent, f.bitangent, f.normal], axis=1)      # (F, 3 axes, 3)
    u_in = np.einsum("rai,si->sra", frame, f.u).reshape(-1, 3)
    v_in = np.einsum("rai,si->sra", frame, f.v).reshape(-1, 3)
    return {"origin": f.origin, "u": f.u, "v": f.v, "normal": f.normal, "tangent": f.tangent,
            "bitangent": f.bitangent, "plane": plane, "albedo": f.albedo,
            "emission": f.emission, "box_min": f.box_min, "box_max": f.box_max,
            "extent": (along_u + along_v).reshape(-1), "u_in_receiver": u_in,
            "v_in_receiver": v_in}


def face_table(tables: dict[str, torch.Tensor]) -> FaceTable:
    """FaceTable from ``face_arrays`` on the device (float32) and ``normal64`` (GEOMETRY)."""
    tables = dict(tables)
    tables["eps"] = pair_eps(tables["box_min"], tables["box_max"])
    tables["pair_sides"] = torch.cat([tables["u_in_receiver"], tables["v_in_receiver"]], 1)
    return FaceTable(**tables)


def pair_eps(box_min: torch.Tensor, box_max: torch.Tensor) -> torch.Tensor:
    """The plane tolerance of every face pair, (F * F,) float32 (``FaceTable.eps``), from the
    faces' (F, 3) float32 bounding boxes; the same float32 operations as per link, once."""
    low = torch.minimum(box_min.unsqueeze(1), box_min.unsqueeze(0)).reshape(-1, 3)
    high = torch.maximum(box_max.unsqueeze(1), box_max.unsqueeze(0)).reshape(-1, 3)
    return EPS_RELATIVE_TO_DIAGONAL * torch.linalg.vector_norm(high - low, dim=1)


def node_arrays(geometry: SceneGeometry) -> dict[str, tuple[np.ndarray, torch.dtype]]:
    """Every NodeTable column of every TREE node of ``geometry``: host array and dtype."""
    tree, faces = geometry.tree, geometry.faces
    index = np.arange(tree.size, dtype=np.int64)
    face, level, i, j = decode(tree, index)
    t = index - tree.offset[face]
    size = 1.0 / (1 << level).astype(np.float64)
    a, b = ((i + 0.5) * size)[:, None], ((j + 0.5) * size)[:, None]
    centre = faces.origin[face] + a * faces.u[face] + b * faces.v[face]
    splittable = level < tree.levels[face]
    parent = np.where(t > 0, tree.offset[face] + (t - 1) // 4, -1)
    child0 = np.where(splittable, tree.offset[face] + 4 * t + 1, -1)
    area = faces.area[face] * size * size
    return {"face": (face, INDEX), "level": (level, INDEX), "parent": (parent, INDEX),
            "child0": (child0, INDEX), "centre": (centre, FLOAT), "centre64": (centre, GEOMETRY),
            "half": (0.5 * size, FLOAT), "split_area": (np.where(splittable, area, 0.0), FLOAT)}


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


def upload(geometry: SceneGeometry, device: torch.device) -> TorchScene:
    """Builds the TorchScene of ``geometry`` on ``device``: every table computed on the host
    and sent in one copy (``Batch``)."""
    nodes, parents = level_rows(geometry)
    sender, receiver = geometry.initial_links
    batch = Batch()
    faces = {name: batch.add(a, FLOAT) for name, a in face_arrays(geometry).items()}
    faces["normal64"] = batch.add(geometry.faces.normal, GEOMETRY)
    node = {name: batch.add(a, dtype) for name, (a, dtype) in node_arrays(geometry).items()}
    rows = [batch.add(n, INDEX) for n in nodes]
    row_parents = [batch.add(p, INDEX) for p in parents]
    rest = [batch.add(geometry.bins.cosine_weight, FLOAT),
            batch.add(np.float64(geometry.bins.omega_bin), FLOAT),
            batch.add(sender, INDEX), batch.add(receiver, INDEX)]
    sent = batch.send(device)
    cosine, omega, first_sender, first_receiver = (sent[k] for k in rest)
    return TorchScene(
        geometry=geometry, device=device,
        faces=face_table({name: sent[k] for name, k in faces.items()}),
        nodes=NodeTable(**{name: sent[k] for name, k in node.items()}),
        level_nodes=tuple(sent[k] for k in rows),
        level_parents=tuple(sent[k] for k in row_parents),
        cosine_weight=cosine, omega_bin=omega,
        initial_sender=first_sender, initial_receiver=first_receiver)


def initial_links(scene: TorchScene) -> Links:
    """All ordered pairs of distinct faces as root links, (F (F - 1),) int64 each."""
    return Links.of(scene.initial_sender, scene.initial_receiver)


def host_array(tensor: torch.Tensor, dtype: type) -> np.ndarray:
    """A host copy of ``tensor`` as a NumPy array of ``dtype`` (synchronises on CUDA)."""
    return tensor.detach().cpu().numpy().astype(dtype, copy=True)
