"""Compact PNG plots (matplotlib, Agg): links per second, and the stage breakdown of Table 2."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from framework.core.stages import target_label
from framework.harness.results.directory import write_atomic
from framework.report.load import Measurements
from framework.report.paper import is_table2_config, paper_row, table2_ms
from framework.report.colours import (ERROR_COLOUR, ERROR_MARKER, PAPER_COLOUR, backend_colour,
                                      decades, device_dash, device_rank)
from framework.report.formats import significant


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend, imported on first use: a command that draws no
    chart never imports matplotlib (nor writes its caches)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
from framework.report.stats import stage_stats  # noqa: E402
from framework.report.tables import LINK_STAGES, _per_method, table2_point, targets  # noqa: E402

DPI = 100
# Fixed metadata: a chart drawn twice from the same archive is the same bytes.
PNG_METADATA = {"Software": None}
ERRORED = ("error", "mismatch")


def _save(figure: Any, path: Path) -> None:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight", metadata=PNG_METADATA,
                   pil_kwargs={"optimize": True})
    pyplot().close(figure)
    write_atomic(path, buffer.getvalue())


def _config_label(row: pd.Series) -> str:
    return f"{int(row['bins'])}\n{row['a_min_label']}"


def _positive(values) -> np.ndarray:
    """float values with everything not > 0 (no links, errored points) as NaN: a log axis
    draws no such point."""
    array = np.asarray(values, dtype=float)
    return np.where(array > 0, array, np.nan)


def log_decades(ax, drawn: list[np.ndarray], axis: str = "y") -> bool:
    """Puts ``ax``'s ``axis`` on a log scale spanning whole decades, with a labelled tick at
    every decade (``decades``); False, and the axis left linear, where nothing is positive."""
    span = decades(np.concatenate([np.ravel(v) for v in drawn]) if drawn else [])
    if span is None:
        return False
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

    scale, limits = (ax.set_yscale, ax.set_ylim) if axis == "y" else (ax.set_xscale, ax.set_xlim)
    scale("log")
    limits(10.0 ** span[0], 10.0 ** span[1])
    target = ax.yaxis if axis == "y" else ax.xaxis
    target.set_major_locator(LogLocator(base=10, numticks=span[1] - span[0] + 2))
    target.set_major_formatter(LogFormatterSciNotation(base=10))
    target.set_minor_locator(LogLocator(base=10, subs=np.arange(2, 10) * 0.1, numticks=100))
    target.set_minor_formatter(NullFormatter())
    return True


def mark_errors(ax, x: np.ndarray, errored: np.ndarray, colour: str, drawn: bool) -> None:
    """A cross at the foot of the axis for every errored point (``errored`` true), in the
    backend's colour: the point failed, it is not left out."""
    if not errored.any():
        return
    bottom = ax.get_ylim()[0] if drawn else 0.0
    ax.plot(x[errored], np.full(int(errored.sum()), bottom), linestyle="none",
            marker=ERROR_MARKER, markersize=7, markeredgewidth=1.5, color=colour,
            clip_on=False, zorder=5)


def _method_panel(ax, m: Measurements, per: pd.DataFrame, method: str) -> None:
    """One method's links-per-second lines, one colour per backend and one line style per
    device; errored points as crosses at the foot; a log axis of whole decades where some
    value is positive."""
    mine = per[per["method"] == method].sort_values(["bins", "a_min"], ascending=[True, False])
    configs = mine.drop_duplicates(["bins", "a_min"])[["bins", "a_min", "a_min_label"]]
    x = np.arange(len(configs))
    drawn, errors = [], []
    pairs = targets(m.summaries)
    for backend, device in pairs:
        rows = mine[(mine["backend"] == backend) & (mine["device"] == device)]
        # a run over several scenes has one point per scene of a configuration: the
        # first scene's is drawn here (growth.png draws them all against the face count)
        values = configs.merge(rows[["bins", "a_min", "Mlinks/s", "status"]]
                               .drop_duplicates(["bins", "a_min"]), how="left", on=["bins", "a_min"])
        drawn.append(_positive(values["Mlinks/s"]))
        rank = device_rank(device, [d for b, d in pairs if b == backend])
        colour = backend_colour(backend)
        ax.plot(x, drawn[-1], "o", linestyle=device_dash(rank), markersize=3, linewidth=1,
                color=colour, label=target_label(backend, device))
        errors.append((values["status"].isin(ERRORED).to_numpy(), colour))
    paper = [paper_row(int(r.bins), float(r.a_min), method) for r in configs.itertuples()]
    drawn.append(_positive([p["links_per_s"] / 1e6 if p else np.nan for p in paper]))
    ax.plot(x, drawn[-1], "D--", color=PAPER_COLOUR, markersize=3, linewidth=0.8,
            label="GTX 260 (paper)")
    ax.set_xticks(x, [_config_label(r) for _, r in configs.iterrows()], fontsize=7)
    logarithmic = log_decades(ax, drawn)
    for errored, colour in errors:
        mark_errors(ax, x, errored, colour, logarithmic)
    if any(errored.any() for errored, _ in errors):
        ax.plot([], [], linestyle="none", marker=ERROR_MARKER, color=ERROR_COLOUR,
                label="errored point")
    ax.set_title(f"{method.upper()}: links per second (bins, A_min)", fontsize=9)
    ax.set_ylabel("M links/s", fontsize=8)
    ax.tick_params(axis="y", which="both", labelsize=7)
    ax.grid(alpha=0.3, which="both")


