"""The paper's tables from measurements, as pandas DataFrames: one block per backend x device.

Table 1: bins, A_min, NP, MB, then AR and IV NL, LC, IT1-IT3 and links per second; for each
configuration a row ``ours``, the paper's ``GTX 260`` row and their ratio ``ours / GTX 260``.
Table 2: per-stage link-creation ms for AR and IV (staged mode) beside the paper's, with the
light stages below. A cross-backend table gives each backend's time over the fastest's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from framework.core.stages import target_label
from framework.harness.measure.repetition import LINK_CREATION
from framework.report.load import Measurements, several_hosts
from framework.report.paper import PAPER_CARD, paper_row
from framework.report.stats import derived, preferred_mode, stage_stats

PAPER = "GTX 260"
RATIO = "ours / GTX 260"
METHODS = ("ar", "iv")
TABLE1_FIELDS = ("NL", "LC", "IT1", "IT2", "IT3", "Mlinks/s")
LINK_STAGES = (("Link refinement: oracle", "oracle"), ("Link refinement: scan", "scan"),
               ("Link refinement: refine", "refine"),
               ("Link refinement (fused)", "link_refinement"),
               ("Mark used patches", "mark_used_patches"), ("Compute topology", "compute_topology"),
               ("Push down links", "push_down"), ("Bin encoding: recode links", "recode_links"),
               ("Bin encoding: bin search", "bin_search"),
               ("Reduce links: write minimum", "write_minimum"),
               ("Reduce links: mark longer links", "mark_longer_links"),
               ("Reduce links: compact links", "compact_links"), ("Total", LINK_CREATION))
LIGHT_STAGES = (("Light: direct light", "direct_light"), ("Light: init light", "init_light"),
                ("Light: gather", "gather"), ("Light: push", "push"), ("Light: local", "local"),
                ("Light: pull", "pull"), ("Light: bounce (fused)", "bounce"))


@dataclass
class Block:
    """One backend x device part of a table."""

    backend: str
    device: str
    frame: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    heading: str | None = None

    @property
    def title(self) -> str:
        return self.heading or f"{self.backend} on {self.device}"


@dataclass
class Table:
    """A report table: a title, blocks, and notes that say how to read it."""

    name: str
    title: str
    blocks: list[Block]
    notes: list[str] = field(default_factory=list)


def targets(summaries: pd.DataFrame) -> list[tuple[str, str]]:
    """(backend, device) pairs in a stable order."""
    pairs = summaries[["backend", "device"]].drop_duplicates()
    return [tuple(p) for p in pairs.sort_values(["backend", "device"]).itertuples(index=False)]


def _per_method(m: Measurements) -> pd.DataFrame:
    """One row per point x backend x device: counts, LC, IT1-IT3 (preferred mode), links/s."""
    stats = stage_stats(m.rows)
    table = derived(m.rows, m.summaries, stats)
    for k in (1, 2, 3):
        its = preferred_mode(stats, f"IT{k}")[["point", "backend", "device", "median_ms"]]
        table = table.merge(its.rename(columns={"median_ms": f"IT{k}"}),
                            on=["point", "backend", "device"], how="left")
    table["LC"] = table["LC_ms"]
    table["Mlinks/s"] = table["links_per_s"] / 1e6
    return table


def _paper_values(bins: int, a_min: float, method: str) -> dict[str, float] | None:
    row = paper_row(bins, a_min, method)
    if row is None:
        return None
    return {"NP": row["NP"], "MB": row["MB"], "NL": row["NL"], "LC": row["LC_ms"],
            "IT1": row["IT1_ms"], "IT2": row["IT2_ms"], "IT3": row["IT3_ms"],
            "Mlinks/s": row["links_per_s"] / 1e6}


def _table1_row(label: str, values: dict[str, dict | None],
                sparse: bool = False) -> dict[str, object]:
    ar, iv = values.get("ar") or {}, values.get("iv") or {}
    first = ar or iv
    row: dict[str, object] = {"row": label, "NP": first.get("NP"), "MB": first.get("MB")}
    for method, source in (("AR", ar), ("IV", iv)):
        if method == "IV":
            row["IV NP"] = source.get("NP")
        if sparse:
            row[f"{method} sparse MB"] = source.get("light_MB_sparse")
        row.update({f"{method} {name}": source.get(name) for name in TABLE1_FIELDS})
    return row


def _storage_rows(group: pd.DataFrame) -> list[tuple[str, dict[str, dict]]]:
    """(label, method -> record) of ``group``'s points: ``ours`` for the dense light storage,
    ``ours, sparse light`` for the sparse one (a run of either or both)."""
    storage = group["storage"].fillna("dense") if "storage" in group \
        else pd.Series("dense", index=group.index)
    rows = []
    for name, label in (("dense", "ours"), ("sparse", "ours, sparse light")):
        records = group[storage == name].to_dict(orient="records")
        if records:
            rows.append((label, {r["method"]: r for r in records}))
    return rows


def _ratio_row(ours: dict[str, object], paper: dict[str, object]) -> dict[str, object]:
    ratio: dict[str, object] = {"row": RATIO}
    for key, value in ours.items():
        if key == "row":
            continue
        theirs = paper.get(key)
        ok = value is not None and theirs not in (None, 0) and not pd.isna(value)
        ratio[key] = float(value) / float(theirs) if ok else None
    return ratio


def _table1_block(per: pd.DataFrame) -> pd.DataFrame:
    """Table 1's rows of one target; the sparse light's MB where the run has them (schema 7)."""
    sparse = "light_MB_sparse" in per and bool(per["light_MB_sparse"].notna().any())
    records = []
    for (bins, a_min), group in sorted(per.groupby(["bins", "a_min"]),
                                       key=lambda item: (item[0][0], -item[0][1])):
        label = group["a_min_label"].iloc[0]
        rows = [_table1_row(name, values, sparse) for name, values in _storage_rows(group)]
        ours = rows[0]
        papers = {method: _paper_values(int(bins), float(a_min), method) for method in METHODS}
        if any(papers.values()):
            paper = _table1_row(PAPER, papers, sparse)
            rows += [paper, _ratio_row(ours, paper)]
        records += [{"bins": int(bins), "A_min": label, **row} for row in rows]
    return pd.DataFrame(records)


def _card_targets(m: Measurements) -> list[tuple[str, str, str | None]]:
    """(backend, device, heading): ``targets``, or where several hosts measured ``m``, by card,
    each block headed with its card (``backend on device@host (card)``)."""
    if not several_hosts(m.summaries):
        return [(backend, device, None) for backend, device in targets(m.summaries)]
    cards = (m.context or {}).get("cards") or {}
    headed = [(cards.get(f"{b}:{d}", "?"), b, d) for b, d in targets(m.summaries)]
    return [(b, d, f"{b} on {d} ({card})") for card, b, d in sorted(headed)]


def table1(m: Measurements) -> Table:
    """Table 1 with one block per backend x device (per host and card, where several hosts
    measured the run)."""
    per = _per_method(m)
    blocks = []
    for backend, device, heading in _card_targets(m):
        mine = per[(per["backend"] == backend) & (per["device"] == device)]
        modes = sorted(set(mine["mode"].dropna()))
        timing = sorted(set(mine["timing"].dropna()))
        notes = [f"LC and IT from mode {', '.join(modes) or '-'}; "
                 f"timed by {', '.join(timing) or '-'}"]
        blocks.append(Block(backend, device, _table1_block(mine), notes, heading))
    blocks += across_backends(m).blocks
    notes = ["NP and MB of AR (IV NP apart), NL links, LC link creation ms, IT1-IT3 ms for 1-3 "
             "bounces, all medians of the repetitions; Mlinks/s = NL / LC",
             f"{PAPER}: the paper's Table 1 ({PAPER_CARD})"]
    if "light_MB_sparse" in per and per["light_MB_sparse"].notna().any():
        notes.insert(1, "MB: the paper's bins, NP x n x 16 B; AR / IV sparse MB: the light "
                     "state of the sparse storage on the same links (float4 values, int32 keys "
                     "and slots; `linkbench memory`)")
    return Table("table1", "Table 1: patches, links and timings", blocks, notes)


def across_backends(m: Measurements) -> Table:
    """Link creation per configuration on every backend x device, over the fastest."""
    per = _per_method(m)
    per = per.assign(target=[target_label(b, d) for b, d in zip(per["backend"], per["device"])])
    fastest = per.groupby("point")["LC"].transform("min")
    per = per.assign(**{"/ fastest": per["LC"] / fastest})
    wide = per.pivot_table(index=["bins", "a_min", "a_min_label", "method"], columns="target",
                           values=["LC", "/ fastest"], aggfunc="first")
    wide = wide.sort_index(level=["bins", "a_min"], ascending=[True, False])
    frame = pd.DataFrame({"bins": wide.index.get_level_values("bins"),
                          "A_min": wide.index.get_level_values("a_min_label"),
                          "method": wide.index.get_level_values("method")})
    for target in sorted(per["target"].unique()):
        for value in ("LC", "/ fastest"):
            column = wide[(value, target)] if (value, target) in wide else np.nan
            frame[f"{target} {value}"] = np.asarray(column, dtype=float)
    notes = ["LC: median link-creation ms (fast mode where measured); / fastest: LC over the "
             "fastest backend x device at that configuration (1.00 is the fastest)"]
    block = Block("all", "all", frame, notes, heading="Across backends: link creation")
    return Table("backends", "Link creation across backends", [block])


DERIVED_COLUMNS = {"backend": "backend", "device": "device", "bins": "bins", "a_min_label": "A_min",
                   "method": "method", "mode": "mode", "status": "status", "NP": "NP", "MB": "MB",
                   "NL": "NL", "LC_ms": "LC ms", "LC_min_ms": "LC min ms",
                   "LC_rel_iqr": "LC IQR %", "first_ms": "first run ms",
                   "links_per_s": "Mlinks/s", "peak_MB": "peak MB",
                   "bytes_per_link": "B/link", "lc_peak_MB": "LC peak MB",
                   "lc_bytes_per_link": "LC B/link", "lc_own_bytes_per_link": "LC own B/link",
                   "floor_bytes_per_link": "32 B/link + bins",
                   "moved_GBps": "moved GB/s", "copy_GBps": "copy GB/s", "roofline": "roofline",
                   "light_moved_GBps": "light GB/s", "light_roofline": "light roofline"}


def derived_table(m: Measurements) -> Table:
    """Counts, link-creation statistics and derived figures, one row per point x target."""
    per = _per_method(m).sort_values(["backend", "device", "method", "bins", "a_min"],
                                     ascending=[True, True, True, True, False])
    frame = per[list(DERIVED_COLUMNS)].rename(columns=DERIVED_COLUMNS)
    frame["Mlinks/s"] = frame["Mlinks/s"] / 1e6
    frame["LC IQR %"] = frame["LC IQR %"] * 100
    notes = ["LC: median link-creation ms, LC min: the fastest repetition, IQR %: "
             "interquartile range over median; first run: upload excluded, JIT and first "
             "allocations included",
             "peak MB: peak device memory over the point (backend's count; - where unknown); "
             "B/link: peak bytes per link; LC peak MB, LC B/link: the same during link "
             "creation alone (the last mode's timed runs); LC own B/link: what those runs "
             "add to what was in use as the mode began (its plans, temporaries and results; "
             "the scene and earlier modes' results excluded); 32 B/link + bins: the memory target, "
             "32 B per final link plus NP x n x 16 B of bins, per link; moved GB/s: bytes the "
             "backend says link creation moves, over LC; copy GB/s: measured device copy "
             "bandwidth (read + write); roofline: moved / copy bandwidth; light GB/s, light "
             "roofline: the same for the K bounces of the last IT column"]
    block = Block("all", "all", frame.reset_index(drop=True), notes, heading="Derived figures")
    return Table("derived", "Derived figures", [block])


def stats_table(m: Measurements) -> Table:
    """Every stage's statistics (median, min, quartiles, IQR), one row per point x target x
    mode x stage."""
    stats = stage_stats(m.rows).sort_values(["backend", "device", "point", "mode", "stage"])
    notes = ["ms of the measured repetitions; rel_iqr = iqr / median; bytes: what the backend "
             "says the stage moved (empty where unknown)"]
    block = Block("all", "all", stats.reset_index(drop=True), notes, heading="Stage statistics")
    return Table("stats", "Stage statistics", [block])


def table2_point(per: pd.DataFrame, method: str) -> pd.Series | None:
    """The point Table 2 is reported at: 256 bins, A_min 1/1024, no push-down, when measured;
    otherwise the one with the most links; of the paper's dense light storage where measured."""
    mine = per[(per["method"] == method) & per["NL"].notna()]
    if mine.empty:
        return None
    if "storage" in mine and (mine["storage"].fillna("dense") == "dense").any():
        mine = mine[mine["storage"].fillna("dense") == "dense"]
    exact = mine[(mine["bins"] == 256) & np.isclose(mine["a_min"], 1 / 1024)
                 & (mine["push_down"] == 0)]
    chosen = exact if not exact.empty else mine
    return chosen.sort_values("NL").iloc[-1]
