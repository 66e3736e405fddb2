"""Breadth-first link refinement on NumPy (ALGORITHM.md section 4): oracle, scan, refine."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference.refine_cull import cull_terms
from backends.reference.patch import dot, patches
from backends.reference.scene import Links, Recoded, ReferenceScene
from framework.toolkit import LinkSet, ScanResult

CULL, FINAL, SPLIT_SENDER, SPLIT_RECEIVER, SPLIT_BOTH = 0, 1, 2, 3, 4
CHILD_COUNT = np.array([0, 0, 4, 4, 16], dtype=np.int64)


@dataclass(frozen=True)
class Decisions:
    """Oracle output per queued link: decision (N,) int8 code, count (N,) int64 children."""

    decision: np.ndarray
    count: np.ndarray


def _solid_angle(area: np.ndarray, normal: np.ndarray, direction: np.ndarray,
                 dist2: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(dist2 > 0, area * np.abs(dot(normal, direction)) / dist2, np.inf)


@dataclass(frozen=True)
class OracleTerms:
    """What the oracle compares, per queued link (N links, float64 unless noted).

    Attributes:
        height_s: max over the sender's corners of ``n_r . (corner - o_r)`` (m).
        height_r: the receiver's side: AR ``max |n_s . (corner - o_s)|``, IV the max without
            the absolute value (m).
        eps: the pair's plane tolerance (m); CULL where a height is <= eps.
        solid_s, solid_r: ``A |n . d^| / |d|^2`` of the sender and the receiver (sr; +inf for
            coincident centres); a side splits where it is > ``omega`` and it is splittable.
        omega: the bin's solid angle 4 pi / n (float).
        splittable_s, splittable_r: (N,) bool, level < L_f.
    """

    height_s: np.ndarray
    height_r: np.ndarray
    eps: np.ndarray
    solid_s: np.ndarray
    solid_r: np.ndarray
    omega: float
    splittable_s: np.ndarray
    splittable_r: np.ndarray


def oracle_terms(scene: ReferenceScene, queue: Links) -> OracleTerms:
    """The quantities the oracle compares with its thresholds (ALGORITHM.md 4, Oracle); the
    heights and tolerance from ``refine_cull.cull_terms``, as the root round's face-level cull."""
    faces, tree = scene.geometry.faces, scene.geometry.tree
    s = patches(faces, tree, queue.sender)
    r = patches(faces, tree, queue.receiver)
    cull = cull_terms(faces, s, r, scene.geometry.config.method)
    d = s.centre - r.centre
    dist2 = dot(d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_hat = d / np.sqrt(dist2)[:, None]
    return OracleTerms(height_s=cull.height_s, height_r=cull.height_r, eps=cull.eps,
                       solid_s=_solid_angle(s.area, s.normal, d_hat, dist2),
                       solid_r=_solid_angle(r.area, r.normal, d_hat, dist2),
                       omega=scene.geometry.bins.omega_bin, splittable_s=s.splittable,
                       splittable_r=r.splittable)


def decide(cull: np.ndarray, split_s: np.ndarray, split_r: np.ndarray) -> np.ndarray:
    """The decision code ((N,) int8) of the oracle's three outcomes ((N,) bool each)."""
    return np.select([cull, split_s & split_r, split_s, split_r],
                     [CULL, SPLIT_BOTH, SPLIT_SENDER, SPLIT_RECEIVER], FINAL).astype(np.int8)


def oracle(scene: ReferenceScene, queue: Links) -> Decisions:
    """Decision and child count per queued link (ALGORITHM.md 4, Oracle)."""
    t = oracle_terms(scene, queue)
    decision = decide((t.height_s <= t.eps) | (t.height_r <= t.eps),
                      (t.solid_s > t.omega) & t.splittable_s,
                      (t.solid_r > t.omega) & t.splittable_r)
    return Decisions(decision=decision, count=CHILD_COUNT[decision])


def scan(decisions: Decisions) -> ScanResult:
    """Exclusive scans of child counts and FINAL flags."""
    final = (decisions.decision == FINAL).astype(np.int64)
    child_offset = np.cumsum(decisions.count) - decisions.count
    final_offset = np.cumsum(final) - final
    return ScanResult(offsets=(child_offset, final_offset),
                      num_children=int(decisions.count.sum()), num_final=int(final.sum()))


def children(scene: ReferenceScene, index: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Global TREE index of child q (0..3) of each patch: offset + 4 t + 1 + q (int64)."""
    offset = scene.geometry.tree.offset
    face = np.searchsorted(offset, index, side="right") - 1
    return offset[face] + 4 * (index - offset[face]) + 1 + q


def refine(scene: ReferenceScene, queue: Links, decisions: Decisions, scanned: ScanResult,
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
    sender = np.where(split_s, children(scene, sender, q_s), sender)
    receiver = np.where(split_r, children(scene, receiver, q_r), receiver)
    final = decisions.decision == FINAL
    new = Links(queue.sender[final], queue.receiver[final])
    if links is not None:
        new = Links(np.concatenate([links.sender, new.sender]),
                    np.concatenate([links.receiver, new.receiver]))
    return Links(sender, receiver), new


def num_links(links: Links | Recoded) -> int:
    """Length of a link list or of a recoded link list."""
    return int(links.sender.shape[0])


def links_to_host(links: Links) -> LinkSet:
    """Copies of the final links' global TREE indices, (NL,) int64 each."""
    return LinkSet(links.sender.copy(), links.receiver.copy())