def links_per_second(m: Measurements, path: Path) -> Path:
    """M links/s per configuration, one line per backend x device, the paper's GTX 260 dashed;
    one panel per method (log scale). A run without a measured point (every point errored)
    gets one empty panel that says so."""
    per = _per_method(m)
    methods = [mt for mt in ("ar", "iv") if (per["method"] == mt).any()]
    plt = pyplot()
    figure, axes = plt.subplots(1, max(len(methods), 1), figsize=(4.2 * max(len(methods), 1), 2.8),
                                squeeze=False)
    for ax, method in zip(axes[0], methods):
        _method_panel(ax, m, per, method)
    if methods:
        axes[0][-1].legend(fontsize=6, loc="best")
    else:
        axes[0][0].text(0.5, 0.5, "no measured point", ha="center", va="center")
        axes[0][0].set_axis_off()
    _save(figure, path)
    return path


def _stage_shares(stats: pd.DataFrame, point: str, backend: str, device: str) -> dict[str, float]:
    mine = stats[(stats["point"] == point) & (stats["backend"] == backend)
                 & (stats["device"] == device) & (stats["mode"] == "staged")]
    medians = mine.set_index("stage")["median_ms"]
    return {stage: float(medians[stage]) for _, stage in LINK_STAGES[:-1] if stage in medians}


def _paper_shares(method: str) -> dict[str, float]:
    return {stage: table2_ms(stage, method) for _, stage in LINK_STAGES[:-1]
            if table2_ms(stage, method)}


def _bar_label(point: pd.Series, backend: str, device: str, method: str) -> str:
    """``backend:device METHOD``, with the configuration where it is not the paper's."""
    label = f"{target_label(backend, device)} {method.upper()}"
    if is_table2_config(point["bins"], point["a_min"], point.get("push_down", 0)):
        return label
    return f"{label} ({int(point['bins'])} bins, {point['a_min_label']})"


def stage_bars(m: Measurements) -> list[tuple[str, dict[str, float]]]:
    """(label, median ms per stage) of link creation, staged mode at Table 2's point: per method
    the paper's GTX 260, then every backend x device that measured it."""
    stats, per = stage_stats(m.rows), _per_method(m)
    bars: list[tuple[str, dict[str, float]]] = []
    for method in ("ar", "iv"):
        bars.append((f"GTX 260 {method.upper()}", _paper_shares(method)))
        for backend, device in targets(m.summaries):
            point = table2_point(per[(per["backend"] == backend) & (per["device"] == device)],
                                 method)
            if point is not None:
                shares = _stage_shares(stats, point["point"], backend, device)
                if shares:
                    bars.append((_bar_label(point, backend, device, method), shares))
    return bars


def stage_breakdown(m: Measurements, path: Path) -> Path:
    """Stacked horizontal bars: each stage's share of link creation (staged mode, Table 2's
    point) per backend x device and method, the paper's beside them; totals in ms."""
    bars = stage_bars(m)
    stages = [(label, stage) for label, stage in LINK_STAGES[:-1]
              if any(stage in b for _, b in bars)]
    plt = pyplot()
    figure, ax = plt.subplots(figsize=(8, 0.3 * len(bars) + 1.2))
    colours = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(stages), 1)))
    labelled: set[str] = set()
    for row, (_name, values) in enumerate(bars):
        total, left = sum(values.values()), 0.0
        for colour, (label, stage) in zip(colours, stages):
            share = 100 * values.get(stage, 0.0) / total if total else 0.0
            first = stage in values and stage not in labelled
            ax.barh(row, share, left=left, color=colour, label=label if first else None)
            labelled |= {stage} if first else set()
            left += share
        ax.text(101, row, f"{significant(total)} ms", va="center", fontsize=7)
    ax.set_yticks(range(len(bars)), [name for name, _ in bars], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 115)
    ax.set_xlabel("share of link creation (%)", fontsize=8)
    ax.legend(fontsize=6, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.25), frameon=False)
    _save(figure, path)
    return path


def frame_rates(runs: list, path: Path, paper_fps: tuple[float, float]) -> Path:
    """Frames per second of every frame of ``linkbench animate`` runs (``FrameRun``), one line
    per run in its backend's colour, over the paper's band (``paper_fps``); a log axis of whole
    decades."""
    plt = pyplot()
    figure, ax = plt.subplots(figsize=(6, 3))
    drawn = [np.asarray(paper_fps, dtype=float)]
    for run in runs:
        totals = run.frames[run.frames["phase"] == "frame"]
        fps = 1e3 / totals["ms"].astype(float).to_numpy()
        drawn.append(fps)
        ax.plot(totals["frame"].to_numpy(), fps, "o-", markersize=3, linewidth=1,
                color=backend_colour(str(run.frames.iloc[0]["backend"])),
                label=f"{run.label} (median {significant(run.summary['fps_median'])})")
    ax.axhspan(*paper_fps, color=PAPER_COLOUR, alpha=0.12,
               label=f"GTX 260 (paper): {paper_fps[0]:.0f}-{paper_fps[1]:.0f} fps")
    log_decades(ax, drawn)
    ax.set_xlabel("frame", fontsize=8)
    ax.set_ylabel("fps", fontsize=8)
    ax.set_title("Frame rate of the dynamic scene (every frame rebuilt)", fontsize=9)
    ax.tick_params(labelsize=7, which="both")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, loc="best")
    _save(figure, path)
    return path
