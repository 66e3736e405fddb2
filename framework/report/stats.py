"""Statistics of the tidy timing rows, and the figures derived from them.

Per point x backend x device x mode x stage: n, median, min, quartiles, IQR and relative IQR of
the measured repetitions (phase ``measure``; quartiles by linear interpolation, the same as
``framework.harness.measure.repetition.relative_iqr``). Derived per point: links per second, bytes per link,
achieved bandwidth and the roofline ratio against the device's measured copy bandwidth.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from framework.harness.measure.repetition import LINK_CREATION

POINT_KEYS = ["point", "bins", "a_min", "a_min_label", "method", "push_down", "backend", "device"]
STAT_KEYS = POINT_KEYS + ["mode", "stage"]
STAT_COLUMNS = STAT_KEYS + ["n", "median_ms", "min_ms", "q1_ms", "q3_ms", "iqr_ms", "rel_iqr",
                            "timing", "bytes"]
MODE_PREFERENCE = ("fast", "refinement", "staged")


def _timings(values: pd.Series) -> str:
    return ",".join(sorted({str(v) for v in values.dropna()}))


def stage_stats(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per point x backend x device x mode x stage of the measured repetitions."""
    measured = rows[rows["phase"] == "measure"].copy()
    if measured.empty:
        return pd.DataFrame(columns=STAT_COLUMNS)
    measured["ms"] = measured["ms"].astype(float)
    measured["bytes"] = pd.to_numeric(measured["bytes"], errors="coerce")
    groups = measured.groupby(STAT_KEYS, sort=False, dropna=False)
    stats = groups["ms"].agg(n="count", median_ms="median", min_ms="min")
    stats["q1_ms"] = groups["ms"].quantile(0.25)
    stats["q3_ms"] = groups["ms"].quantile(0.75)
    stats["iqr_ms"] = stats["q3_ms"] - stats["q1_ms"]
    stats["rel_iqr"] = stats["iqr_ms"] / stats["median_ms"].replace(0.0, np.nan)
    stats["timing"] = groups["timing"].agg(_timings)
    stats["bytes"] = groups["bytes"].max()
    return stats.reset_index()[STAT_COLUMNS]


def preferred_mode(stats: pd.DataFrame, stage: str) -> pd.DataFrame:
    """The rows of ``stage``, one per point x backend x device: ``fast`` where measured, else
    ``refinement``, else ``staged`` (Table 1 reports the quickest way each backend has)."""
    chosen = stats[stats["stage"] == stage].copy()
    chosen["rank"] = chosen["mode"].map({m: i for i, m in enumerate(MODE_PREFERENCE)})
    chosen = chosen.sort_values("rank").drop_duplicates(["point", "backend", "device"])
    return chosen.drop(columns="rank")


def copy_bandwidth(rows: pd.DataFrame) -> pd.DataFrame:
    """Measured device copy bandwidth per backend x device: GB/s of the fastest probe copy."""
    probes = rows[rows["phase"] == "probe"].copy()
    if probes.empty:
        return pd.DataFrame(columns=["backend", "device", "copy_GBps"])
    probes["GBps"] = pd.to_numeric(probes["bytes"]) / probes["ms"].astype(float) / 1e6
    return probes.groupby(["backend", "device"], as_index=False)["GBps"].max().rename(
        columns={"GBps": "copy_GBps"})


def first_run_ms(rows: pd.DataFrame, stage: str = LINK_CREATION) -> pd.DataFrame:
    """The first run's time of ``stage`` (JIT, build, first allocations included)."""
    first = rows[(rows["phase"] == "first") & (rows["stage"] == stage)]
    return first.groupby(["point", "backend", "device"], as_index=False)["ms"].first().rename(
        columns={"ms": "first_ms"})


def derived(rows: pd.DataFrame, summaries: pd.DataFrame, stats: pd.DataFrame) -> pd.DataFrame:
    """Per point x backend x device: counts, link creation (preferred mode) and derived figures.

    Columns added to the summary's: mode, LC_ms, LC_min_ms, LC_rel_iqr, first_ms, timing,
    links_per_s (NL / LC), peak_MB, bytes_per_link (peak device memory / NL), lc_peak_MB and
    lc_bytes_per_link (the same during link creation alone, where recorded), lc_own_MB and
    lc_own_bytes_per_link (what link creation adds to what was in use, where recorded),
    floor_bytes_per_link
    (32 B per link plus the bins, NP x n x 16 B, per link), moved_GBps
    (bytes the backend says it moved / LC), copy_GBps, roofline (moved / copy bandwidth), and
    light_moved_GBps / light_roofline the same for the last ITK (K bounces).
    """
    lc = preferred_mode(stats, LINK_CREATION)[["point", "backend", "device", "mode", "median_ms",
                                               "min_ms", "rel_iqr", "timing", "bytes"]]
    lc = lc.rename(columns={"median_ms": "LC_ms", "min_ms": "LC_min_ms", "rel_iqr": "LC_rel_iqr"})
    table = summaries.merge(lc, on=["point", "backend", "device"], how="left")
    table = table.merge(first_run_ms(rows), on=["point", "backend", "device"], how="left")
    table = table.merge(copy_bandwidth(rows), on=["backend", "device"], how="left")
    nl = pd.to_numeric(table["NL"], errors="coerce")
    peak = pd.to_numeric(table["peak_bytes"], errors="coerce")
    lc_peak, lc_own = (pd.to_numeric(table[column], errors="coerce") if column in table
                       else pd.Series(np.nan, index=table.index)
                       for column in ("lc_peak_bytes", "lc_own_bytes"))
    table["links_per_s"] = nl / (table["LC_ms"] * 1e-3)
    table["peak_MB"] = peak / 2 ** 20
    table["lc_peak_MB"] = lc_peak / 2 ** 20
    table["bytes_per_link"] = peak / nl
    table["lc_bytes_per_link"] = lc_peak / nl
    table["lc_own_MB"] = lc_own / 2 ** 20
    table["lc_own_bytes_per_link"] = lc_own / nl
    bins_bytes = pd.to_numeric(table["MB"], errors="coerce") * 2 ** 20  # NP x n x 16 B
    table["floor_bytes_per_link"] = (32 * nl + bins_bytes) / nl
    table["moved_GBps"] = pd.to_numeric(table["bytes"], errors="coerce") / table["LC_ms"] / 1e6
    table["roofline"] = table["moved_GBps"] / table["copy_GBps"]
    table = table.drop(columns="bytes").merge(_light_traffic(stats), how="left",
                                              on=["point", "backend", "device"])
    table["light_roofline"] = table["light_moved_GBps"] / table["copy_GBps"]
    return table


def _light_traffic(stats: pd.DataFrame) -> pd.DataFrame:
    """Per point x target: the last ITK's GB/s from the bytes the backend says K bounces move."""
    its = stats[stats["stage"].str.fullmatch(r"IT\d+")].copy()
    its["k"] = its["stage"].str[2:].astype(int)
    last = its.sort_values("k").drop_duplicates(["point", "backend", "device", "mode"], keep="last")
    last = pd.concat([preferred_mode(last, stage) for stage in last["stage"].unique()]) \
        if len(last) else last
    last = last.assign(light_moved_GBps=last["bytes"] / last["median_ms"] / 1e6)
    return last[["point", "backend", "device", "light_moved_GBps"]]
