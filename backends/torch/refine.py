"""Link refinement in torch (ALGORITHM.md section 4): oracle, scan, refine; link counts and host
copies of link lists.

Every stage is a handful of whole-array tensor operations; the loops run over refinement rounds
(in the framework) and, on the CPU, over the oracle's blocks of links (``patch_faces.blocks``).
Host reads: the scan's two totals once per round.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from backends.torch import kernels, patch_faces
from backends.torch.kernels.refine import oracle_kernel
from backends.torch.patch_faces import LinkEnd
from backends.torch.patch import Vec, dot3
from backends.torch.scene import (INDEX, Links, Recoded, TorchScene, constant, gather, host_array,
                                  slots_below)
from framework.toolkit import LinkSet, ScanResult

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


def _solid_angle(area: torch.Tensor, normal: Vec, d_hat: Vec,
                 dist2: torch.Tensor) -> torch.Tensor:
    """``A |n . d^| / |d|^2`` (M,) float32, +inf where the centres coincide."""
    w = area * dot3(normal, d_hat).abs() / dist2
    return torch.where(dist2 > 0, w, torch.inf)


def _decide(scene: TorchScene, face_columns: torch.Tensor, sender: torch.Tensor,
            receiver: torch.Tensor) -> torch.Tensor:
    """The oracle's decision code of links sender -> receiver ((M,) int64 TREE nodes each),
    (M,) int64; ``face_columns``: ``patch_faces.oracle_columns``."""
    s = LinkEnd.of(scene, face_columns, sender)
    r = LinkEnd.of(scene, face_columns, receiver)
    d = tuple(a - b for a, b in zip(s.centre, r.centre))
    dist2 = dot3(d, d)
    length = dist2.sqrt()
    d_hat = tuple(x / length for x in d)
    omega, nodes = scene.omega_bin, scene.nodes
    area_s, area_r = gather(nodes.split_area, sender), gather(nodes.split_area, receiver)
    split_s = (_solid_angle(area_s, s.normal, d_hat, dist2) > omega) & (area_s > 0)
    split_r = (_solid_angle(area_r, r.normal, d_hat, dist2) > omega) & (area_r > 0)
    decision = FINAL + split_s.to(INDEX) + 2 * split_r.to(INDEX)
    return torch.where(patch_faces.culled(scene.method, s, r), CULL, decision)


def _blockwise(scene: TorchScene, queue: Links, dtype: torch.dtype, step) -> torch.Tensor:
    """(N,) of ``dtype``: ``step(face_columns, sender, receiver)`` of each block of the queue
    (``patch_faces.blocks``), the whole queue at once where it is one block."""
    s, r = queue.sender, queue.receiver
    face_columns = patch_faces.oracle_columns(scene.faces)
    parts = patch_faces.blocks(s.shape[0], scene.device)
    if len(parts) <= 1:
        return step(face_columns, s, r)
    out = torch.empty(s.shape, dtype=dtype, device=scene.device)
    for part in parts:
        out[part] = step(face_columns, s[part], r[part])
    return out


def culled(scene: TorchScene, queue: Links) -> torch.Tensor:
    """Oracle steps 1-2, (N,) bool per queued link: the root round's face-level cull
    (``scene_roots``). Where the Triton oracle runs (CUDA), its decisions (CULL), one launch
    that a CUDA graph holds as one node; else ``patch_faces.culled`` on ``oracle``'s own link
    ends, the same decisions bit for bit, without the solid angles."""
    if kernels.enabled(scene.device):
        return _oracle_kernel(scene, queue, None).decision == CULL
    return _blockwise(scene, queue, torch.bool, lambda face_columns, s, r: patch_faces.culled(
        scene.method, LinkEnd.of(scene, face_columns, s), LinkEnd.of(scene, face_columns, r)))


def oracle(scene: TorchScene, queue: Links, count: torch.Tensor | None = None) -> Decisions:
    """Decision and child count per queued link (ALGORITHM.md 4, Oracle), in blocks of links
    on the CPU (``patch_faces``); on CUDA one Triton kernel (``kernels.refine``) where
    ``kernels.enabled``, the same decisions.

    Args:
        queue: N links (one chunk).
        count: 0-dim int64 on the device, or None: links at or past it are CULL (a planned
            launch's padding slots).
    Returns:
        Decisions, (N,) int64 each.
    """
    if kernels.enabled(scene.device):
        return _oracle_kernel(scene, queue, count)
    decision = _blockwise(scene, queue, INDEX, functools.partial(_decide, scene))
    if count is not None:
        below = slots_below(decision.shape[0], count, decision.device)
        decision = torch.where(below, decision, CULL)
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
