"""Writing tables as Markdown, CSV, HTML or LaTeX, with a header saying where they came from."""

from __future__ import annotations

import html
import math
import re

import pandas as pd

from framework.core.errors import ConfigError
from framework.core.stages import target_label
from framework.report.load import Measurements
from framework.report.tables import RATIO, Block, Table

FORMATS = ("md", "csv", "html", "latex")
_COUNT_COLUMNS = ("NL", "n", "rounds")
_KEY_COLUMNS = ("bins", "push_down", "repetition")
# Columns that name a row; a table split for width repeats them in every part.
_ROW_NAMES = ("backend", "device", "point", "bins", "A_min", "a_min_label", "method", "mode",
              "status", "row", "stage", "run")
MAX_COLUMNS = 12  # the widest table a page shows; wider ones are split into parts


def _count(value: float) -> str:
    if abs(value) >= 1e6:
        return f"{value / 1e6:.2f}M"
    if abs(value) >= 1e5:
        return f"{value / 1e3:.0f}k"
    if abs(value) >= 1e4:
        return f"{value / 1e3:.1f}k"
    return f"{value:.0f}"


def significant(value: float) -> str:
    """About three significant digits without exponents (12345 -> 12345, 0.01234 -> 0.0123)."""
    magnitude = abs(value)
    if magnitude >= 100 or magnitude == 0:
        return f"{value:.0f}"
    decimals = 2 - int(math.floor(math.log10(magnitude)))
    return f"{value:.{decimals}f}"


