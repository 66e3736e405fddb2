"""Traces each final link that differs from the reference's to the oracle decision it comes from.

The oracle's decision is a function of the link alone (sender and receiver patch), so a set of
final links follows from the decisions taken at the links that refinement visits. Starting at
the root link of the face pair, a link's decision is taken from the reference (float64); where
the backend's links below it are consistent with that decision, the trace goes down to the
children that hold differences (the quadtree of each patch, as refinement did). Where they are
not, the trace tries the decisions that flipping near-tie comparisons would give
(``harness.gate.near_ties``): with one taken, the reference refines that link's children again and
the backend's links must follow from them, down to further near-ties. A difference that no
near-tie explains is a failure at the link whose decision it traces to.

With push-down (``config.push_down`` rounds), a refinement link stands for its pushed links,
pushed through the backend's compact tree; the caller then checks that the reference, run on
the traced link set, reproduces the backend's tree and pushed links exactly.

Links are ``(sender, receiver)`` pairs of global TREE indices (Python ints) in sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from backends.reference import refine as reference_refine
from backends.reference.refine import CULL, FINAL, SPLIT_BOTH, SPLIT_RECEIVER, SPLIT_SENDER
from backends.reference.scene import Links, ReferenceScene
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree
from framework.core.treeindex import decode, encode
from framework.flow.roots import root_chunks, root_pairs
from framework.harness.gate.near_ties import DECISION_NAMES, Comparison, Evaluation, evaluate

Link = tuple[int, int]
MAX_TRACED_DECISIONS = 20_000   # oracle evaluations per comparison before the trace gives up
MAX_TRACED_LINKS = 200_000      # differing links beyond which no trace is tried


class TraceTooLarge(RuntimeError):
    """More differences than the trace follows (``MAX_TRACED_*``); the gate fails."""


@dataclass(frozen=True)
class Tie:
    """An accepted near-tie: the reference's decision at a link, the one the backend's links
    follow, and the comparisons (each within its float32 bound) that flip one into the other."""

    evaluation: Evaluation
    taken: int
    flipped: tuple[Comparison, ...]

    def describe(self) -> str:
        e = self.evaluation
        return (f"link {e.sender}->{e.receiver}: reference {DECISION_NAMES[e.decision]}, "
                f"backend {DECISION_NAMES[self.taken]}; " + "; ".join(str(c) for c in self.flipped))


@dataclass(frozen=True)
class Failure:
    """A difference that no near-tie explains, at the link whose decision it traces to."""

    evaluation: Evaluation
    example: Link

    def describe(self) -> str:
        e = self.evaluation
        return (f"traced to link {e.sender}->{e.receiver} ({e.describe()}), "
                "no decision within float32 rounding gives the backend's links")


@dataclass
class Explanation:
    """Outcome below one link: ``removed`` and ``added`` change the reference's refinement
    links (pre push-down) into those the backend's links follow from."""

    ok: bool
    removed: set[Link] = field(default_factory=set)
    added: set[Link] = field(default_factory=set)
    ties: list[Tie] = field(default_factory=list)
    failure: Failure | None = None


