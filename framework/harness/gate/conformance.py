"""Checks a backend's results against the reference backend's (tests and the sweep's gate).

Link sets are compared as sets. Float32 backends may decide a link differently where one of
the oracle's comparisons lies within float32 rounding of its threshold. Given the scene's
geometry, the gate traces every differing final link to the oracle decision it comes from
(``harness.gate.decision_trace``), re-evaluates that decision in float64 and accepts the difference
only where its margin is within the float32 bound (``harness.gate.near_ties``); a difference with
a real margin fails, whatever the count. The tree, recoded links and light are then compared
with the reference's results on the backend's links (``harness.gate.retrace``), matched link by
link: a bin or kind may differ only where the reference's float64 direction is within float32
rounding of that boundary (``harness.gate.bin_ties``). Without the
geometry (a backend against itself), differences are counted against
``LINK_MISMATCH_FRACTION`` of the links.

Weights must agree within ``WEIGHT_RTOL`` relative or ``FORM_FACTOR_ATOL`` in form-factor units
(``|dw| C_fb / pi``, the irradiance a unit of radiance brings). The only float32 weights beyond
that are slivers: senders that the receiver's plane cuts a few float32 ulps from a corner, whose
clipped polygon has no accurate float32 area; they are counted and must stay under
``WEIGHT_OUTLIER_FRACTION`` of the links (about 7e-5 of them at 256 bins, A_min 1/1024).
"""

from __future__ import annotations

import numpy as np

from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from backends.reference.scene import ReferenceScene
from framework.harness.gate.bin_ties import bin_ties
from framework.harness.gate.comparison import Comparison, HostLinkCreation
from framework.harness.gate.decision_trace import TraceTooLarge, trace_links
from framework.harness.gate.link_report import describe_link
from framework.harness.gate.retrace import retrace
from framework.harness.gate.weight_conditioning import float32_spread

__all__ = ["Comparison", "HostLinkCreation", "compare_link_creation", "compare_light",
           "compare_link_sets", "compare_recoded", "compare_trees", "weight_outliers"]

LINK_MISMATCH_FRACTION = 1e-3
WEIGHT_RTOL = 2e-4
WEIGHT_ATOL = 1e-6
FORM_FACTOR_ATOL = 1e-6
WEIGHT_OUTLIER_FRACTION = 2e-4
DIST_RTOL = 1e-5
RADIANCE_RTOL = 2e-3


def compare_link_sets(got: LinkSet, want: LinkSet, result: Comparison) -> None:
    """Set comparison without geometry; differences beyond the near-tie budget fail."""
    got_keys, want_keys = got.distinct_keys(), want.distinct_keys()
    if len(got_keys) != len(got):
        result.fail(f"links: {len(got) - len(got_keys)} duplicates")
    diff = int(np.setxor1d(got_keys, want_keys, assume_unique=True).size)
    result.mismatched_links = diff
    budget = int(LINK_MISMATCH_FRACTION * max(len(want_keys), 1))
    if diff:
        result.notes.append(f"links: {diff} differ of {len(want_keys)} (budget {budget})")
    if diff > budget:
        result.fail(f"links: {diff} differ, more than the near-tie budget {budget}")


def _example(got_set: set, want_set: set) -> tuple[int, int]:
    """One differing link: the smallest the backend alone has, else the reference alone."""
    return min(got_set - want_set) if got_set - want_set else min(want_set - got_set)


def trace_link_sets(got: HostLinkCreation, want: HostLinkCreation, geometry: SceneGeometry,
                    result: Comparison) -> HostLinkCreation | None:
    """Traces the differing links to their oracle decisions (module docstring).

    Returns:
        what to compare the rest of ``got`` with: ``want`` where the links agree, the
        reference's results on the backend's links where every difference is an accepted
        near-tie, None where the links fail (``result`` says why, with one differing link).
    """
    if got.links.same_links(want.links):
        return want
    got_set, want_set = got.links.as_set(), want.links.as_set()
    if len(got_set) != len(got.links):
        result.fail(f"links: {len(got.links) - len(got_set)} duplicates")
        return None
    diff = got_set ^ want_set
    if not diff:
        return want
    half = geometry.config.front_bins
    example = describe_link(geometry, got, want, _example(got_set, want_set), half)
    try:
        traced = trace_links(geometry, got_set, want_set,
                             got.tree if geometry.config.push_down else None)
    except TraceTooLarge as why:
        result.mismatched_links = len(diff)
        result.fail(f"links: {len(diff)} differ of {len(want_set)}, not traced ({why}); {example}")
        return None
    if traced.failure is not None:
        result.mismatched_links = len(diff)
        failed = describe_link(geometry, got, want, traced.failure.example, half)
        result.fail(f"links: {len(diff)} differ of {len(want_set)}, not a near-tie: "
                    f"{traced.failure.describe()}; {failed}")
        return None
    result.near_tie_links = len(diff)
    result.retraced = retrace(geometry, *traced.links)
    result.notes.append(f"links: {len(diff)} differ of {len(want_set)}, all from "
                        f"{len(traced.ties)} near-tie decisions within float32 rounding "
                        f"(accepted; tree, recoded links and light compared with the "
                        f"reference's on these links): {traced.ties[0].describe()}; {example}")
    return result.retraced.host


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
    return np.abs(got - want) > weight_tolerance(want, cosine)


