"""Checks a backend's results against the reference backend's (tests and the sweep's gate).

Link sets are compared as sets. Float32 backends may decide a link differently where the
oracle's comparison is within rounding of its threshold; those differences are counted and
must stay under ``LINK_MISMATCH_FRACTION`` of the links. Float tolerances are relative.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from framework.outputs import CompactTree, LightField, LinkSet, RecodedLinks

LINK_MISMATCH_FRACTION = 1e-3
WEIGHT_RTOL = 2e-4
WEIGHT_ATOL = 1e-6
DIST_RTOL = 1e-5
RADIANCE_RTOL = 2e-3


@dataclass(frozen=True)
class HostLinkCreation:
    """Host copies of one configuration's link creation."""

    links: LinkSet
    tree: CompactTree
    recoded: RecodedLinks


@dataclass
class Comparison:
    """Outcome of a comparison: ``ok`` and the observations, one line each."""

    ok: bool = True
    notes: list[str] = field(default_factory=list)
    mismatched_links: int = 0

    def fail(self, note: str) -> None:
        self.ok = False
        self.notes.append(note)

    def __str__(self) -> str:
        return ("ok" if self.ok else "FAILED") + "".join(f"\n  {n}" for n in self.notes)


def compare_link_sets(got: LinkSet, want: LinkSet, result: Comparison) -> None:
    """Set comparison; differences beyond the near-tie budget fail."""
    got_set, want_set = got.as_set(), want.as_set()
    if len(got_set) != len(got):
        result.fail(f"links: {len(got) - len(got_set)} duplicates")
    diff = len(got_set ^ want_set)
    result.mismatched_links = diff
    budget = int(LINK_MISMATCH_FRACTION * max(len(want_set), 1))
    if diff:
        result.notes.append(f"links: {diff} differ of {len(want_set)} (budget {budget})")
    if diff > budget:
        result.fail(f"links: {diff} differ, more than the near-tie budget {budget}")


def compare_trees(got: CompactTree, want: CompactTree, result: Comparison) -> bool:
    """Exact equality of the compact trees; returns whether they are equal."""
    for name in ("key", "level", "parent", "first_child"):
        a, b = getattr(got, name), getattr(want, name)
        if a.shape != b.shape or not np.array_equal(a, b):
            result.fail(f"tree.{name}: differs (NP {got.num_patches} vs {want.num_patches})")
            return False
    return True


def compare_recoded(got: RecodedLinks, want: RecodedLinks, result: Comparison) -> None:
    """Recoded links in canonical order: bins and kinds exactly, weight and dist within
    tolerance (only meaningful when the link sets and trees agree)."""
    if len(got) != len(want):
        result.fail(f"recoded: {len(got)} links vs {len(want)}")
        return
    a, b = got.take(got.order()), want.take(want.order())
    for name in ("src", "dst", "kind"):
        bad = int(np.count_nonzero(getattr(a, name) != getattr(b, name)))
        if bad:
            result.fail(f"recoded.{name}: {bad} of {len(b)} differ")
    if not np.allclose(a.weight, b.weight, rtol=WEIGHT_RTOL, atol=WEIGHT_ATOL):
        worst = float(np.max(np.abs(a.weight - b.weight) / (np.abs(b.weight) + WEIGHT_ATOL)))
        result.fail(f"recoded.weight: worst relative error {worst:.3g} > {WEIGHT_RTOL}")
    if not np.allclose(a.dist, b.dist, rtol=DIST_RTOL):
        result.fail("recoded.dist: differs beyond rtol {DIST_RTOL}")


def compare_link_creation(got: HostLinkCreation, want: HostLinkCreation) -> Comparison:
    """Full comparison: link set, then tree, then recoded links when the first two agree."""
    result = Comparison()
    compare_link_sets(got.links, want.links, result)
    if compare_trees(got.tree, want.tree, result) and result.mismatched_links == 0:
        compare_recoded(got.recoded, want.recoded, result)
    return result


def compare_light(got: LightField, want: LightField, result: Comparison | None = None,
                  rtol: float = RADIANCE_RTOL) -> Comparison:
    """Exitant and direct light within ``rtol`` of the largest value of the reference."""
    result = result or Comparison()
    for name in ("direct", "exitant"):
        a, b = getattr(got, name), getattr(want, name)
        if a.shape != b.shape:
            result.fail(f"light.{name}: shape {a.shape} vs {b.shape}")
            continue
        scale = float(np.max(np.abs(b))) or 1.0
        worst = float(np.max(np.abs(a - b))) / scale if a.size else 0.0
        if worst > rtol:
            result.fail(f"light.{name}: worst error {worst:.3g} of the maximum > {rtol}")
    return result
