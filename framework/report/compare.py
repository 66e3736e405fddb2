"""Comparing two measurements (run directories or pytest-benchmark JSON files) from the samples.

Per point x backend x device x mode x stage measured in both, ``ratio = median_B / median_A`` of
the metric (ms, links per second or GB/s) and a Mann-Whitney U test of the repetitions
(``framework.report.significance``), with Benjamini-Hochberg at ``alpha`` over the keys whose
ratio is beyond the threshold:

- ``slower`` / ``faster``: the test finds a difference and the ratio's 95 % interval (the
  Hodges-Lehmann interval of the pairwise ratios) lies wholly beyond the threshold (for ms,
  above 1 + threshold is slower; for rates, below 1 / (1 + threshold));
- ``same``: the ratio is within the threshold (whether or not the test finds a difference);
- ``undecided``: the ratio is beyond the threshold but the test does not find a difference or
  the interval reaches the threshold, or there are too few repetitions for the test ever to
  find one (``note`` says how many would).

A point that was ``ok`` or ``unchecked`` in A and is ``error`` or ``mismatch`` in B is
``broken``. ``failed`` (exit 1) is a slower key or a broken point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from framework.core.errors import ConfigError, ResultsError
from framework.core.stages import target_label
from framework.report.compare_context import busy_warnings, context_differences
from framework.report.load import Measurements
from framework.report.significance import (
    benjamini_hochberg,
    mann_whitney_p,
    ratio_interval,
    repetitions_needed,
    smallest_p,
)

KEYS = ["point", "backend", "device", "mode", "stage"]
GOOD = ("ok", "unchecked")
BAD = ("error", "mismatch")
VERDICTS = ("slower", "faster", "same", "undecided")
# metric -> whether larger is better
METRICS = {"ms": False, "links_per_s": True, "GBps": True}
ALPHA = 0.05


@dataclass
class Comparison:
    """The outcome of ``compare``.

    Attributes:
        frame: one row per key measured in both: n, medians, IQRs, ratio, p, verdict, note.
        broken: points good in A and failing in B, one line each.
        counts_changed: points whose NP or NL differ, one line each.
        only_a, only_b: keys measured in one of the two only.
        differences: what differs between the two runs' cards, drivers, clocks and measure
            settings, one line each (the comparison may not be fair).
        warnings: runs made on a busy machine, one line each.
        commits: (A's commit, B's commit).
    """

    frame: pd.DataFrame
    broken: list[str] = field(default_factory=list)
    counts_changed: list[str] = field(default_factory=list)
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)
    differences: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    commits: tuple[str, str] = ("-", "-")

    @property
    def regressions(self) -> pd.DataFrame:
        return self.frame[self.frame["verdict"] == "slower"]

    @property
    def failed(self) -> bool:
        """Whether CI should fail: a slower key or a broken point."""
        return bool(len(self.regressions) or self.broken)


def _label(key: tuple) -> str:
    return " ".join(str(k) for k in key)


def _status_changes(a: Measurements, b: Measurements) -> tuple[list[str], list[str]]:
    columns = ["point", "backend", "device", "status", "NP", "NL"]
    joined = a.summaries[columns].merge(b.summaries[columns], on=columns[:3],
                                        suffixes=("_a", "_b"))
    broken, changed = [], []
    for row in joined.itertuples(index=False):
        name = f"{target_label(row.backend, row.device)} {row.point}"
        if row.status_a in GOOD and row.status_b in BAD:
            broken.append(f"{name}: {row.status_a} -> {row.status_b}")
        for count in ("NP", "NL"):
            before, after = getattr(row, f"{count}_a"), getattr(row, f"{count}_b")
            if not pd.isna(before) and not pd.isna(after) and before != after:
                changed.append(f"{name}: {count} {before:.0f} -> {after:.0f}")
    return broken, changed


def metric_samples(m: Measurements, metric: str) -> pd.DataFrame:
    """The measured repetitions of ``m`` as KEYS + ``value`` in ``metric``.

    Raises:
        ResultsError: no measured repetition, or a time that is not a finite positive number.
    """
    rows = m.rows[m.rows["phase"] == "measure"].copy()
    if rows.empty:
        raise ResultsError(f"{m.source}: no measured timing rows (phase 'measure'); nothing "
                           "to compare")
    rows["ms"] = pd.to_numeric(rows["ms"], errors="coerce").astype(float)
    bad = rows[~np.isfinite(rows["ms"]) | (rows["ms"] <= 0)]
    if len(bad):
        first = bad.iloc[0]
        raise ResultsError(f"{m.source}: rows: ms of {target_label(first['backend'], first['device'])} "
                           f"{first['point']} {first['mode']} {first['stage']} is "
                           f"{first['ms']!r}, expected a finite time > 0")
    if metric == "ms":
        values = rows["ms"]
    elif metric == "links_per_s":
        nl = m.summaries[["point", "backend", "device", "NL"]]
        rows = rows.merge(nl, on=["point", "backend", "device"], how="inner")
        values = pd.to_numeric(rows["NL"], errors="coerce") / (rows["ms"] * 1e-3)
    else:
        values = pd.to_numeric(rows["bytes"], errors="coerce") / rows["ms"] / 1e6
    samples = rows[KEYS].assign(value=values.to_numpy()).dropna(subset=["value"])
    if samples.empty:
        raise ResultsError(f"{m.source}: no measured row gives {metric} (links per second needs "
                           "NL, GB/s the bytes a backend reports)")
    return samples


def _check_options(threshold: float, metric: str, stages: list[str] | None,
                   a: pd.DataFrame, b: pd.DataFrame) -> None:
    if not threshold >= 0:
        raise ConfigError("command line", "--threshold", threshold, "a number >= 0")
    known = sorted(set(a["stage"]) | set(b["stage"]))
    for stage in stages or []:
        if stage not in known:
            raise ConfigError("command line", "--stage", stage, f"one of {known}")


def _key_stats(samples_a: np.ndarray, samples_b: np.ndarray) -> dict[str, float]:
    qa, qb = np.percentile(samples_a, [25, 50, 75]), np.percentile(samples_b, [25, 50, 75])
    return {"n_a": samples_a.size, "n_b": samples_b.size, "median_a": qa[1], "median_b": qb[1],
            "rel_iqr_a": (qa[2] - qa[0]) / qa[1], "rel_iqr_b": (qb[2] - qb[0]) / qb[1],
            "ratio": qb[1] / qa[1], "p": mann_whitney_p(samples_a, samples_b),
            "decidable": smallest_p(samples_a.size, samples_b.size) <= ALPHA,
            **dict(zip(("ratio_low", "ratio_high"), ratio_interval(samples_a, samples_b, ALPHA)))}


def _beyond(ratio: float, threshold: float, larger_is_better: bool) -> tuple[bool, bool]:
    """(worse, better) by more than the threshold."""
    high, low = ratio > 1 + threshold, ratio < 1 / (1 + threshold)
    return (low, high) if larger_is_better else (high, low)


def _verdict(row: pd.Series, threshold: float, larger_is_better: bool, needed: int,
             tested: int) -> tuple[str, str]:
    """(verdict, note) of one key whose ``significant`` column is set."""
    worse, better = _beyond(row["ratio"], threshold, larger_is_better)
    if not (worse or better):
        return "same", ""
    if not row["decidable"]:
        return "undecided", (f"too few repetitions ({row['n_a']:.0f} and {row['n_b']:.0f}); "
                             f"{needed} each would do")
    if not row["significant"]:
        return "undecided", (f"not significant (p {row['p']:.2g}, false discoveries controlled "
                             f"over {tested} keys); more repetitions would tell")
    low, high = _beyond(row["ratio_low"], threshold, larger_is_better), \
        _beyond(row["ratio_high"], threshold, larger_is_better)
    if not (low[0] and high[0]) and not (low[1] and high[1]):
        return "undecided", (f"the ratio's {100 * (1 - ALPHA):.0f} % interval "
                             f"[{row['ratio_low']:.3g}, {row['ratio_high']:.3g}] reaches the "
                             "threshold; more repetitions would tell")
    return ("slower" if worse else "faster"), ""


def judge(frame: pd.DataFrame, threshold: float, metric: str = "ms",
          alpha: float = ALPHA) -> pd.DataFrame:
    """Adds ``significant``, ``verdict`` and ``note`` to per-key statistics (``_key_stats``).

    The rank test is applied to the keys whose ratio is beyond the threshold and that have
    enough repetitions, with Benjamini-Hochberg over those keys at ``alpha``: a key within the
    threshold is ``same`` whatever its p-value, so only the candidates share the error budget.
    """
    frame = frame.copy()
    larger = METRICS[metric]
    beyond = np.array([any(_beyond(r, threshold, larger)) for r in frame["ratio"]], dtype=bool)
    tested = beyond & frame["decidable"].astype(bool).to_numpy()
    frame["significant"] = False
    if tested.any():
        frame.loc[tested, "significant"] = benjamini_hochberg(frame.loc[tested, "p"].to_numpy(),
                                                              alpha)
    needed = repetitions_needed(alpha)
    judged = [_verdict(row, threshold, larger, needed, int(tested.sum()))
              for _, row in frame.iterrows()]
    # as text even when no key is in both (a run against a benchmark of other points)
    frame["verdict"] = pd.Series([v for v, _ in judged], index=frame.index, dtype=object)
    frame["note"] = pd.Series([n for _, n in judged], index=frame.index, dtype=object)
    return frame


def too_few_line(frame: pd.DataFrame, alpha: float = ALPHA) -> str | None:
    """One line where keys are undecided for too few repetitions (a ``judge``d frame): how
    many, the fewest repetitions found in each run, and how many the test needs; else None."""
    few = frame[frame["note"].str.startswith("too few")]
    if few.empty:
        return None
    needed = repetitions_needed(alpha)
    return (f"{len(few)} of {len(frame)} keys undecided: too few repetitions to decide "
            f"(as few as {few['n_a'].min():.0f} in A and {few['n_b'].min():.0f} in B; the rank "
            f"test needs {needed} a side at p {alpha:g}): measure both runs with "
            f"measure.repeats {needed} or more")


def compare_runs(a: Measurements, b: Measurements, threshold: float = 0.05,
                 stages: list[str] | None = None, metric: str = "ms") -> Comparison:
    """Compares B against A (A is the baseline).

    Args:
        threshold: the smallest relative change that counts (0.05: 5 %).
        stages: compare only these stage names (None: every stage).
        metric: ``ms``, ``links_per_s`` (NL / time) or ``GBps`` (bytes moved / time).
    Raises:
        ConfigError: a negative threshold, an unknown metric or a stage neither run has.
        ResultsError: a run without measured rows, or with a time that is not finite.
    """
    if metric not in METRICS:
        raise ConfigError("command line", "--metric", metric, f"one of {list(METRICS)}")
    sa, sb = metric_samples(a, metric), metric_samples(b, metric)
    _check_options(threshold, metric, stages, sa, sb)
    if stages:
        sa, sb = sa[sa["stage"].isin(stages)], sb[sb["stage"].isin(stages)]
    ga, gb = sa.groupby(KEYS)["value"], sb.groupby(KEYS)["value"]
    keys_a, keys_b = set(ga.groups), set(gb.groups)
    both = sorted(keys_a & keys_b)
    records = [{**dict(zip(KEYS, key)), **_key_stats(ga.get_group(key).to_numpy(),
                                                     gb.get_group(key).to_numpy())}
               for key in both]
    frame = pd.DataFrame(records, columns=KEYS + list(_key_stats(np.ones(1), np.ones(1))))
    frame = judge(frame, threshold, metric)
    broken, changed = _status_changes(a, b)
    differences, commits = context_differences(a, b)
    return Comparison(frame=frame.reset_index(drop=True), broken=broken, counts_changed=changed,
                      only_a=[_label(k) for k in sorted(keys_a - keys_b)],
                      only_b=[_label(k) for k in sorted(keys_b - keys_a)],
                      differences=differences, warnings=busy_warnings(a, b), commits=commits)
