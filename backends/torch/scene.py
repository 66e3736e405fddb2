"""The uploaded scene (per-face, per-TREE-node and light tables as torch tensors), the root
links, and the containers the stages pass on: links, compact tree, recoded links.

Patch geometry follows from a TREE index alone (ALGORITHM.md section 2); on the device it is
looked up from node tables instead of being decoded per link in every round. ``upload`` builds
them: the tables of a TREE layout once, the posed ones (faces, lights, node centres) per scene.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch

from framework.toolkit import SceneGeometry, num_root_pairs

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
            oracle makes each link's plane tolerance (``patch_faces.pair_eps``).
        normal64, tangent64, bitangent64: (F, 3) the frame in GEOMETRY (the bin search's
            kind and bins, in float64 as the reference's).

    Nothing is kept per face pair: what the oracle and recode need of a link's two faces (the
    tolerance, the corner spread ``|n_r . u_s| + |n_r . v_s|``, the sender's sides in the
    receiver's frame) is computed per link from these (F, 3) rows (``patch_faces``), so memory
    follows the links and not F^2.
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
    normal64: torch.Tensor
    tangent64: torch.Tensor
    bitangent64: torch.Tensor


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
class LightTable:
    """What direct light and render read of the lights and faces, on the scene's device, made by
    ``upload`` from the host's float64 geometry (rounded once), S = 16 NLt light samples.

    Attributes:
        sample_point, sample_normal, sample_radiance: (S, 3) float32 sample centres of every
            light (``framework.core.geometry.light_samples``), light-major, their light's normal and
            radiance.
        sample_area: (S,) float32 dA of each sample.
        sample_point64: (S, 3) GEOMETRY the sample centres, ends of the shadow segments.
        face_planes: (3F, 3) GEOMETRY the rows n, A, B of every face (its transpose is the
            shadow test's projection), and
        face_offsets: (3F,) GEOMETRY o . n, o . A, o . B (``light_direct.plane_arrays``).
        target_origin, target_u, target_v: (F + NLt, 3) float32 the faces followed by the
            lights, the parallelograms render's rays hit (``render.target_arrays``).
        light_radiance: (NLt, 3) float32.
    """

    sample_point: torch.Tensor
    sample_normal: torch.Tensor
    sample_radiance: torch.Tensor
    sample_area: torch.Tensor
    sample_point64: torch.Tensor
    face_planes: torch.Tensor
    face_offsets: torch.Tensor
    target_origin: torch.Tensor
    target_u: torch.Tensor
    target_v: torch.Tensor
    light_radiance: torch.Tensor


@dataclass(frozen=True)
class TorchScene:
    """Everything the stages read, on one device.

    The tables of the TREE layout (node face, level, parent, child 0, half size, level rows,
    bins, ``tree_offset``) are shared, read only, by every scene of the layout;
    the posed ones (faces, lights, node centres and split areas) are views of ``posed``.

    Attributes:
        geometry: the host SceneGeometry this was built from.
        device: the torch device.
        faces: FaceTable.
        nodes: NodeTable.
        lights: LightTable.
        level_nodes: per level l >= 1 of the deepest face, (n_l,) int64 global TREE indices of
            the level-l nodes of every face with L_f >= l, face-major and in child order, so
            that rows of 4 are the children of one parent.
        level_parents: per level l >= 1, (n_l / 4,) int64 the parent of each such row.
        cosine_weight: (n/2,) float32 C_fb.
        omega_bin: () float32 Omega_bin, a tensor rather than a Python float so that a
            compiled oracle takes it as an input.
        tree_offset: (F + 1,) int64 the first TREE index of every face, then T.
        posed: (B,) uint8 the buffer every posed table is a view of (one copy refreshes a
            scene of the same layout from another, ``scene_upload.refresh``).
        layout: the ``scene_upload.Layout`` the scene was built on.
    """

    geometry: SceneGeometry
    device: torch.device
    faces: FaceTable
    nodes: NodeTable
    lights: LightTable
    level_nodes: tuple[torch.Tensor, ...]
    level_parents: tuple[torch.Tensor, ...]
    cosine_weight: torch.Tensor
    omega_bin: torch.Tensor
    tree_offset: torch.Tensor
    posed: torch.Tensor = field(compare=False, repr=False)
    layout: Any = field(compare=False, repr=False)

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


def whole(tensor: torch.Tensor) -> torch.Tensor:
    """The 1-D contiguous ``tensor`` extended to the end of its storage: a cut ``t[:n]`` of a
    buffer becomes the buffer from the cut's start, whose address and shape stay the same
    while ``n`` changes (what a graph's key may hold)."""
    if tensor.dim() != 1 or tensor.stride(0) != 1:
        raise ValueError(f"whole: got shape {tuple(tensor.shape)}, stride {tensor.stride()}, "
                         "expected a contiguous 1-D tensor")
    length = tensor.untyped_storage().nbytes() // tensor.element_size() - tensor.storage_offset()
    return tensor.as_strided((length,), (1,))


@dataclass(frozen=True)
class Tree:
    """The compact tree on the scene's device (NP patches, T TREE nodes).

    Attributes:
        compact: (T,) int64 compact index of each TREE node, -1 where unused.
        key, level, parent, first_child: (NP,) int64, as in framework.core.outputs.CompactTree.
        num_patches: NP (host int).
        walk_sizes: the leaves, then the inner patches of every level from the roots down to
            the deepest level that has any (host ints, ``light.walk_counts``), where the
            tree's maker read them with its counts (a planned link creation); None otherwise.
        planned: where a planned link creation's tree was cut from (None otherwise).
    """

    compact: torch.Tensor
    key: torch.Tensor
    level: torch.Tensor
    parent: torch.Tensor
    first_child: torch.Tensor
    num_patches: int
    walk_sizes: tuple[int, ...] | None = None
    planned: PlannedTree | None = None


@dataclass(frozen=True)
class PlannedTree:
    """The buffers a planned link creation's compact tree lives in, valid until the plan's next
    replay: what ``light_walk.fill_planned`` makes a tree walk from on the device.

    Attributes:
        key, level, first_child: (P,) int64, every slot of the plan's tree (P its patch
            capacity; slots past NP hold node 0's entry).
        status: the plan's int64 status words on the device: ``ReplayStatus``'s (NP among
            them), then the walk's counts (``light.walk_counts``: the leaves, then the inner
            patches of each level 0..depth - 1).
    """

    key: torch.Tensor
    level: torch.Tensor
    first_child: torch.Tensor
    status: torch.Tensor


@dataclass(frozen=True)
class Recoded:
    """Recoded links on the scene's device, NL links.

    Attributes:
        src, dst: (NL,) int64 sender and receiver bins.
        kind: (NL,) int8 RADIANCE or ANTIRADIANCE.
        weight, dist: (NL,) float32.
        dist2: (NL,) float32 squared distance.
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
            slots past ``count`` hold placeholders (valid bins and real weights eagerly; bin
            0, weight 0 and distance +inf from the Triton kernel, which skips them).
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


@functools.cache
def constant(values: tuple, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A small constant table on ``device``, made once (a fresh host-to-device copy per call
    would sit in every kernel's stream on CUDA) and kept for the process: the CUDA graphs of
    the bounce and render read it by address, so it must never be freed. The callers pass a
    handful of fixed tuples. Callers must not modify it."""
    return torch.tensor(values, dtype=dtype, device=device)


def initial_links(scene: TorchScene) -> Links:
    """Every ordered pair of distinct faces as a root link, before the face-level cull: what
    the root oracle decides, (F (F - 1),) int64 each. The backend's stage of that name is
    ``scene_roots.initial_links``, the pairs it does not cull."""
    return root_candidates(scene, 0, num_root_pairs(scene.num_faces))


def root_candidates(scene: TorchScene, start: int, count: int) -> Links:
    """Pairs ``start .. start + count - 1`` as root links (``framework.flow.roots``: sender
    face p // (F - 1), receiver face p % (F - 1), plus one from the sender on), before the
    face-level cull; made on the device from ``tree_offset``, (count,) int64 each."""
    pair = torch.arange(start, start + count, dtype=INDEX, device=scene.device)
    others = max(scene.num_faces - 1, 1)
    sender, receiver = pair // others, pair % others
    receiver = receiver + (receiver >= sender).to(INDEX)
    return Links.of(gather(scene.tree_offset, sender), gather(scene.tree_offset, receiver))


def host_array(tensor: torch.Tensor, dtype: type) -> np.ndarray:
    """A host copy of ``tensor`` as a NumPy array of ``dtype`` (synchronises on CUDA)."""
    return tensor.detach().cpu().numpy().astype(dtype, copy=True)