def format_value(column: str, value: object, ratio_row: bool = False) -> str:
    """One cell as text: NL as 13.8k, NP whole, ratios and times with about 3 digits."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, str) or isinstance(value, bool):
        return str(value)
    value = float(value)
    if column in _KEY_COLUMNS:
        return f"{value:.0f}"
    if ratio_row or column.endswith(("/ fastest", RATIO, "roofline")):
        return f"{value:.2f}" if 0.995 <= abs(value) < 100 else significant(value)
    if column.split(" ")[-1] == "NP":
        return f"{value:.0f}"
    if column.split(" ")[-1] in _COUNT_COLUMNS:
        return _count(value)
    if column.endswith("IQR %"):
        return f"{value:.1f}"
    if column.endswith("MB"):
        return f"{value:.2f}"
    return significant(value)


def formatted(frame: pd.DataFrame) -> pd.DataFrame:
    """The frame as text cells (rows whose ``row`` column is a ratio use ratio formatting)."""
    ratio_rows = frame["row"].eq(RATIO) if "row" in frame else pd.Series(False, index=frame.index)
    cells = {column: [format_value(column, value, bool(ratio))
                      for value, ratio in zip(frame[column], ratio_rows)]
             for column in frame.columns}
    return pd.DataFrame(cells, columns=frame.columns)


def markdown_table(frame: pd.DataFrame) -> str:
    """A GitHub pipe table; text columns left-aligned, the others right-aligned."""
    text = formatted(frame)
    left = {c for c in frame.columns
            if any(isinstance(v, str) for v in frame[c].dropna()) and c != "bins"}
    header = "| " + " | ".join(str(c) for c in text.columns) + " |"
    rule = "|" + "|".join(":---" if c in left else "---:" for c in text.columns) + "|"
    body = ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |"
            for row in text.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def column_parts(frame: pd.DataFrame, limit: int = MAX_COLUMNS) -> list[pd.DataFrame]:
    """``frame`` cut into parts of at most ``limit`` columns, each repeating the leading
    columns that name a row (``_ROW_NAMES``) and keeping a group of columns with the same
    first word (``AR LC``, ``AR NL``) together where it fits."""
    keys = []
    for column in frame.columns:
        if column not in _ROW_NAMES:
            break
        keys.append(column)
    values = [c for c in frame.columns if c not in keys]
    room = max(limit - len(keys), 1)
    if len(values) <= room:
        return [frame]
    groups: list[list[str]] = []
    for column in values:
        word = str(column).split(" ")[0]
        if groups and " " in str(column) and str(groups[-1][-1]).split(" ")[0] == word:
            groups[-1].append(column)
        else:
            groups.append([column])
    parts: list[list[str]] = [[]]
    for group in groups:
        for column in group if len(group) > room else [group]:
            chunk = column if isinstance(column, list) else [column]
            if parts[-1] and len(parts[-1]) + len(chunk) > room:
                parts.append([])
            parts[-1].extend(chunk)
    return [frame[[*keys, *part]] for part in parts]


def page_tables(frame: pd.DataFrame) -> str:
    """``frame`` as Markdown tables no wider than ``MAX_COLUMNS``, parted by blank lines."""
    return "\n\n".join(markdown_table(part) for part in column_parts(frame))


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def _split_block(block: list[str]) -> list[str]:
    """One Markdown pipe table (header, rule, rows) parted as ``column_parts`` would, the
    first column naming the rows where no known row name leads."""
    rows = [_cells(line) for line in block]
    if len(rows[0]) <= MAX_COLUMNS or any(len(r) != len(rows[0]) for r in rows):
        return block
    keys = max(1, next((i for i, c in enumerate(rows[0]) if c not in _ROW_NAMES), 1))
    room, lines = max(MAX_COLUMNS - keys, 1), []
    for start in range(keys, len(rows[0]), room):
        chosen = [*range(keys), *range(start, min(start + room, len(rows[0])))]
        lines += [*("| " + " | ".join(r[i] for i in chosen) + " |" for r in rows), ""]
    return lines[:-1]


def split_wide_markdown(text: str) -> str:
    """``text`` (Markdown) with every pipe table wider than ``MAX_COLUMNS`` parted, the
    leading row-naming columns repeated; other lines as they are."""
    out: list[str] = []
    block: list[str] = []
    for line in [*text.split("\n"), None]:
        if line is not None and line.startswith("|"):
            block.append(line)
            continue
        if block:
            parted = _split_block(block)
            out += parted
            block = []
        if line is not None:
            out.append(line)
    return "\n".join(out)


def inline_html(text: str) -> str:
    """``text`` escaped for HTML, with Markdown's backquoted code spans as ``<code>``."""
    pieces = text.split("`")
    if len(pieces) % 2 == 0:  # an unpaired backquote: the text as it is
        return html.escape(text)
    return "".join(f"<code>{html.escape(piece)}</code>" if index % 2 else html.escape(piece)
                   for index, piece in enumerate(pieces))


def header_lines(m: Measurements) -> list[str]:
    """Where the numbers come from: run, machine, versions, command, completeness."""
    meta = m.meta
    counts = m.summaries["status"].value_counts().to_dict()
    status = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    lines = [f"Run: {meta['run_id']} ({meta['kind']}), {meta['date']}",
             f"Machine: {meta['machine']}", f"Devices: {meta['devices']}",
             f"Versions: {meta['versions']}", f"Commit: {meta['commit']}",
             f"Switches: {meta.get('switches', '-')}",
             f"Command: `{meta['command']}`", f"Measure: {meta['measure']}",
             f"Device state: {meta.get('state', '-')}",
             f"Points: {len(m.summaries)} finished ({status})"]
    if m.missing:
        lines.append(f"Missing (interrupted run, not measured): {len(m.missing)}: "
                     + ", ".join(m.missing))
    for row in m.failed.itertuples():
        first = str(row.notes).splitlines()[0] if isinstance(row.notes, str) and row.notes else ""
        lines.append(f"Failed: {target_label(row.backend, row.device)} {row.point}: {row.status} "
                     f"{first}".rstrip())
    for row in m.throttled.itertuples():
        lines.append(f"Throttled: {target_label(row.backend, row.device)} {row.point}: the GPU slowed its "
                     "clocks during this point (see the point file's state)")
    return lines


