"""Growth with the number of faces: link creation's time, links, patches and memory against the
face count F of a run over several scenes (a scenario's ``scenes:``), per backend x device and
configuration, with the growth exponents fitted (least squares of log y on log F, and of log
LC on log NL).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from framework.core.stages import target_label
from framework.harness.measure.repetition import LINK_CREATION
from framework.report.colours import backend_colour, device_dash, device_rank
from framework.report.load import Measurements
from framework.report.stats import preferred_mode, stage_stats
from framework.report.tables import Block, Table, targets

COLUMNS = ("scene", "F", "NP", "NL", "LC ms", "peak MiB")
CONFIG = ["method", "bins", "a_min_label", "push_down"]


def exponent(x, y) -> float:
    """The slope of the least-squares line of log y on log x over the points where both are
    positive and finite; NaN with fewer than two distinct x."""
    x, y = (pd.to_numeric(pd.Series(np.ravel(v)), errors="coerce").to_numpy(float, na_value=np.nan)
            for v in (x, y))
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if np.unique(x[keep]).size < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[keep]), np.log(y[keep]), 1)[0])


def growth_points(m: Measurements) -> pd.DataFrame:
    """One row per point x backend x device of a run that records face counts: its scene, F,
    NP, NL, LC ms (median, preferred mode) and link creation's peak memory (MiB); empty for a
    run of an older schema (no ``faces`` column)."""
    s = m.summaries
    if "faces" not in s or s["faces"].isna().all():
        return pd.DataFrame(columns=[*COLUMNS, "backend", "device", *CONFIG])
    lc = preferred_mode(stage_stats(m.rows), LINK_CREATION)[["point", "backend", "device",
                                                             "median_ms"]]
    table = s.merge(lc, on=["point", "backend", "device"], how="left")
    peak = table["lc_peak_bytes"] if "lc_peak_bytes" in table else table["peak_bytes"]
    return pd.DataFrame({
        "scene": table["scene"], "F": table["faces"].astype("Int64"), "NP": table["NP"],
        "NL": table["NL"], "LC ms": table["median_ms"],
        "peak MiB": pd.to_numeric(peak, errors="coerce") / 2 ** 20, "backend": table["backend"],
        "device": table["device"], **{c: table[c] for c in CONFIG}})


def _exponent_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """The fitted exponents against F over every scene and over the larger half (F at least
    the median F, where fixed costs weigh least), and of LC against NL."""
    text = lambda v: "-" if np.isnan(v) else f"{v:.2f}"
    upper = frame[frame["F"].astype(float) >= frame["F"].astype(float).median()]
    rows = [{"scene": label, "F": "1", **{c: text(exponent(part["F"], part[c]))
                                          for c in ("NP", "NL", "LC ms", "peak MiB")}}
            for label, part in (("exponent vs F", frame), ("exponent vs F, larger half", upper))]
    rows.append({"scene": "exponent vs NL", "F": "-", "NP": "-", "NL": "1",
                 "LC ms": text(exponent(frame["NL"], frame["LC ms"])), "peak MiB": "-"})
    return pd.DataFrame(rows)


def _number(value: float) -> str:
    """4 significant digits, never in e-notation (11329.8 is 11330)."""
    if pd.isna(value):
        return "-"
    return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.4g}"


def _shown(frame: pd.DataFrame) -> pd.DataFrame:
    shown = frame.sort_values("F")[list(COLUMNS)].copy()
    shown["LC ms"] = shown["LC ms"].map(_number)
    shown["peak MiB"] = shown["peak MiB"].map(_number)
    shown = shown.astype(object).where(shown.notna(), "-")
    shown["F"] = [str(int(v)) if v != "-" else v for v in shown["F"]]
    return pd.concat([shown, _exponent_rows(frame)], ignore_index=True)


def growth_table(m: Measurements) -> Table:
    """One block per backend x device x configuration: the scenes by face count, then the
    fitted exponents of NP, NL, LC and memory against F and of LC against NL."""
    points = growth_points(m)
    blocks = []
    for backend, device in targets(points) if not points.empty else []:
        mine = points[(points["backend"] == backend) & (points["device"] == device)]
        for config, frame in mine.groupby(CONFIG, sort=True):
            method, bins, a_min, push = config
            blocks.append(Block(backend, device, _shown(frame), heading=(
                f"{target_label(backend, device)}: {method.upper()}, {bins} bins, "
                f"A_min {a_min}, push-down {push}")))
    notes = ["F: faces of the scene (lights are not faces); LC: median link-creation ms; peak "
             "MiB: link creation's peak device memory.",
             "exponent vs F: slope of the least-squares line of log(column) on log(F), over every "
             "scene and over the larger half (F at least the median); exponent vs NL: the same "
             "of log(LC) on log(NL). The root round alone would grow as F^2 (F (F - 1) pairs)."]
    return Table("growth", "Growth with the number of faces", blocks, notes)


def growth_chart(m: Measurements, path: Path) -> Path:
    """LC ms and NL against F (log-log), one colour per backend and one line style per device,
    the fitted exponent in each line's label; one panel that says so for a run without face
    counts over several scenes."""
    from framework.report.plots import _save, log_decades, pyplot

    points = growth_points(m).dropna(subset=["F"])
    plt = pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(8.4, 2.9), squeeze=False)
    pairs = targets(points) if not points.empty else []
    for ax, column, label in ((axes[0][0], "LC ms", "link creation ms"), (axes[0][1], "NL", "links")):
        drawn = []
        for backend, device in pairs:
            rank = device_rank(device, [d for b, d in pairs if b == backend])
            mine = points[(points["backend"] == backend) & (points["device"] == device)]
            for config, frame in mine.groupby(CONFIG, sort=True):
                frame = frame.sort_values("F")
                x, y = frame["F"].astype(float).to_numpy(), pd.to_numeric(frame[column]).to_numpy(float)
                drawn.append(y)
                ax.plot(x, y, "o", linestyle=device_dash(rank), markersize=3, linewidth=1,
                        color=backend_colour(backend),
                        label=f"{target_label(backend, device)} {config[0]} n{config[1]} "
                              f"(F^{exponent(x, y):.2f})")
        if not drawn:
            ax.text(0.5, 0.5, "no run over several scenes", ha="center", va="center")
            ax.set_axis_off()
            continue
        log_decades(ax, drawn)
        log_decades(ax, [points["F"].astype(float).to_numpy()], axis="x")
        ax.set_xlabel("faces F", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.set_title(f"{label} against faces", fontsize=9)
        ax.tick_params(which="both", labelsize=7)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6, loc="best")
    _save(figure, path)
    return path
