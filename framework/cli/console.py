"""Terminal tables: Table 1's count columns next to the paper's, with timing medians, their
noise (relative IQR) and the light's last IT column."""

from __future__ import annotations

import pandas as pd
from rich import box
from rich.table import Table

from framework.core.stages import target_label
from framework.harness.measure.repetition import LINK_CREATION
from framework.report.paper import paper_row
from framework.report.stats import MODE_PREFERENCE


def _ratio(ours: float | None, paper: float | None) -> str:
    if ours is None or paper in (None, 0) or pd.isna(ours):
        return "-"
    return f"{ours / paper:.2f}"


def _count(value: float | None) -> str:
    if value is None or pd.isna(value):
        return "-"
    return f"{value / 1e3:.1f}k" if value >= 1e4 else f"{value:.0f}"


def median_link_creation_ms(rows: pd.DataFrame) -> pd.Series:
    """Median measured link-creation ms per (point, backend, device, mode)."""
    measured = rows[(rows["phase"] == "measure") & (rows["stage"] == LINK_CREATION)]
    return measured.groupby(["point", "backend", "device", "mode"])["ms"].median()


def _noise_and_light(rows: pd.DataFrame) -> tuple[pd.Series, pd.Series, str | None]:
    """Relative IQR of link creation and median ms of the last IT stage, per (point, backend,
    device, mode); the IT stage's name (None without light rows)."""
    measured = rows[rows["phase"] == "measure"]
    keys = ["point", "backend", "device", "mode"]
    lc = measured[measured["stage"] == LINK_CREATION].groupby(keys)["ms"]
    noise = (lc.quantile(0.75) - lc.quantile(0.25)) / lc.median()
    its = sorted({s for s in measured["stage"] if s.startswith("IT") and s[2:].isdigit()},
                 key=lambda s: int(s[2:]))
    if not its:
        return noise, pd.Series(dtype=float), None
    light = measured[measured["stage"] == its[-1]].groupby(keys)["ms"].median()
    return noise, light, its[-1]


def _label(bins: int, a_min_label: str, scene: str | None = None) -> str:
    """``bins A_min``, after the scene's name in a run over several scenes."""
    return f"{scene} {bins} {a_min_label}" if scene else f"{bins} {a_min_label}"


def _rate(links: float, ms: float | None) -> str:
    if not ms or not links or pd.isna(links) or pd.isna(ms):
        return "-"
    rate = links / (ms * 1e-3)
    return f"{rate / 1e9:.2f}G" if rate >= 1e9 else f"{rate / 1e6:.1f}M"


def _lc_ms(medians: pd.Series, key: tuple) -> float | None:
    mode = next((m for m in MODE_PREFERENCE if key + (m,) in medians), None)
    return None if mode is None else float(medians[key + (mode,)])


def _method_table(method: str, rows: pd.DataFrame, medians: pd.Series) -> Table:
    """One method's rows, grouped by configuration: each backend:device beside the paper."""
    table = Table(title=f"Table 1, {method.upper()}: links and link creation (LC), ours "
                        f"beside the paper's GTX 260", box=box.SIMPLE_HEAD, show_edge=False,
                  pad_edge=False, title_justify="left")
    for column in ("backend:device", "config", "NL", "/paper", "LC ms", "links/s", "GTX 260",
                   "status"):
        table.add_column(column, justify="left" if column == "backend:device" else "right",
                         overflow="fold")
    several = "faces" in rows and rows["scene"].nunique() > 1
    order = (["faces"] if several else []) + ["bins", "a_min", "backend", "device"]
    ordered = rows.sort_values(order, ascending=[True] * several + [True, False, True, True])
    previous = None
    for s in ordered.itertuples():
        paper = paper_row(int(s.bins), float(s.a_min), s.method) or {}
        scene = s.scene if several else None
        if previous is not None and (scene, s.bins, s.a_min) != previous:
            table.add_section()
        previous = (scene, s.bins, s.a_min)
        lc = _lc_ms(medians, (s.point, s.backend, s.device))
        status = s.status if s.status == "ok" else f"[red]{s.status}[/red]"
        table.add_row(target_label(s.backend, s.device), _label(int(s.bins), s.a_min_label, scene),
                      _count(s.NL),
                      _ratio(s.NL, paper.get("NL")), "-" if lc is None else f"{lc:.2f}",
                      _rate(s.NL, lc), _rate(paper.get("NL"), paper.get("LC_ms")), status)
    return table


def summary_tables(summaries: pd.DataFrame, rows: pd.DataFrame) -> list[Table]:
    """The end-of-run summary, one narrow table per method (it fits 80 columns): per
    configuration and backend:device, NL and its ratio to the paper's, the median link-creation
    ms, links per second, the paper's links per second and the correctness status. The full
    Table 1 (NP, MB, noise, light) is ``linkbench report``'s."""
    medians = median_link_creation_ms(rows) if len(rows) else pd.Series(dtype=float)
    return [_method_table(method, summaries[summaries["method"] == method], medians)
            for method in sorted(set(summaries["method"]))]


def counts_table(summaries: pd.DataFrame, rows: pd.DataFrame) -> Table:
    """One row per point x backend x device: NP, MB, NL beside the paper's, LC and links/s
    (wide: about 150 columns; the run ends with ``summary_tables``)."""
    table = Table(title="Table 1: counts (ours / paper) and link creation")
    medians = median_link_creation_ms(rows) if len(rows) else pd.Series(dtype=float)
    noise, light, it = _noise_and_light(rows) if len(rows) else (medians, medians, None)
    for column in ("backend", "device", "bins", "A_min", "method", "NP", "paper", "MB", "paper",
                   "NL", "paper", "NL ratio", "LC ms", "IQR %", "links/s", f"{it or 'IT'} ms",
                   "status"):
        table.add_column(column, justify="right", overflow="fold")
    ordered = summaries.sort_values(["backend", "device", "method", "bins", "a_min"],
                                    ascending=[True, True, True, True, False])
    for s in ordered.itertuples():
        paper = paper_row(int(s.bins), float(s.a_min), s.method) or {}
        key = (s.point, s.backend, s.device)
        mode = next((m for m in MODE_PREFERENCE if key + (m,) in medians), None)
        lc = None if mode is None else medians[key + (mode,)]
        spread = "-" if mode is None else f"{100 * noise.get(key + (mode,), float('nan')):.1f}"
        lit = light.get(key + (mode,)) if mode is not None else None
        rate = f"{s.NL / (lc * 1e-3) / 1e6:.1f}M" if lc and s.NL and not pd.isna(s.NL) else "-"
        status = s.status if s.status == "ok" else f"[red]{s.status}[/red]"
        table.add_row(s.backend, s.device, str(s.bins), s.a_min_label, s.method,
                      _count(s.NP), _count(paper.get("NP")),
                      "-" if pd.isna(s.MB) else f"{s.MB:.2f}", f"{paper.get('MB', '-')}",
                      _count(s.NL), _count(paper.get("NL")), _ratio(s.NL, paper.get("NL")),
                      "-" if lc is None else f"{lc:.2f}", spread, rate,
                      "-" if lit is None or pd.isna(lit) else f"{lit:.2f}", status)
    return table


def make_console(stderr: bool = False):
    """A rich Console that keeps wide tables readable when output is not a terminal (unless
    ``COLUMNS`` sets the width)."""
    import os

    from rich.console import Console
    console = Console(stderr=stderr)
    if not console.is_terminal and not os.environ.get("COLUMNS"):
        console = Console(stderr=stderr, width=max(console.width, 180))
    return console