def weight_tolerance(want: np.ndarray, cosine: np.ndarray | None) -> np.ndarray:
    """The weights' tolerance, (NL,) float64: WEIGHT_RTOL relative plus the absolute
    tolerance (FORM_FACTOR_ATOL in weight units where ``cosine`` is given, else WEIGHT_ATOL)."""
    atol = WEIGHT_ATOL if cosine is None else FORM_FACTOR_ATOL * np.pi / cosine
    return WEIGHT_RTOL * np.abs(want) + atol


def _recoded_pair(got: RecodedLinks, want: RecodedLinks, index: int) -> str:
    """Both sides' values of recoded link ``index`` (canonical order)."""
    def side(r: RecodedLinks) -> str:
        return (f"src {r.src[index]}, dst {r.dst[index]}, kind {r.kind[index]}, "
                f"weight {r.weight[index]:.6g}, dist {r.dist[index]:.6g}")
    return f"backend {side(got)}; reference {side(want)}"


def _by_link(recoded: RecodedLinks, half: int) -> tuple[RecodedLinks, np.ndarray]:
    """``recoded`` sorted by its links' (receiver, sender) compact patches, and those (NL, 2)
    pairs: a link's identity, whatever its bins."""
    pairs = np.stack([recoded.dst // half, recoded.src // half], axis=1)
    order = np.lexsort((recoded.kind, pairs[:, 1], pairs[:, 0]))
    return recoded.take(order), pairs[order]


def _bin_tie_links(got: RecodedLinks, want: RecodedLinks, half: int, geometry: SceneGeometry,
                   tree: CompactTree) -> np.ndarray:
    """(NL,) bool: the links (in the same link order) whose bins or kind differ, each only
    where the reference's float64 direction is within float32 rounding of that boundary
    (``bin_ties``)."""
    accepted = np.zeros(len(want), dtype=bool)
    index = np.flatnonzero((got.src != want.src) | (got.dst != want.dst)
                           | (got.kind != want.kind))
    if not index.size:
        return accepted
    ties = bin_ties(ReferenceScene(geometry), tree.key[want.src[index] // half],
                    tree.key[want.dst[index] // half])
    k = geometry.bins.k
    same_kind = got.kind[index] == want.kind[index]
    ok = (((got.dst[index] == want.dst[index])
           | (ties.receiver & _adjacent(got.dst[index] % half, want.dst[index] % half, k)))
          & (same_kind | ties.kind)
          & ((got.src[index] == want.src[index]) | ties.kind
             | (ties.sender & _adjacent(got.src[index] % half, want.src[index] % half, k))))
    accepted[index[ok]] = True
    return accepted


def _adjacent(fb_a: np.ndarray, fb_b: np.ndarray, k: int) -> np.ndarray:
    """(N,) bool: front bins ``fb = band * 2k + sector`` at most one band and one sector
    apart (sectors around the circle): the bins a direction on their boundary may take."""
    band = np.abs(fb_a // (2 * k) - fb_b // (2 * k))
    sector = np.abs(fb_a % (2 * k) - fb_b % (2 * k))
    return (band <= 1) & (np.minimum(sector, 2 * k - sector) <= 1)


def compare_recoded(got: RecodedLinks, want: RecodedLinks, result: Comparison,
                    cosine_weight: np.ndarray | None = None, geometry: SceneGeometry | None = None,
                    tree: CompactTree | None = None) -> None:
    """Recoded links matched by their links (compact sender and receiver patches; without
    ``cosine_weight`` in canonical order): bins and kinds exactly, weight and dist within
    tolerance (only meaningful when the link sets and trees agree).

    Args:
        cosine_weight: (n/2,) C_fb per front bin, for the weights' absolute tolerance.
        geometry, tree: the scene's geometry and the compact tree both sides share; given, a
            bin or kind that differs only where the direction is within float32 rounding of
            its boundary is accepted (``bin_ties``; the link's weight, which follows its bins,
            is then not compared), and a weight beyond tolerance but within its form factor's
            float32 spread (``weight_conditioning``) is accepted; only the rest count against
            the budget.
    """
    if len(got) != len(want):
        result.fail(f"recoded: {len(got)} links vs {len(want)}")
        return
    accepted = np.zeros(len(want), dtype=bool)
    if cosine_weight is None:
        a, b = got.take(got.order()), want.take(want.order())
    else:
        half = cosine_weight.shape[0]
        (a, pairs_a), (b, pairs_b) = _by_link(got, half), _by_link(want, half)
        wrong = np.flatnonzero(np.any(pairs_a != pairs_b, axis=1))
        if wrong.size:
            result.fail(f"recoded: {wrong.size} of {len(b)} links' patches differ; first: "
                        f"{_recoded_pair(a, b, int(wrong[0]))}")
            return
        if geometry is not None and tree is not None:
            accepted = _bin_tie_links(a, b, half, geometry, tree)
    if accepted.any():
        first = int(np.flatnonzero(accepted)[0])
        result.notes.append(f"recoded bins: {int(accepted.sum())} of {len(b)} links differ, "
                            f"each within float32 rounding of a bin boundary or of the "
                            f"sender's facing (accepted; their weights not compared); first: "
                            f"{_recoded_pair(a, b, first)}")
    for name in ("src", "dst", "kind"):
        wrong = np.flatnonzero((getattr(a, name) != getattr(b, name)) & ~accepted)
        if wrong.size:
            result.fail(f"recoded.{name}: {wrong.size} of {len(b)} differ; first: "
                        f"{_recoded_pair(a, b, int(wrong[0]))}")
    _compare_weights(a, b, result, cosine_weight, geometry, tree, accepted)
    if not np.allclose(a.dist, b.dist, rtol=DIST_RTOL):
        result.fail(f"recoded.dist: differs beyond rtol {DIST_RTOL}")


def _compare_weights(a: RecodedLinks, b: RecodedLinks, result: Comparison,
                     cosine_weight: np.ndarray | None, geometry: SceneGeometry | None,
                     tree: CompactTree | None, accepted: np.ndarray) -> None:
    """Weights of the links in the same order, but those ``accepted`` (bin ties)."""
    cosine = None
    if cosine_weight is not None:
        cosine = cosine_weight[b.dst % cosine_weight.shape[0]]
    outliers = weight_outliers(a.weight, b.weight, cosine) & ~accepted
    conditioned = 0
    if geometry is not None and tree is not None and outliers.any():
        index = np.flatnonzero(outliers)
        spread = float32_spread(geometry, tree, b.src[index], b.dst[index])
        allowed = spread + weight_tolerance(b.weight[index],
                                            None if cosine is None else cosine[index])
        explained = np.abs(a.weight[index] - b.weight[index]) <= allowed
        outliers[index[explained]] = False
        conditioned = int(np.count_nonzero(explained))
    if conditioned:
        result.notes.append(f"recoded.weight: {conditioned} of {len(b)} beyond tolerance but "
                            f"within their form factor's float32 spread (accepted)")
    count = int(np.count_nonzero(outliers))
    if count:
        with np.errstate(divide="ignore", invalid="ignore"):
            relative = np.abs(a.weight - b.weight) / np.abs(b.weight)
        worst = int(np.flatnonzero(outliers)[np.argmax(relative[outliers])])
        budget = int(WEIGHT_OUTLIER_FRACTION * len(b))
        note = (f"recoded.weight: {count} of {len(b)} beyond tolerance (budget {budget}), "
                f"worst relative error {relative[worst]:.3g}: {_recoded_pair(a, b, worst)}")
        if count > budget:
            result.fail(note)
        else:
            result.notes.append(note)


def compare_link_creation(got: HostLinkCreation, want: HostLinkCreation,
                          cosine_weight: np.ndarray | None = None,
                          geometry: SceneGeometry | None = None) -> Comparison:
    """Full comparison: link set, then tree, then recoded links when the first two agree.

    Args:
        cosine_weight: (n/2,) C_fb per front bin (``BinTables.cosine_weight``), for the
            weights' absolute tolerance in form-factor units.
        geometry: the scene's geometry; given, differing links are traced to their oracle
            decisions (``trace_link_sets``) instead of counted against a budget.
    """
    result = Comparison()
    if geometry is None:
        compare_link_sets(got.links, want.links, result)
        expected = want if result.mismatched_links == 0 else None
    else:
        cosine_weight = geometry.bins.cosine_weight if cosine_weight is None else cosine_weight
        expected = trace_link_sets(got, want, geometry, result)
    if expected is None:
        compare_trees(got.tree, want.tree, result)
        return result
    if expected is not want and not expected.links.same_links(got.links):
        result.fail("links: the reference on the traced decisions does not give the "
                    "backend's pushed-down links")
        return result
    if compare_trees(got.tree, expected.tree, result):
        compare_recoded(got.recoded, expected.recoded, result, cosine_weight, geometry,
                        expected.tree)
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
