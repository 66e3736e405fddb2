"""Quality against the times of a run: the path-traced error of each configuration
(``linkbench quality``'s quality.csv) beside the link-creation and frame times that a run
directory measured for it on each backend x device, for example a GPU run.

The error depends on the configuration, not on the backend (every backend is held to the
reference by the conformance tests), so a quality.csv made on the CPU and a sweep made on a card
give the trade-off of that card: error against milliseconds there.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from framework.core.errors import ResultsError
from framework.core.safe_read import read_text
from framework.core.stages import target_label
from framework.report.load import Measurements
from framework.report.tables import _per_method

QUALITY_COLUMNS = ("bounces", "method", "bins", "a_min", "push_down", "error", "bias")
BOUNCE_COLUMNS = {1: "IT1", 2: "IT2", 3: "IT3"}


def read_quality(path: Path) -> pd.DataFrame:
    """quality.csv of ``linkbench quality --out``.

    Raises:
        ResultsError: missing, unreadable or without QUALITY_COLUMNS, naming the file.
    """
    try:
        text = read_text(path, "quality.csv of linkbench quality")
        table = pd.read_csv(io.StringIO(text))
    except FileNotFoundError:
        raise ResultsError(f"{path}: missing; expected quality.csv of linkbench quality "
                           "--out") from None
    except (OSError, ValueError) as error:
        if isinstance(error, ResultsError):
            raise
        raise ResultsError(f"{path}: not a readable CSV: {str(error).splitlines()[0][:200]}") \
            from None
    missing = [c for c in QUALITY_COLUMNS if c not in table.columns]
    if missing:
        raise ResultsError(f"{path}: columns: missing {missing}; expected quality.csv of "
                           "linkbench quality --out")
    for column in ("bounces", "bins", "push_down", "a_min", "error", "bias"):
        values = pd.to_numeric(table[column], errors="coerce")
        bad = ~np.isfinite(values.astype(float)) | (
            (values != values.round()) if column in ("bounces", "bins", "push_down") else False)
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise ResultsError(f"{path}: row {row + 2}: {column}: got "
                               f"{str(table[column].iloc[row])[:60]!r}, expected a finite "
                               f"{'integer' if column in ('bounces', 'bins', 'push_down') else 'number'}")
        table[column] = values
    return table


def quality_times(m: Measurements, quality: pd.DataFrame) -> pd.DataFrame:
    """One row per quality configuration x backend x device of the run that measured it:
    target, method, bins, a_min, a_min_label, push_down, K (bounces), error, bias, LC ms and
    frame ms (LC plus the run's time of K bounces; only K the run timed, 1-3). Configurations
    the run did not measure are left out; an empty frame where none match."""
    per = _per_method(m) if not m.summaries.empty else pd.DataFrame()
    rows = []
    for q in quality.itertuples():
        column = BOUNCE_COLUMNS.get(int(q.bounces))
        if column is None or per.empty:
            continue
        same = per[(per["method"] == q.method) & (per["bins"] == q.bins)
                   & (per["push_down"] == q.push_down)
                   & np.isclose(per["a_min"].astype(float), float(q.a_min), rtol=1e-9)]
        for r in same.itertuples():
            lc, light = r.LC, getattr(r, column)
            if pd.isna(lc) or pd.isna(light):
                continue
            rows.append({"target": target_label(r.backend, r.device), "method": q.method,
                         "bins": int(q.bins), "a_min": float(q.a_min),
                         "a_min_label": r.a_min_label, "push_down": int(q.push_down),
                         "K": int(q.bounces), "error": float(q.error), "bias": float(q.bias),
                         "LC ms": float(lc), "frame ms": float(lc) + float(light)})
    return pd.DataFrame(rows)


def quality_markdown(table: pd.DataFrame) -> str:
    """The joined table as Markdown, one row per target and configuration."""
    shown = table.assign(error=(100 * table["error"]).map("{:.1f} %".format),
                         bias=(100 * table["bias"]).map("{:+.1f} %".format),
                         **{"LC ms": table["LC ms"].map("{:.3g}".format),
                            "frame ms": table["frame ms"].map("{:.3g}".format)})
    columns = ["target", "method", "bins", "a_min_label", "push_down", "K", "error", "bias",
               "LC ms", "frame ms"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |"
              for row in shown[columns].itertuples(index=False)]
    return "\n".join(lines) + "\n"


__all__ = ["read_quality", "quality_markdown", "quality_times"]
