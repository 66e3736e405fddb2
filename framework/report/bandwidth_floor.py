"""How far each link-creation stage is from the bandwidth floor: the bytes the stage must move
(``framework.harness.models.traffic.link_creation_bytes``, from the run's queue lengths and counts) over the
device's measured copy bandwidth, beside the measured time, at Table 2's point."""

from __future__ import annotations

import pandas as pd

from framework.harness.measure.repetition import LINK_CREATION
from framework.harness.models.traffic import link_creation_bytes
from framework.report.load import Measurements
from framework.report.stats import stage_stats
from framework.report.table2 import METHODS, stage_stats_of
from framework.report.tables import LINK_STAGES, Block, Table, _per_method, table2_point, targets

FAST_ROW = "Link creation, fast mode"


def stage_bytes(point: pd.Series) -> dict[str, int] | None:
    """Bytes per stage at one point, or None where the run did not record its queue lengths
    (fast mode only, an older run) or used push-down (not in the model)."""
    lengths = point.get("queue_lengths")
    if not isinstance(lengths, str) or not lengths or point["push_down"] != 0:
        return None
    recoded = int(point["NL_before_reduction"])
    return link_creation_bytes([int(n) for n in lengths.split(";")], refined_links=recoded,
                               tree_size=int(point["tree_size"]),
                               num_patches=int(point["NP"]), recoded_links=recoded,
                               method_iv=point["method"] == "iv")


def _cells(method: str, ms: float | None, moved: int | None, gbps: float) -> dict:
    prefix = method.upper()
    floor = moved / (gbps * 1e6) if moved is not None and gbps > 0 else None
    return {f"{prefix} ms": ms, f"{prefix} MB": None if moved is None else moved / 2 ** 20,
            f"{prefix} floor ms": floor,
            f"{prefix} x floor": ms / floor if ms is not None and floor else None}


def _method_cells(stats: pd.DataFrame | None, point: pd.Series | None,
                  method: str) -> dict[str, dict]:
    """Row label -> cells for one method."""
    moved = stage_bytes(point) if point is not None else None
    if stats is None or moved is None or pd.isna(point.get("copy_GBps")):
        return {}
    gbps = float(point["copy_GBps"])
    total = sum(moved.values())
    cells = {label: _cells(method, float(stats.at[stage, "median_ms"]), moved.get(stage), gbps)
             for label, stage in LINK_STAGES if stage in moved and stage in stats.index}
    if LINK_CREATION in stats.index:
        cells["Total"] = _cells(method, float(stats.at[LINK_CREATION, "median_ms"]), total, gbps)
    if point["mode"] == "fast":
        cells[FAST_ROW] = _cells(method, float(point["LC_ms"]), total, gbps)
    return cells


def _frame(per_method: dict[str, dict[str, dict]]) -> pd.DataFrame:
    labels = [label for label, _ in LINK_STAGES] + ["Total", FAST_ROW]
    records = []
    for label in dict.fromkeys(labels):
        if any(label in cells for cells in per_method.values()):
            record = {"stage": label}
            for method in METHODS:
                record.update(per_method.get(method, {}).get(label) or _cells(method, None, None, 0))
            records.append(record)
    return pd.DataFrame(records)


def floor_table(m: Measurements) -> Table:
    """Per backend x device: each stage's ms, the MB it must move, the floor ms at the copy
    bandwidth, and how many times the floor the measurement is."""
    stats, per = stage_stats(m.rows), _per_method(m)
    blocks = []
    for backend, device in targets(m.summaries):
        mine = per[(per["backend"] == backend) & (per["device"] == device)]
        chosen = {method: table2_point(mine, method) for method in METHODS}
        per_method = {method: _method_cells(
            None if p is None or pd.isna(p["mode"]) else stage_stats_of(stats, p, "staged"),
            p, method) for method, p in chosen.items()}
        frame = _frame(per_method)
        if not frame.empty:
            blocks.append(Block(backend, device, frame))
    notes = ["MB: what the stage must read plus write, one pass per kernel "
             "(framework/harness/models/traffic.py, from the run's queue lengths and counts); "
             "floor ms: MB over "
             "the device's measured copy bandwidth (read + write); x floor: measured over floor. "
             "Staged-mode medians, at Table 2's point; the fast-mode row is the whole link "
             "creation. Only runs that recorded queue lengths (staged mode, results schema 3) "
             "and no push-down have these figures."]
    return Table("floor", "Link creation against the bandwidth floor", blocks, notes)
