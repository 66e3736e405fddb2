"""Link refinement in torch (ALGORITHM.md section 4): oracle, scan, refine; link counts and host
copies of link lists.

Every stage is a handful of whole-array tensor operations; the only loop runs over refinement
rounds (in the framework). Host reads: the scan's two totals once per round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from backends.torch import kernels
from backends.torch.kernels.refine import oracle_kernel
from backends.torch.patch import dot
from backends.torch.scene import (INDEX, Links, Recoded, TorchScene, constant, gather,
                                  host_array, slots_below)
from framework.toolkit import EPS_RELATIVE_TO_DIAGONAL, LinkSet, ScanResult

CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER, SPLIT_BOTH = 0, 1, 2, 3, 4
# Per decision code: child count, and how a child's rank within its parent picks the sender
# child (q_s = (rank >> SHIFT_S) & MASK_S) and the receiver child (q_r = rank & MASK_R);
# 16 children are s-children major.
CHILD_COUNT = (0, 0, 4, 4, 16)
SHIFT_S = (0, 0, 0, 0, 2)
MASK_S = (0, 0, 3, 0, 3)
MASK_R = (0, 0, 0, 3, 3)


@dataclass(frozen=True)
class Decisions:
    """Oracle output per queued link, N links on the scene's device.

    Attributes:
        decision: (N,) int64 code CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER or SPLIT_BOTH.
        count: (N,) int64 child count (0, 4 or 16).
    """

    decision: torch.Tensor
    count: torch.Tensor


def _table(values: tuple[int, ...], device: torch.device) -> torch.Tensor:
    return constant(values, INDEX, device)


def child_counts(decision: torch.Tensor) -> torch.Tensor:
    """(N,) int64 child count of each decision code ((N,) int64)."""
    return gather(_table(CHILD_COUNT, decision.device), decision)


def _solid_angle(area: torch.Tensor, normal: torch.Tensor, d_hat: torch.Tensor,
                 dist2: torch.Tensor) -> torch.Tensor:
    """``A |n . d^| / |d|^2`` (N,) float32, +inf where the centres coincide."""
    w = area * dot(normal, d_hat).abs() / dist2
    return torch.where(dist2 > 0, w, torch.inf)


def pair_eps(box_min_s: torch.Tensor, box_max_s: torch.Tensor, box_min_r: torch.Tensor,
             box_max_r: torch.Tensor) -> torch.Tensor:
    """The oracle's plane tolerance per link, (N,) float32: EPS_RELATIVE_TO_DIAGONAL times the
    diagonal of the bounding box of its two faces (ALGORITHM.md 4, ``FaceArrays.pair_eps``),
    from their (N, 3) float32 boxes, the diagonal ``sqrt((x^2 + y^2) + z^2)``. Its twin in the
    Triton oracle is ``kernels.refine.pair_eps``, the same float32 operations."""
    diagonal = torch.maximum(box_max_s, box_max_r) - torch.minimum(box_min_s, box_min_r)
    return EPS_RELATIVE_TO_DIAGONAL * dot(diagonal, diagonal).sqrt()


def corner_spread(normal: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``|n . u| + |n . v|`` per link, (N,) float32, of (N, 3) float32 rows: the highest corner
    of a patch of half size h and centre c on the face (u, v) lies ``h |n . u| + h |n . v|``
    above ``n . c`` (exact for the parallelogram's corners). Its twin in the Triton oracle is
    ``kernels.refine.corner_spread``, the same float32 operations."""
    return dot(normal, u).abs() + dot(normal, v).abs()


def _culled(scene: TorchScene, queue: Links, fs: torch.Tensor, fr: torch.Tensor,
            n_s: torch.Tensor, n_r: torch.Tensor, c_s: torch.Tensor,
            c_r: torch.Tensor) -> torch.Tensor:
    """Oracle steps 1-2: (N,) bool, the highest corner heights against each link's tolerance
    (faces fs, fr: (N,) int64; normals n_s, n_r and centres c_s, c_r: (N, 3) float32), the
    tolerance and corner spreads made per link from the two faces' rows."""
    faces, nodes = scene.faces, scene.nodes
    eps = pair_eps(gather(faces.box_min, fs), gather(faces.box_max, fs),
                   gather(faces.box_min, fr), gather(faces.box_max, fr))
    u_s, v_s, u_r, v_r = (gather(side, face) for face in (fs, fr) for side in (faces.u, faces.v))
    spread_s = gather(nodes.half, queue.sender) * corner_spread(n_r, u_s, v_s)
    h_s_max = dot(n_r, c_s) - gather(faces.plane, fr) + spread_s
    h_r_mid = dot(n_s, c_r) - gather(faces.plane, fs)
    h_r_spread = gather(nodes.half, queue.receiver) * corner_spread(n_s, u_r, v_r)
    cull = h_s_max <= eps
    if scene.method == "ar":
        return cull | (h_r_mid.abs() + h_r_spread <= eps)
    return cull | (h_r_mid + h_r_spread <= eps)


def culled(scene: TorchScene, queue: Links) -> torch.Tensor:
    """Oracle steps 1-2, (N,) bool per queued link: the root round's face-level cull
    (``scene_roots``). Where the Triton oracle runs (CUDA), its decisions (CULL), one launch
    that a CUDA graph holds as one node; else ``oracle``'s own gathers and ``_culled``, the
    same decisions bit for bit, without the solid angles."""
    if kernels.enabled(scene.device):
        return _oracle_kernel(scene, queue, None).decision == CULL
    nodes, faces = scene.nodes, scene.faces
    s, r = queue.sender, queue.receiver
    fs, fr = gather(nodes.face, s), gather(nodes.face, r)
    return _culled(scene, queue, fs, fr, gather(faces.normal, fs), gather(faces.normal, fr),
                   gather(nodes.centre, s), gather(nodes.centre, r))


