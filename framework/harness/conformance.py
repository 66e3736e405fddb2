"""Checks a backend's results against the reference backend's (tests and the sweep's gate).

Link sets are compared as sets. Float32 backends may decide a link differently where the
oracle's comparison is within rounding of its threshold; those differences are counted and
must stay under ``LINK_MISMATCH_FRACTION`` of the links.

Weights must agree within ``WEIGHT_RTOL`` relative or ``FORM_FACTOR_ATOL`` in form-factor units
(``|dw| C_fb / pi``, the irradiance a unit of radiance brings). The only float32 weights beyond
that are slivers: senders that the receiver's plane cuts a few float32 ulps from a corner, whose
clipped polygon has no accurate float32 area; they are counted and must stay under
``WEIGHT_OUTLIER_FRACTION`` of the links (about 7e-5 of them at 256 bins, A_min 1/1024).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks

LINK_MISMATCH_FRACTION = 1e-3
WEIGHT_RTOL = 2e-4
WEIGHT_ATOL = 1e-6
FORM_FACTOR_ATOL = 1e-6
WEIGHT_OUTLIER_FRACTION = 2e-4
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


def weight_outliers(got: np.ndarray, want: np.ndarray, cosine: np.ndarray | None) -> np.ndarray:
    """Which weights differ beyond WEIGHT_RTOL relative and the absolute tolerance, (NL,) bool.

    Args:
        got, want: (NL,) weights in the same order; cosine: (NL,) C_fb of each receiver bin
            (None: plain WEIGHT_ATOL).
    """
    error = np.abs(got - want)
    atol = WEIGHT_ATOL if cosine is None else FORM_FACTOR_ATOL * np.pi / cosine
    return error > WEIGHT_RTOL * np.abs(want) + atol


def compare_recoded(got: RecodedLinks, want: RecodedLinks, result: Comparison,
                    cosine_weight: np.ndarray | None = None) -> None:
    """Recoded links in canonical order: bins and kinds exactly, weight and dist within
    tolerance (only meaningful when the link sets and trees agree).

    Args:
        cosine_weight: (n/2,) C_fb per front bin, for the weights' absolute tolerance.
    """
    if len(got) != len(want):
        result.fail(f"recoded: {len(got)} links vs {len(want)}")
        return
    a, b = got.take(got.order()), want.take(want.order())
    for name in ("src", "dst", "kind"):
        bad = int(np.count_nonzero(getattr(a, name) != getattr(b, name)))
        if bad:
            result.fail(f"recoded.{name}: {bad} of {len(b)} differ")
    cosine = None
    if cosine_weight is not None:
        cosine = cosine_weight[b.dst % cosine_weight.shape[0]]
    outliers = weight_outliers(a.weight, b.weight, cosine)
    count = int(np.count_nonzero(outliers))
    if count:
        worst = float(np.max(np.abs(a.weight - b.weight)[outliers] / np.abs(b.weight)[outliers]))
        budget = int(WEIGHT_OUTLIER_FRACTION * len(b))
        note = (f"recoded.weight: {count} of {len(b)} beyond tolerance (budget {budget}), "
                f"worst relative error {worst:.3g}")
        if count > budget:
            result.fail(note)
        else:
            result.notes.append(note)
    if not np.allclose(a.dist, b.dist, rtol=DIST_RTOL):
        result.fail(f"recoded.dist: differs beyond rtol {DIST_RTOL}")


def compare_link_creation(got: HostLinkCreation, want: HostLinkCreation,
                          cosine_weight: np.ndarray | None = None) -> Comparison:
    """Full comparison: link set, then tree, then recoded links when the first two agree.

    Args:
        cosine_weight: (n/2,) C_fb per front bin (``BinTables.cosine_weight``), for the
            weights' absolute tolerance in form-factor units.
    """
    result = Comparison()
    compare_link_sets(got.links, want.links, result)
    if compare_trees(got.tree, want.tree, result) and result.mismatched_links == 0:
        compare_recoded(got.recoded, want.recoded, result, cosine_weight)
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
        scale = (float(np.max(np.abs(b))) if b.size else 0.0) or 1.0
        worst = float(np.max(np.abs(a - b))) / scale if a.size else 0.0
        if worst > rtol:
            result.fail(f"light.{name}: worst error {worst:.3g} of the maximum > {rtol}")
    return result
