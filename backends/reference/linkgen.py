"""Link creation on NumPy, float64: oracle, scan, refine, mark, topology, push-down, bin search,
recode and IV reduction exactly as ALGORITHM.md section 4 states them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference.patches import Patches, dot, form_factor, front_bin, patches
from framework.core.geometry import SceneGeometry
from framework.core.outputs import ANTIRADIANCE, RADIANCE
from framework.core.stages import ScanResult
from framework.core.treeindex import level_of

CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER, SPLIT_BOTH = 0, 1, 2, 3, 4
CHILD_COUNT = np.array([0, 0, 4, 4, 16], dtype=np.int64)


@dataclass(frozen=True)
class Links:
    """A queue or list of links: sender, receiver global TREE indices, (N,) int64."""

    sender: np.ndarray
    receiver: np.ndarray

    def __len__(self) -> int:
        return int(self.sender.shape[0])


@dataclass(frozen=True)
class Decisions:
    """Oracle output per queued link: decision (N,) int8 code, count (N,) int64 children."""

    decision: np.ndarray
    count: np.ndarray


@dataclass(frozen=True)
class Tree:
    """Compact tree: per TREE node its compact index (-1 if unused), and per compact patch key,
    level, parent, first child (all int64)."""

    compact: np.ndarray
    key: np.ndarray
    level: np.ndarray
    parent: np.ndarray
    first_child: np.ndarray


@dataclass(frozen=True)
class Recoded:
    """Recoded links (host, float64): src, dst int64, kind int8, weight, dist float64, and the
    sender's compact index (int64, for the IV tie rule)."""

    src: np.ndarray
    dst: np.ndarray
    kind: np.ndarray
    weight: np.ndarray
    dist: np.ndarray
    sender: np.ndarray

    def take(self, keep: np.ndarray) -> "Recoded":
        return Recoded(self.src[keep], self.dst[keep], self.kind[keep], self.weight[keep],
                       self.dist[keep], self.sender[keep])


