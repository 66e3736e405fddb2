"""Link refinement and the compact tree in torch (ALGORITHM.md section 4): oracle, scan,
refine, mark used patches, compute topology, push-down.

Every stage is a handful of whole-array tensor operations; the only loops run over refinement
rounds (in the framework) and tree levels (mark used patches). Host reads: the scan's two
totals once per round, NP once in compute_topology, the output length once per push-down.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from backends.torch.scene import INDEX, TorchScene, constant, gather
from framework.core.stages import ScanResult

CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER, SPLIT_BOTH = 0, 1, 2, 3, 4
# Per decision code: child count, and how a child's rank within its parent picks the sender
# child (q_s = (rank >> SHIFT_S) & MASK_S) and the receiver child (q_r = rank & MASK_R);
# 16 children are s-children major.
CHILD_COUNT = (0, 0, 4, 4, 16)
SHIFT_S = (0, 0, 0, 0, 2)
MASK_S = (0, 0, 3, 0, 3)
MASK_R = (0, 0, 0, 3, 3)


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
class Decisions:
    """Oracle output per queued link, N links on the scene's device.

    Attributes:
        decision: (N,) int64 code CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER or SPLIT_BOTH.
        count: (N,) int64 child count (0, 4 or 16).
    """

    decision: torch.Tensor
    count: torch.Tensor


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


def _table(values: tuple[int, ...], device: torch.device) -> torch.Tensor:
    return constant(values, INDEX, device)


def dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise dot product over the last axis of two (..., 3) float32 tensors."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def initial_links(scene: TorchScene) -> Links:
    """All ordered pairs of distinct faces as root links, (F (F - 1),) int64 each."""
    return Links.of(scene.initial_sender, scene.initial_receiver)


def _solid_angle(area: torch.Tensor, normal: torch.Tensor, d_hat: torch.Tensor,
                 dist2: torch.Tensor) -> torch.Tensor:
    """``A |n . d^| / |d|^2`` (N,) float32, +inf where the centres coincide."""
    w = area * dot(normal, d_hat).abs() / dist2
    return torch.where(dist2 > 0, w, torch.inf)


def _culled(scene: TorchScene, s: torch.Tensor, r: torch.Tensor, fs: torch.Tensor,
            fr: torch.Tensor, c_s: torch.Tensor, c_r: torch.Tensor) -> torch.Tensor:
    """Oracle steps 1-2: (N,) bool, the highest corner heights against ``eps``."""
    faces, nodes, eps = scene.faces, scene.nodes, scene.eps
    n_s, n_r = gather(faces.normal, fs), gather(faces.normal, fr)
    pair = fs * scene.num_faces + fr
    pair_t = fr * scene.num_faces + fs
    spread_s = gather(nodes.half, s) * gather(faces.extent, pair)
    h_s_max = dot(n_r, c_s) - gather(faces.plane, fr) + spread_s
    h_r_mid = dot(n_s, c_r) - gather(faces.plane, fs)
    h_r_spread = gather(nodes.half, r) * gather(faces.extent, pair_t)
    cull = h_s_max <= eps
    if scene.method == "ar":
        return cull | (h_r_mid.abs() + h_r_spread <= eps)
    return cull | (h_r_mid + h_r_spread <= eps)


def oracle(scene: TorchScene, queue: Links) -> Decisions:
    """Decision and child count per queued link (ALGORITHM.md 4, Oracle).

    Args:
        queue: N links (one chunk).
    Returns:
        Decisions, (N,) int64 each.
    """
    nodes, faces = scene.nodes, scene.faces
    s, r = queue.sender, queue.receiver
    fs, fr = gather(nodes.face, s), gather(nodes.face, r)
    c_s, c_r = gather(nodes.centre, s), gather(nodes.centre, r)
    cull = _culled(scene, s, r, fs, fr, c_s, c_r)
    d = c_s - c_r
    dist2 = dot(d, d)
    d_hat = d / dist2.sqrt().unsqueeze(1)
    omega = scene.omega_bin
    area_s, area_r = gather(nodes.split_area, s), gather(nodes.split_area, r)
    split_s = (_solid_angle(area_s, gather(faces.normal, fs), d_hat, dist2) > omega) & (area_s > 0)
    split_r = (_solid_angle(area_r, gather(faces.normal, fr), d_hat, dist2) > omega) & (area_r > 0)
    decision = FINAL + split_s.to(INDEX) + 2 * split_r.to(INDEX)
    decision = torch.where(cull, CULL, decision)
    return Decisions(decision=decision, count=gather(_table(CHILD_COUNT, scene.device), decision))


def scan(decisions: Decisions) -> ScanResult:
    """Exclusive scans (torch.cumsum) of the child counts and FINAL flags.

    Returns:
        ScanResult with offsets ((N,) int64 child offsets, (N,) int64 final offsets) and the
        two totals, read to the host in one transfer.
    """
    final = (decisions.decision == FINAL).to(INDEX)
    child_end = torch.cumsum(decisions.count, 0)
    final_end = torch.cumsum(final, 0)
    if child_end.shape[0] == 0:
        return ScanResult(offsets=(child_end, final_end), num_children=0, num_final=0)
    num_children, num_final = torch.stack([child_end[-1], final_end[-1]]).tolist()
    return ScanResult(offsets=(child_end - decisions.count, final_end - final),
                      num_children=int(num_children), num_final=int(num_final))


def _children_of(scene: TorchScene, queue: Links, decisions: Decisions, child_offset: torch.Tensor,
                 num_children: int) -> Links:
    """The children of every split link, written at its offset (16: s-children major)."""
    device, decision = scene.device, decisions.decision
    s, r = queue.sender, queue.receiver
    splits_s = (decision == SPLIT_SENDER) | (decision == SPLIT_BOTH)
    splits_r = (decision == SPLIT_RECEIVER) | (decision == SPLIT_BOTH)
    s_base = torch.where(splits_s, gather(scene.nodes.child0, s), s)
    r_base = torch.where(splits_r, gather(scene.nodes.child0, r), r)
    parent = torch.repeat_interleave(torch.arange(decision.shape[0], device=device),
                                     decisions.count, output_size=num_children)
    rank = torch.arange(num_children, device=device) - gather(child_offset, parent)
    code = gather(decision, parent)
    q_s = (rank >> gather(_table(SHIFT_S, device), code)) & gather(_table(MASK_S, device), code)
    q_r = rank & gather(_table(MASK_R, device), code)
    return Links.of(gather(s_base, parent) + q_s, gather(r_base, parent) + q_r)


def _finals_of(queue: Links, decisions: Decisions, final_offset: torch.Tensor,
               num_final: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The FINAL links of the queue, (num_final,) int64 each, scattered to their offsets
    (the other links go to one spare slot past the end, so no compaction needs a host read)."""
    final = decisions.decision == FINAL
    slot = torch.where(final, final_offset, num_final)
    out = torch.empty((2, num_final + 1), dtype=INDEX, device=final.device)
    out[0].index_copy_(0, slot, queue.sender)
    out[1].index_copy_(0, slot, queue.receiver)
    return out[0, :num_final], out[1, :num_final]