class Tracer:
    """Traces differences for one scene and configuration (float64, the reference's code)."""

    def __init__(self, geometry: SceneGeometry, got_tree: CompactTree | None):
        self.scene = ReferenceScene(geometry)
        self.tree = geometry.tree
        self.rounds = geometry.config.push_down
        self.got_tree = got_tree
        self.evaluations = 0

    # ----- refinement and push-down, as the reference does them ----------------------------
    def refine_from(self, queue: list[Link]) -> set[Link]:
        """The reference's final links (pre push-down) refined from ``queue``."""
        return self._refined(Links(np.array([s for s, _ in queue], dtype=np.int64),
                                   np.array([r for _, r in queue], dtype=np.int64)))

    def refine_roots(self) -> set[Link]:
        """The reference's final links (pre push-down) refined from every root pair, one chunk
        of pairs at a time (``framework.flow.roots``), as the flow does."""
        found: set[Link] = set()
        geometry = self.scene.geometry
        for start, count in root_chunks(geometry.faces.count):
            found |= self._refined(Links(*root_pairs(geometry.tree.offset, start, count)))
        return found

    def _refined(self, links: Links) -> set[Link]:
        found: set[Link] = set()
        while len(links):
            decisions = reference_refine.oracle(self.scene, links)
            scanned = reference_refine.scan(decisions)
            links, final = reference_refine.refine(self.scene, links, decisions, scanned, None)
            found.update(zip(final.sender.tolist(), final.receiver.tolist()))
        return found

    def pushed(self, links: set[Link]) -> set[Link]:
        """``links`` pushed down ``config.push_down`` rounds through the backend's tree."""
        if self.rounds == 0 or not links or self.got_tree is None:
            return set(links)
        key, first = self.got_tree.key, self.got_tree.first_child
        sender = np.array([s for s, _ in links], dtype=np.int64)
        receiver = np.array([r for _, r in links], dtype=np.int64)
        for _ in range(self.rounds):
            at = np.minimum(np.searchsorted(key, receiver), key.shape[0] - 1)
            child = np.where(key[at] == receiver, first[at], -1)
            inner = child >= 0
            grown = key[child[inner][:, None] + np.arange(4)[None, :]].reshape(-1)
            sender = np.concatenate([sender[~inner], np.repeat(sender[inner], 4)])
            receiver = np.concatenate([receiver[~inner], grown])
        return set(zip(sender.tolist(), receiver.tolist()))

    # ----- the quadtree ---------------------------------------------------------------------
    def children(self, node: Link, decision: int) -> list[Link]:
        """The links that ``decision`` at ``node`` queues (s-children major for both)."""
        kids = [reference_refine.children(self.scene, np.array([k] * 4), np.arange(4)).tolist()
                for k in node]
        if decision == SPLIT_SENDER:
            return [(s, node[1]) for s in kids[0]]
        if decision == SPLIT_RECEIVER:
            return [(node[0], r) for r in kids[1]]
        if decision == SPLIT_BOTH:
            return [(s, r) for s in kids[0] for r in kids[1]]
        return []

    def _ancestors(self, keys: np.ndarray, level: int) -> np.ndarray:
        """Ancestor at ``level`` of each key ((N,) int64; -1 where the key is not deeper)."""
        face, own, i, j = decode(self.tree, keys)
        shift = np.maximum(own - level, 0)
        up = encode(self.tree, face, np.full_like(own, level), i >> shift, j >> shift)
        return np.where(own > level, up, -1)

    def partition(self, node: Link, decision: int, diff: set[Link]
                  ) -> dict[Link, set[Link]] | None:
        """``diff`` split among the children of ``decision`` at ``node``; None where a link
        cannot descend from any of them (the decision is inconsistent with it)."""
        if decision in (CULL, FINAL):
            return None
        links = list(diff)
        sender = np.array([s for s, _ in links], dtype=np.int64)
        receiver = np.array([r for _, r in links], dtype=np.int64)
        levels = decode(self.tree, np.array(node, dtype=np.int64))[1]
        child_s, child_r = sender, receiver
        if decision in (SPLIT_SENDER, SPLIT_BOTH):
            child_s = self._ancestors(sender, int(levels[0]) + 1)
        if decision in (SPLIT_RECEIVER, SPLIT_BOTH):
            child_r = self._ancestors(receiver, int(levels[1]) + 1)
        if decision in (SPLIT_SENDER, SPLIT_BOTH) and np.any(child_s < 0):
            return None
        if decision in (SPLIT_RECEIVER, SPLIT_BOTH) and np.any(child_r < 0):
            return None
        if decision == SPLIT_SENDER:
            child_r = np.full_like(receiver, node[1])
        if decision == SPLIT_RECEIVER:
            child_s = np.full_like(sender, node[0])
        parts: dict[Link, set[Link]] = {}
        for link, s, r in zip(links, child_s.tolist(), child_r.tolist()):
            parts.setdefault((s, r), set()).add(link)
        return parts

    # ----- the trace ------------------------------------------------------------------------
    def explain(self, node: Link, diff: set[Link]) -> Explanation:
        """Explains ``diff``, the symmetric difference below ``node`` between the backend's
        links and the reference's refined from ``node`` (both pushed down)."""
        if not diff:
            return Explanation(True)
        self.evaluations += 1
        if self.evaluations > MAX_TRACED_DECISIONS:
            raise TraceTooLarge(f"more than {MAX_TRACED_DECISIONS} decisions to trace")
        ev = evaluate(self.scene, *node)
        failure = None
        below = self._below(node, ev.decision, diff)
        if below is not None:
            if below.ok:
                return below
            failure = below.failure
        if ev.alternatives:
            own = self.refine_from([node])
            got = self.pushed(own) ^ diff
            for choice in ev.alternatives:
                flipped = self._flipped(node, ev, choice, own, got)
                if flipped.ok:
                    return flipped
                failure = failure or flipped.failure
        return Explanation(False, failure=failure or Failure(ev, min(diff)))

    def _below(self, node: Link, decision: int, diff: set[Link]) -> Explanation | None:
        """The children's explanations under ``decision``; None where it is inconsistent."""
        parts = self.partition(node, decision, diff)
        if parts is None:
            return None
        result = Explanation(True)
        for child, part in sorted(parts.items()):
            sub = self.explain(child, part)
            if not sub.ok:
                return sub
            result.removed |= sub.removed
            result.added |= sub.added
            result.ties += sub.ties
        return result

    def _flipped(self, node: Link, ev: Evaluation, choice: int, own: set[Link],
                 got: set[Link]) -> Explanation:
        """Whether the backend's links below ``node`` (``got``) follow from ``choice``."""
        tie = Tie(ev, choice, ev.alternatives[choice])
        if choice in (CULL, FINAL):
            expected = set() if choice == CULL else {node}
            if got != self.pushed(expected):
                return Explanation(False)
            return Explanation(True, removed=own, added=expected, ties=[tie])
        expected = self.refine_from(self.children(node, choice))
        below = self._below(node, choice, got ^ self.pushed(expected))
        if below is None or not below.ok:
            return below or Explanation(False)
        return Explanation(True, removed=own, added=(expected - below.removed) | below.added,
                           ties=[tie, *below.ties])