def _solid_angle(area: np.ndarray, normal: np.ndarray, direction: np.ndarray,
                 dist2: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(dist2 > 0, area * np.abs(dot(normal, direction)) / dist2, np.inf)


def oracle(geometry: SceneGeometry, queue: Links) -> Decisions:
    """Decision and child count per queued link (ALGORITHM.md 4, Oracle)."""
    faces, tree = geometry.faces, geometry.tree
    s = patches(faces, tree, queue.sender)
    r = patches(faces, tree, queue.receiver)
    eps = faces.eps
    h_s = dot(s.corners - faces.origin[r.face][:, None, :], r.normal[:, None, :])
    h_r = dot(r.corners - faces.origin[s.face][:, None, :], s.normal[:, None, :])
    cull = h_s.max(axis=1) <= eps
    if geometry.config.method == "ar":
        cull |= np.abs(h_r).max(axis=1) <= eps
    else:
        cull |= h_r.max(axis=1) <= eps
    d = s.centre - r.centre
    dist2 = dot(d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_hat = d / np.sqrt(dist2)[:, None]
    omega = geometry.bins.omega_bin
    split_s = (_solid_angle(s.area, s.normal, d_hat, dist2) > omega) & s.splittable
    split_r = (_solid_angle(r.area, r.normal, d_hat, dist2) > omega) & r.splittable
    decision = np.select([cull, split_s & split_r, split_s, split_r],
                         [CULL, SPLIT_BOTH, SPLIT_SENDER, SPLIT_RECEIVER], FINAL).astype(np.int8)
    return Decisions(decision=decision, count=CHILD_COUNT[decision])


def scan(decisions: Decisions) -> ScanResult:
    """Exclusive scans of child counts and FINAL flags."""
    final = (decisions.decision == FINAL).astype(np.int64)
    child_offset = np.cumsum(decisions.count) - decisions.count
    final_offset = np.cumsum(final) - final
    return ScanResult(offsets=(child_offset, final_offset),
                      num_children=int(decisions.count.sum()), num_final=int(final.sum()))


def children(geometry: SceneGeometry, index: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Global TREE index of child q (0..3) of each patch: offset + 4 t + 1 + q (int64)."""
    offset = geometry.tree.offset
    face = np.searchsorted(offset, index, side="right") - 1
    return offset[face] + 4 * (index - offset[face]) + 1 + q


def refine(geometry: SceneGeometry, queue: Links, decisions: Decisions, scanned: ScanResult,
           links: Links | None) -> tuple[Links, Links]:
    """Children of split links (s-children major for 16) and FINAL links appended to ``links``."""
    child_offset, _ = scanned.offsets
    parent = np.repeat(np.arange(len(queue)), decisions.count)
    rank = np.arange(scanned.num_children) - child_offset[parent]
    decision = decisions.decision[parent]
    q_s = np.where(decision == SPLIT_BOTH, rank // 4, rank)
    q_r = np.where(decision == SPLIT_BOTH, rank % 4, rank)
    sender, receiver = queue.sender[parent], queue.receiver[parent]
    split_s = (decision == SPLIT_BOTH) | (decision == SPLIT_SENDER)
    split_r = (decision == SPLIT_BOTH) | (decision == SPLIT_RECEIVER)
    sender = np.where(split_s, children(geometry, sender, q_s), sender)
    receiver = np.where(split_r, children(geometry, receiver, q_r), receiver)
    final = decisions.decision == FINAL
    new = Links(queue.sender[final], queue.receiver[final])
    if links is not None:
        new = Links(np.concatenate([links.sender, new.sender]),
                    np.concatenate([links.receiver, new.receiver]))
    return Links(sender, receiver), new


def mark_used_patches(geometry: SceneGeometry, links: Links) -> np.ndarray:
    """TREE marks (bool, (T,)): linked patches, closed over ancestors and siblings."""
    offset = geometry.tree.offset
    marks = np.zeros(geometry.tree.size, dtype=bool)
    marks[links.sender] = True
    marks[links.receiver] = True
    while True:
        node = np.flatnonzero(marks)
        face = np.searchsorted(offset, node, side="right") - 1
        t = node - offset[face]
        inner = t > 0
        parent_t = (t[inner] - 1) // 4
        base = offset[face[inner]]
        closure = np.concatenate([base + parent_t] + [base + 4 * parent_t + 1 + q for q in range(4)])
        before = node.shape[0]
        marks[closure] = True
        if int(marks.sum()) == before:
            return marks


def compute_topology(geometry: SceneGeometry, marks: np.ndarray) -> Tree:
    """Compact indices by an exclusive scan over the marks in TREE order, and per patch its key,
    level, parent and first child."""
    offset, levels = geometry.tree.offset, geometry.tree.levels
    compact = np.cumsum(marks) - marks
    compact = np.where(marks, compact, -1).astype(np.int64)
    key = np.flatnonzero(marks).astype(np.int64)
    face = np.searchsorted(offset, key, side="right") - 1
    t = key - offset[face]
    level = level_of(t)
    parent = np.where(t > 0, compact[offset[face] + np.maximum(t - 1, 0) // 4], -1)
    has_children = level < levels[face]
    child0 = np.where(has_children, offset[face] + 4 * t + 1, 0)
    first_child = np.where(has_children, compact[child0], -1)
    return Tree(compact=compact, key=key, level=level, parent=parent, first_child=first_child)


def push_down(geometry: SceneGeometry, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them."""
    first = tree.first_child[tree.compact[links.receiver]]
    inner = first >= 0
    pushed_r = (tree.key[first[inner][:, None] + np.arange(4)[None, :]]).reshape(-1)
    pushed_s = np.repeat(links.sender[inner], 4)
    return Links(np.concatenate([links.sender[~inner], pushed_s]),
                 np.concatenate([links.receiver[~inner], pushed_r]))


def _link_patches(geometry: SceneGeometry, links: Links) -> tuple[Patches, Patches, np.ndarray]:
    s = patches(geometry.faces, geometry.tree, links.sender)
    r = patches(geometry.faces, geometry.tree, links.receiver)
    d = s.centre - r.centre
    return s, r, d


def bin_search(geometry: SceneGeometry, links: Links) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per final link (fb_s, fb_r int64, kind int8) (ALGORITHM.md 4, Recode links)."""
    s, r, d = _link_patches(geometry, links)
    w_hat = d / np.linalg.norm(d, axis=1, keepdims=True)
    k = geometry.bins.k
    fb_r = front_bin(w_hat, r.tangent, r.bitangent, r.normal, k)
    radiance = dot(s.normal, -d) > 0.0
    if geometry.config.method == "iv":
        radiance = np.ones_like(radiance)
    kind = np.where(radiance, RADIANCE, ANTIRADIANCE).astype(np.int8)
    sender_direction = np.where(radiance[:, None], -w_hat, w_hat)
    fb_s = front_bin(sender_direction, s.tangent, s.bitangent, s.normal, k)
    return fb_s, fb_r, kind


def recode_links(geometry: SceneGeometry, tree: Tree, links: Links,
                 bins: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Recoded:
    """Bins of the compact tree, form factor weight and distance of every final link."""
    fb_s, fb_r, kind = bins
    s, r, d = _link_patches(geometry, links)
    half = geometry.config.front_bins
    s_idx = tree.compact[links.sender]
    r_idx = tree.compact[links.receiver]
    ratio = np.pi * form_factor(s.corners, r.centre, r.normal) / geometry.bins.cosine_weight[fb_r]
    weight = ratio if geometry.config.method == "ar" else np.maximum(1.0, ratio)
    return Recoded(src=s_idx * half + fb_s, dst=r_idx * half + fb_r, kind=kind, weight=weight,
                   dist=np.linalg.norm(d, axis=1), sender=s_idx)


def write_minimum(num_bins: int, recoded: Recoded) -> tuple[np.ndarray, np.ndarray]:
    """Per receiver bin the smallest dist (alpha, (num_bins,) float64, +inf where unlinked) and,
    among the links at that distance, the smallest sender compact index (int64)."""
    alpha = np.full(num_bins, np.inf)
    np.minimum.at(alpha, recoded.dst, recoded.dist)
    nearest = recoded.dist == alpha[recoded.dst]
    sender = np.full(num_bins, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(sender, recoded.dst[nearest], recoded.sender[nearest])
    return alpha, sender


def mark_longer_links(recoded: Recoded, minimum: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """True for the one link kept per receiver bin, (NL,) bool."""
    alpha, sender = minimum
    return (recoded.dist == alpha[recoded.dst]) & (recoded.sender == sender[recoded.dst])