def refine(scene: TorchScene, queue: Links, decisions: Decisions, scanned: ScanResult,
           links: Links | None) -> tuple[Links, Links]:
    """Children of split links (the next queue) and FINAL links appended to ``links``.

    Returns:
        (next queue of scanned.num_children links, final links so far); in the last round
        (no children) the final list is joined into one chunk.
    """
    child_offset, final_offset = scanned.offsets
    children = _children_of(scene, queue, decisions, child_offset, scanned.num_children)
    sender, receiver = _finals_of(queue, decisions, final_offset, scanned.num_final)
    links = Links.of(sender, receiver) if links is None else links.extended(sender, receiver)
    return children, (links.joined() if scanned.num_children == 0 else links)


def mark_used_patches(scene: TorchScene, links: Links) -> torch.Tensor:
    """TREE marks: linked patches, closed over ancestors and siblings.

    One pass from the deepest level up: a row of 4 siblings is marked wholly if any of them is,
    and then marks its parent, which the next level's pass closes over its own siblings.

    Returns:
        (T,) bool marks on the scene's device.
    """
    marks = torch.zeros(scene.geometry.tree.size, dtype=torch.bool, device=scene.device)
    for chunk in links.senders + links.receivers:
        marks.index_fill_(0, chunk, True)
    for nodes, parents in zip(reversed(scene.level_nodes), reversed(scene.level_parents)):
        row = gather(marks, nodes).view(-1, 4).any(dim=1)
        marks.index_copy_(0, nodes, row.repeat_interleave(4))
        marks.index_copy_(0, parents, gather(marks, parents) | row)
    return marks


def compute_topology(scene: TorchScene, marks: torch.Tensor) -> Tree:
    """Compact indices by an exclusive scan of the marks in TREE order, and per compact patch its
    key, level, parent and first child (one host read: NP, through nonzero)."""
    nodes = scene.nodes
    compact = torch.cumsum(marks, 0, dtype=INDEX) - 1
    compact = torch.where(marks, compact, -1)
    key = torch.nonzero(marks).squeeze(1)
    parent, child0 = gather(nodes.parent, key), gather(nodes.child0, key)
    parent = torch.where(parent >= 0, gather(compact, parent.clamp(min=0)), -1)
    first_child = torch.where(child0 >= 0, gather(compact, child0.clamp(min=0)), -1)
    return Tree(compact=compact, key=key, level=gather(nodes.level, key), parent=parent,
                first_child=first_child, num_patches=int(key.shape[0]))


def push_down(scene: TorchScene, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them, same
    sender (one host read: the new length)."""
    sender, receiver = links.sender, links.receiver
    first = gather(tree.first_child, gather(tree.compact, receiver))
    repeats = torch.where(first >= 0, 4, 1)
    end = torch.cumsum(repeats, 0)
    total = int(end[-1]) if end.shape[0] else 0
    parent = torch.repeat_interleave(torch.arange(sender.shape[0], device=scene.device), repeats,
                                     output_size=total)
    rank = torch.arange(total, device=scene.device) - gather(end - repeats, parent)
    first = gather(first, parent)
    pushed = gather(tree.key, (first + rank).clamp(min=0))
    receiver = torch.where(first >= 0, pushed, gather(receiver, parent))
    return Links.of(gather(sender, parent), receiver)
