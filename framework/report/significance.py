"""The statistics behind ``compare``'s verdicts: a rank test and a false-discovery control.

The Mann-Whitney U test asks whether one run's repetitions tend to be larger than the other's,
from their ranks alone, so an outlier weighs no more than any other sample and no distribution
is assumed. Its p-value is exact (the permutation distribution of U) for small samples without
ties, else the normal approximation with the tie and continuity corrections. A comparison tests
many stages at once; Benjamini-Hochberg keeps the expected share of false "changed" verdicts at
``alpha`` over all of them, so that two identical runs do not differ somewhere by chance.
"""

from __future__ import annotations

import functools
import math

import numpy as np

EXACT_MAX_PRODUCT = 400  # n_a * n_b up to which the exact distribution is computed


@functools.lru_cache(maxsize=None)
def _u_counts(n: int, m: int) -> np.ndarray:
    """Number of orderings of n + m distinct values giving each U = 0 .. n m, (n m + 1,) float."""
    if n == 0 or m == 0:
        return np.ones(1)
    counts = np.zeros(n * m + 1)
    with_last_of_a = _u_counts(n - 1, m)  # the largest value is a's: it beats all m of b
    counts[m:m + with_last_of_a.size] += with_last_of_a
    with_last_of_b = _u_counts(n, m - 1)
    counts[:with_last_of_b.size] += with_last_of_b
    return counts


def _ranks(values: np.ndarray) -> np.ndarray:
    """Ranks 1..N of ``values``, tied values given their mean rank."""
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    mean_rank = np.cumsum(counts) - (counts - 1) / 2
    return mean_rank[inverse]


def mann_whitney_p(a: np.ndarray | list[float], b: np.ndarray | list[float]) -> float:
    """Two-sided p-value of the Mann-Whitney U test of samples ``a`` and ``b`` (1-D floats).

    Returns:
        1.0 where either sample is empty.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n, m = a.size, b.size
    if n == 0 or m == 0:
        return 1.0
    values = np.concatenate([a, b])
    ranks = _ranks(values)
    u = float(ranks[:n].sum() - n * (n + 1) / 2)
    ties = np.unique(values, return_counts=True)[1]
    if n * m <= EXACT_MAX_PRODUCT and (ties == 1).all():
        counts = _u_counts(n, m)
        total = counts.sum()
        low = counts[:int(round(u)) + 1].sum() / total
        high = counts[int(round(u)):].sum() / total
        return float(min(1.0, 2 * min(low, high)))
    mean = n * m / 2
    tie_term = float(((ties ** 3) - ties).sum()) / ((n + m) * (n + m - 1))
    variance = n * m / 12 * ((n + m + 1) - tie_term)
    if variance <= 0:
        return 1.0
    z = (abs(u - mean) - 0.5) / math.sqrt(variance)
    return float(min(1.0, math.erfc(max(z, 0.0) / math.sqrt(2))))


def smallest_p(n: int, m: int) -> float:
    """The smallest two-sided p-value samples of sizes n and m can give (complete separation,
    no ties): 2 / C(n + m, n)."""
    if n == 0 or m == 0:
        return 1.0
    return min(1.0, 2 / math.comb(n + m, n))


def repetitions_needed(alpha: float) -> int:
    """The fewest repetitions per run with which the test can reach ``alpha`` at all."""
    k = 1
    while smallest_p(k, k) > alpha:
        k += 1
    return k


def benjamini_hochberg(pvalues: np.ndarray | list[float], alpha: float) -> np.ndarray:
    """Which of ``pvalues`` are discoveries at false-discovery rate ``alpha``, (N,) bool."""
    p = np.asarray(pvalues, dtype=float)
    if p.size == 0:
        return np.zeros(0, dtype=bool)
    order = np.argsort(p)
    limits = alpha * np.arange(1, p.size + 1) / p.size
    passing = np.flatnonzero(p[order] <= limits)
    rejected = np.zeros(p.size, dtype=bool)
    if passing.size:
        rejected[order[:passing[-1] + 1]] = True
    return rejected


def _rank_bound(n: int, m: int, alpha: float) -> int:
    """The largest k with P(U < k) <= alpha / 2 (0: no interval at this level)."""
    if n * m <= EXACT_MAX_PRODUCT:
        cumulative = np.cumsum(_u_counts(n, m)) / math.comb(n + m, n)
        return int(np.count_nonzero(cumulative <= alpha / 2))
    z = math.sqrt(2) * _inverse_erfc(alpha)
    return max(0, int(math.floor(n * m / 2 - z * math.sqrt(n * m * (n + m + 1) / 12))))


def _inverse_erfc(p: float) -> float:
    """x with erfc(x) = p (bisection; 0 < p < 1)."""
    low, high = 0.0, 10.0
    for _ in range(100):
        middle = (low + high) / 2
        low, high = (middle, high) if math.erfc(middle) > p else (low, middle)
    return (low + high) / 2


def ratio_interval(a: np.ndarray | list[float], b: np.ndarray | list[float],
                   alpha: float) -> tuple[float, float]:
    """Distribution-free 1 - ``alpha`` confidence interval of the ratio B / A (positive
    samples): the order statistics of the n m pairwise ratios b_j / a_i that the
    Mann-Whitney distribution gives (the Hodges-Lehmann interval, on a log scale).

    Returns:
        (low, high); (0, inf) where the samples are too few for that confidence.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    k = _rank_bound(a.size, b.size, alpha) if a.size and b.size else 0
    if k == 0:
        return 0.0, math.inf
    ratios = np.sort((b[None, :] / a[:, None]).ravel())
    return float(ratios[k - 1]), float(ratios[ratios.size - k])
