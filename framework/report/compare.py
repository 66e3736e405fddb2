"""Comparing two measurements (run directories or pytest-benchmark JSON files), noise-aware.

Per point x backend x device x mode x stage measured in both, with ``ratio = median_B /
median_A``: ``slower`` when ratio > 1 + threshold and B's interquartile range lies wholly above
A's (q1_B > q3_A); ``faster`` when ratio < 1 / (1 + threshold) and q3_B < q1_A; else ``same``.
So a change must be larger than the threshold and than the noise of both runs. A point that was
``ok`` or ``unchecked`` in A and is ``error`` or ``mismatch`` in B is ``broken``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from framework.core.errors import ConfigError
from framework.report.load import Measurements
from framework.report.stats import stage_stats

KEYS = ["point", "backend", "device", "mode", "stage"]
GOOD = ("ok", "unchecked")
BAD = ("error", "mismatch")


@dataclass
class Comparison:
    """The outcome of ``compare``.

    Attributes:
        frame: one row per key measured in both: medians, IQRs, ratio, verdict.
        broken: points good in A and failing in B, one line each.
        counts_changed: points whose NP or NL differ, one line each.
        only_a, only_b: keys measured in one of the two only.
    """

    frame: pd.DataFrame
    broken: list[str] = field(default_factory=list)
    counts_changed: list[str] = field(default_factory=list)
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)

    @property
    def regressions(self) -> pd.DataFrame:
        return self.frame[self.frame["verdict"] == "slower"]

    @property
    def failed(self) -> bool:
        """Whether CI should fail: a slower key or a broken point."""
        return bool(len(self.regressions) or self.broken)


def verdict(row: pd.Series, threshold: float) -> str:
    """``slower``, ``faster`` or ``same`` for one joined row (see the module docstring)."""
    ratio = row["ratio"]
    if ratio > 1 + threshold and row["q1_ms_b"] > row["q3_ms_a"]:
        return "slower"
    if ratio < 1 / (1 + threshold) and row["q3_ms_b"] < row["q1_ms_a"]:
        return "faster"
    return "same"


def _label(key: tuple) -> str:
    return " ".join(str(k) for k in key)


def _status_changes(a: Measurements, b: Measurements) -> tuple[list[str], list[str]]:
    columns = ["point", "backend", "device", "status", "NP", "NL"]
    joined = a.summaries[columns].merge(b.summaries[columns], on=columns[:3],
                                        suffixes=("_a", "_b"))
    broken, changed = [], []
    for row in joined.itertuples(index=False):
        name = f"{row.backend}:{row.device} {row.point}"
        if row.status_a in GOOD and row.status_b in BAD:
            broken.append(f"{name}: {row.status_a} -> {row.status_b}")
        for count in ("NP", "NL"):
            before, after = getattr(row, f"{count}_a"), getattr(row, f"{count}_b")
            if not pd.isna(before) and not pd.isna(after) and before != after:
                changed.append(f"{name}: {count} {before:.0f} -> {after:.0f}")
    return broken, changed


def compare_runs(a: Measurements, b: Measurements, threshold: float = 0.05,
            stages: list[str] | None = None) -> Comparison:
    """Compares B against A (A is the baseline).

    Args:
        threshold: the smallest relative change that counts (0.05: 5 %).
        stages: compare only these stage names (None: every stage).
    Raises:
        ConfigError: a negative threshold.
    """
    if not threshold >= 0:
        raise ConfigError("command line", "--threshold", threshold, "a number >= 0")
    sa, sb = stage_stats(a.rows), stage_stats(b.rows)
    if stages:
        sa, sb = sa[sa["stage"].isin(stages)], sb[sb["stage"].isin(stages)]
    value_columns = ["n", "median_ms", "q1_ms", "q3_ms", "rel_iqr"]
    joined = sa[KEYS + value_columns].merge(sb[KEYS + value_columns], on=KEYS, how="outer",
                                            suffixes=("_a", "_b"), indicator=True)
    both = joined[joined["_merge"] == "both"].drop(columns="_merge").copy()
    both["ratio"] = both["median_ms_b"] / both["median_ms_a"]
    both["verdict"] = [verdict(row, threshold) for _, row in both.iterrows()] if len(both) else []
    broken, changed = _status_changes(a, b)
    only = {side: [_label(k) for k in
                   joined[joined["_merge"] == side][KEYS].itertuples(index=False)]
            for side in ("left_only", "right_only")}
    return Comparison(frame=both.reset_index(drop=True), broken=broken, counts_changed=changed,
                      only_a=only["left_only"], only_b=only["right_only"])