def oracle(scene: TorchScene, queue: Links, count: torch.Tensor | None = None) -> Decisions:
    """Decision and child count per queued link (ALGORITHM.md 4, Oracle); on CUDA one Triton
    kernel (``kernels.refine``) where ``kernels.enabled``, the same decisions.

    Args:
        queue: N links (one chunk).
        count: 0-dim int64 on the device, or None: links at or past it are CULL (a planned
            launch's padding slots).
    Returns:
        Decisions, (N,) int64 each.
    """
    if kernels.enabled(scene.device):
        return _oracle_kernel(scene, queue, count)
    nodes, faces = scene.nodes, scene.faces
    s, r = queue.sender, queue.receiver
    fs, fr = gather(nodes.face, s), gather(nodes.face, r)
    c_s, c_r = gather(nodes.centre, s), gather(nodes.centre, r)
    n_s, n_r = gather(faces.normal, fs), gather(faces.normal, fr)
    cull = _culled(scene, queue, fs, fr, n_s, n_r, c_s, c_r)
    d = c_s - c_r
    dist2 = dot(d, d)
    d_hat = d / dist2.sqrt().unsqueeze(1)
    omega = scene.omega_bin
    area_s, area_r = gather(nodes.split_area, s), gather(nodes.split_area, r)
    split_s = (_solid_angle(area_s, n_s, d_hat, dist2) > omega) & (area_s > 0)
    split_r = (_solid_angle(area_r, n_r, d_hat, dist2) > omega) & (area_r > 0)
    decision = FINAL + split_s.to(INDEX) + 2 * split_r.to(INDEX)
    if count is not None:
        cull = cull | ~slots_below(s.shape[0], count, s.device)
    decision = torch.where(cull, CULL, decision)
    return Decisions(decision=decision, count=child_counts(decision))


def _oracle_kernel(scene: TorchScene, queue: Links, count: torch.Tensor | None,
                   packed: torch.Tensor | None = None) -> Decisions:
    """``oracle`` by ``kernels.refine.oracle_kernel`` (CUDA); with ``packed`` ((N,) int64),
    also writes ``children << 32 | (decision == FINAL)`` there."""
    nodes, faces = scene.nodes, scene.faces
    n = queue.sender.shape[0]
    decision = torch.empty(n, dtype=INDEX, device=scene.device)
    children = torch.empty(n, dtype=INDEX, device=scene.device)
    kernels.launch(oracle_kernel, n, queue.sender, queue.receiver,
                   decision if count is None else count, n, nodes.face, nodes.centre,
                   nodes.half, nodes.split_area, faces.normal, faces.plane, faces.u, faces.v,
                   faces.box_min, faces.box_max, scene.omega_bin, decision, children,
                   decision if packed is None else packed, IV=scene.method == "iv",
                   HAS_COUNT=count is not None, PACKED=packed is not None)
    return Decisions(decision=decision, count=children)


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


def children_at(scene: TorchScene, queue: Links, decision: torch.Tensor, parent: torch.Tensor,
                rank: torch.Tensor) -> Links:
    """The children of split links, one per slot: slot j is child ``rank[j]`` of queued link
    ``parent[j]`` (16 children: s-children major).

    Args:
        queue: N links; decision: (N,) int64 codes.
        parent: (M,) int64 in [0, N); rank: (M,) int64 (any value: only its low bits are used,
            so a slot past the last child still names a valid TREE node).
    Returns:
        M links, (M,) int64 each.
    """
    device = scene.device
    s, r = queue.sender, queue.receiver
    splits_s = (decision == SPLIT_SENDER) | (decision == SPLIT_BOTH)
    splits_r = (decision == SPLIT_RECEIVER) | (decision == SPLIT_BOTH)
    s_base = torch.where(splits_s, gather(scene.nodes.child0, s), s)
    r_base = torch.where(splits_r, gather(scene.nodes.child0, r), r)
    code = gather(decision, parent)
    q_s = (rank >> gather(_table(SHIFT_S, device), code)) & gather(_table(MASK_S, device), code)
    q_r = rank & gather(_table(MASK_R, device), code)
    return Links.of(gather(s_base, parent) + q_s, gather(r_base, parent) + q_r)


def _children_of(scene: TorchScene, queue: Links, decisions: Decisions, child_offset: torch.Tensor,
                 num_children: int) -> Links:
    """The children of every split link, written at its offset (16: s-children major)."""
    device, decision = scene.device, decisions.decision
    parent = torch.repeat_interleave(torch.arange(decision.shape[0], device=device),
                                     decisions.count, output_size=num_children)
    rank = torch.arange(num_children, device=device) - gather(child_offset, parent)
    return children_at(scene, queue, decision, parent, rank)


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


def num_links(links: Links | Recoded) -> int:
    """Length of a link list or of recoded links (no host read: shapes are on the host)."""
    return len(links) if isinstance(links, Links) else int(links.src.shape[0])


def links_to_host(links: Links) -> LinkSet:
    """Final links as global TREE indices, (N,) int64 host arrays."""
    return LinkSet(host_array(links.sender, np.int64), host_array(links.receiver, np.int64))
