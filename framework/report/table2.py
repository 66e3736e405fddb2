"""Table 2: per-stage milliseconds for AR and IV beside the paper's, one block per backend x
device, at 256 bins and A_min 1/1024 where measured (else the point with the most links, with
no paper figures or ratios: those hold at the paper's configuration only)."""

from __future__ import annotations

import pandas as pd

from framework.report.load import Measurements
from framework.report.paper import (PAPER_CARD, TABLE2_CONFIG, TABLE2_LINKS, is_table2_config,
                                    table2_ms)
from framework.report.stats import stage_stats
from framework.report.tables import (
    LIGHT_STAGES,
    LINK_STAGES,
    PAPER,
    RATIO,
    Block,
    Table,
    _per_method,
    table2_point,
    targets,
)

METHODS = ("ar", "iv")
ONCE_PER_FRAME = ("direct_light", "init_light")  # the others run once per bounce


def stage_stats_of(stats: pd.DataFrame, point: pd.Series, mode: str = "staged") -> pd.DataFrame:
    """The stats of one point x backend x device (a row of the per-method table), indexed by
    stage: ``mode`` where measured (staged has every stage), else the first mode present."""
    mine = stats[(stats["point"] == point["point"]) & (stats["backend"] == point["backend"])
                 & (stats["device"] == point["device"])]
    chosen = mode if (mine["mode"] == mode).any() else mine["mode"].iloc[0]
    return mine[mine["mode"] == chosen].set_index("stage")


def _bounces(stats: pd.DataFrame) -> int:
    its = [int(s[2:]) for s in stats.index if s.startswith("IT") and s[2:].isdigit()]
    return max(its, default=0)


def at_paper_config(point: pd.Series | None) -> bool:
    """Whether a per-method row was measured at the paper's Table 2 configuration."""
    return point is not None and is_table2_config(point["bins"], point["a_min"],
                                                  point.get("push_down", 0))


def _cell(stats: pd.DataFrame | None, stage: str, method: str, link_stage: bool,
          at_paper: bool) -> dict:
    """One stage's cells for one method; the paper's figure and the ratio only ``at_paper``."""
    prefix = method.upper()
    ms = iqr = None
    if stats is not None and stage in stats.index:
        ms, iqr = float(stats.at[stage, "median_ms"]), stats.at[stage, "rel_iqr"]
    paper = table2_ms(stage, method) if link_stage and at_paper else None
    ratio = ms / paper if ms is not None and paper else None
    return {f"{prefix} ms": ms, f"{prefix} IQR %": None if iqr is None else 100 * iqr,
            f"{prefix} {PAPER}": paper, f"{prefix} {RATIO}": ratio}


def _block_frame(per_method: dict[str, pd.DataFrame | None],
                 at_paper: dict[str, bool]) -> pd.DataFrame:
    bounces = max((_bounces(s) for s in per_method.values() if s is not None), default=0)
    stages = [(label, stage, True) for label, stage in LINK_STAGES]
    counted = f"{bounces} bounce{'s' if bounces != 1 else ''}"
    stages += [(label if stage in ONCE_PER_FRAME else f"{label} ({counted})", stage, False)
               for label, stage in LIGHT_STAGES]
    if bounces:
        stages.append((f"Light: {counted} (IT{bounces})", f"IT{bounces}", False))
    records = []
    for label, stage, link_stage in stages:
        record = {"stage": label}
        for method in METHODS:
            record.update(_cell(per_method.get(method), stage, method, link_stage,
                                at_paper.get(method, False)))
        if record["AR ms"] is not None or record["IV ms"] is not None:
            records.append(record)
    return pd.DataFrame(records)


def _note(method: str, point: pd.Series | None) -> str:
    if point is None:
        return f"{method.upper()}: not measured"
    where = (f"{method.upper()}: {int(point['bins'])} bins, A_min {point['a_min_label']}, "
             f"NL {int(point['NL'])}")
    if at_paper_config(point):
        return f"{where} (paper {TABLE2_LINKS[method] / 1e3:.0f}k)"
    return (f"{where}: not the paper's configuration ({TABLE2_CONFIG}), so no {PAPER} "
            "figures or ratios")


def table2(m: Measurements) -> Table:
    """Table 2 with one block per backend x device."""
    stats, per = stage_stats(m.rows), _per_method(m)
    blocks = []
    for backend, device in targets(m.summaries):
        mine = per[(per["backend"] == backend) & (per["device"] == device)]
        chosen = {method: table2_point(mine, method) for method in METHODS}
        per_method = {method: None if p is None or pd.isna(p["mode"])
                      else stage_stats_of(stats, p) for method, p in chosen.items()}
        at_paper = {method: at_paper_config(point) for method, point in chosen.items()}
        notes = [_note(method, point) for method, point in chosen.items()]
        blocks.append(Block(backend, device, _block_frame(per_method, at_paper), notes))
    notes = ["ms: median of the staged-mode repetitions (fast mode where only that ran), each "
             "stage summed over its calls in one run (the "
             "refinement rounds; light stages over the bounces); IQR %: interquartile range "
             "over the median",
             f"{PAPER}: the paper's Table 2 ({PAPER_CARD}) at {TABLE2_CONFIG}, set beside "
             "ours and divided into them only at that configuration; light stages have no "
             "paper figure"]
    return Table("table2", "Table 2: per-stage times (ms)", blocks, notes)