@dataclass
class TraceResult:
    """Every differing link traced: the accepted near-ties, the first failure (None when
    every difference is explained), and the refinement links (pre push-down) that the
    backend's links follow from, ``(sender, receiver)`` (NL',) int64 each."""

    ties: list[Tie]
    failure: Failure | None
    links: tuple[np.ndarray, np.ndarray] | None


def trace_links(geometry: SceneGeometry, got: set[Link], want: set[Link],
                got_tree: CompactTree | None) -> TraceResult:
    """Traces ``got ^ want`` (the backend's and the reference's final links, pushed down)
    to the oracle decisions they come from.

    Raises:
        TraceTooLarge: more than ``MAX_TRACED_LINKS`` differ, or more than
            ``MAX_TRACED_DECISIONS`` decisions would be evaluated.
    """
    tracer = Tracer(geometry, got_tree)
    if geometry.config.push_down == 0:
        reference = want
    else:  # the reference's refinement links, before push-down
        reference = tracer.refine_roots()
    diff = got ^ tracer.pushed(reference)
    if len(diff) > MAX_TRACED_LINKS:
        raise TraceTooLarge(f"{len(diff)} links differ, more than {MAX_TRACED_LINKS} to trace")
    offset = geometry.tree.offset
    roots: dict[Link, set[Link]] = {}
    for link in diff:
        face = np.searchsorted(offset, link, side="right") - 1
        roots.setdefault((int(offset[face[0]]), int(offset[face[1]])), set()).add(link)
    removed, added, ties = set(), set(), []
    for root, part in sorted(roots.items()):
        result = tracer.explain(root, part)
        if not result.ok:
            return TraceResult(ties, result.failure, None)
        removed |= result.removed
        added |= result.added
        ties += result.ties
    kept = sorted((reference - removed) | added)
    return TraceResult(ties, None, (np.array([s for s, _ in kept], dtype=np.int64),
                                    np.array([r for _, r in kept], dtype=np.int64)))