def markdown_body(table: Table) -> str:
    """The table's blocks as Markdown, each under a ``##`` heading (no report header)."""
    parts: list[str] = []
    for block in table.blocks:
        parts += ["", f"## {block.title}", ""]
        parts += [*[f"- {note}" for note in block.notes], ""] if block.notes else []
        parts.append(page_tables(block.frame) if len(block.frame) else "(no rows)")
    return "\n".join(parts) + "\n"


def _markdown(table: Table, m: Measurements) -> str:
    parts = [f"# {table.title}", "", *[f"- {line}" for line in header_lines(m)], "",
             *[f"- {note}" for note in table.notes]]
    return "\n".join(parts) + "\n" + markdown_body(table)


def _with_target(block: Block) -> pd.DataFrame:
    """The block's frame with backend and device as its first columns (kept where the frame
    has them already, as the cross-target blocks do)."""
    frame = block.frame
    if {"backend", "device"} <= set(frame.columns):
        return frame
    frame = frame.assign(backend=block.backend, device=block.device)
    return frame[["backend", "device", *block.frame.columns]]


def csv_text(table: Table) -> str:
    """The per-target blocks (or the one cross-target block) in one numeric CSV, with backend
    and device columns."""
    blocks = [b for b in table.blocks if b.backend != "all"] or table.blocks
    frames = [_with_target(block) for block in blocks]
    return pd.concat(frames, ignore_index=True).to_csv(index=False, float_format="%.6g") \
        if frames else ""


def html_fragment(table: Table, m: Measurements, level: int = 1, header: bool = True) -> str:
    """The table's report header (unless ``header`` is False), notes and blocks as HTML (no
    page around them)."""
    lines = (header_lines(m) if header else []) + table.notes
    items = "".join(f"<li>{inline_html(line)}</li>" for line in lines)
    parts = [f"<h{level}>{html.escape(table.title)}</h{level}>", f"<ul>{items}</ul>"]
    for block in table.blocks:
        parts.append(f"<h{level + 1}>{html.escape(block.title)}</h{level + 1}>")
        parts += [f"<p>{inline_html(note)}</p>" for note in block.notes]
        parts += [formatted(part).to_html(index=False, border=0, classes="linkbench")
                  for part in column_parts(block.frame)]
    return "\n".join(parts)


_LATEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
          "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
          "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    """``text`` with every LaTeX special character escaped and line breaks as spaces (a
    backend named ``input{/etc/passwd}`` after a backslash is printed, never run)."""
    return "".join(_LATEX.get(c, " " if c in "\r\n" else c) for c in str(text))


def _latex(table: Table) -> str:
    parts = []
    for block in table.blocks:
        caption = latex_escape(f"{table.title}: {block.title}. " + " ".join(block.notes))
        parts.append(formatted(block.frame).to_latex(index=False, escape=True, caption=caption))
    return "\n".join(parts)


def format_table(table: Table, m: Measurements, fmt: str) -> str:
    """The table in ``fmt`` (md, csv, html or latex).

    Raises:
        ConfigError: an unknown format.
    """
    if fmt == "md":
        return _markdown(table, m)
    if fmt == "csv":
        return csv_text(table)
    if fmt == "html":
        return page(table.title, html_fragment(table, m))
    if fmt == "latex":
        return _latex(table)
    raise ConfigError("command line", "--format", fmt, f"one of {list(FORMATS)}")


def page(title: str, body: str) -> str:
    """A standalone HTML page."""
    style = ("body{font-family:sans-serif;max-width:80em;margin:2em auto}"
             "table.linkbench{border-collapse:collapse;font-size:90%;display:block;"
             "overflow-x:auto;max-width:100%;margin-bottom:1em}code{font-size:90%}"
             "table.linkbench td,table.linkbench th{padding:2px 6px;text-align:right;"
             "border-bottom:1px solid #ddd}img{max-width:100%}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title><style>{style}</style></head><body>\n{body}\n</body></html>\n")
