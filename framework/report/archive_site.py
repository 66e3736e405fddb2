"""A card's page, made from its archive alone (``linkbench report ARCHIVE --site DIR``).

    DIR/README.md         the card, driver, clocks, commit, date, command; every part and its
                          status (a failed or timed-out part is listed, never dropped)
    DIR/runs/NAME/        per run: Tables 1 and 2, the floor, derived figures, charts, index.html
    DIR/dynamic.md        the dynamic scene's frame rates (frames.csv, frames.png)
    DIR/profile.md        where each backend's time goes (linkbench profile)
    DIR/figure7.png, .md  the paper's Figure 7 as the card made it
    DIR/figures.json      the figures the README may quote (``framework.report.figures``)

Nothing in it depends on when or where it is made: the same archive gives the same bytes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from framework.core.safe_read import load_json, read_bytes, read_text
from framework.harness.results.directory import write_atomic
from framework.harness.results.frames import read_results
from framework.report import plots
from framework.harness.results.archive import RESUMED_NAME
from framework.report.archive import Archive
from framework.report.figures import archive_figures, figures_json
from framework.report.interactive import PAPER_FPS, FrameRun
from framework.report.load import load_run
from framework.report.formats import (markdown_table, page_tables, significant,
                                     split_wide_markdown)
from framework.report.site import frames_table, write_site


def _run_pages(archive: Archive, site: Path, shared_plotly: Path | None) -> list[Path]:
    written = []
    for part in archive.parts("run", status=None):
        if not (archive.path(part) / "manifest.json").exists():
            continue
        directory = site / "runs" / part["name"]
        shared = None
        if shared_plotly is not None:
            shared = Path(os.path.relpath(shared_plotly.resolve(),
                                          directory.resolve())).as_posix()
        written += write_site(load_run(archive.path(part)), directory, [], shared, None)
    return written


def _dynamic_page(archive: Archive, site: Path) -> list[Path]:
    runs = [FrameRun(*read_results(archive.path(p))) for p in archive.parts("frames")]
    if not runs:
        return []
    table = frames_table(runs)
    text = "\n".join(["# Dynamic scene: frame rates", "",
                      "- Every frame rebuilds links, tree, direct light and the bounces, then "
                      "renders (`linkbench animate dynamic --mode fast`); medians over the "
                      "frames after the warm-up, fps worst from the slowest frame, phases in "
                      "ms.", "", *_commands(archive, "frames"), "",
                      page_tables(table), "", "![frame rates](frames.png)", ""])
    write_atomic(site / "dynamic.md", text)
    write_atomic(site / "frames.csv", table.to_csv(index=False))
    return [site / "dynamic.md", site / "frames.csv",
            plots.frame_rates(runs, site / "frames.png", PAPER_FPS)]


def _commands(archive: Archive, kind: str) -> list[str]:
    return [f"- Command ({p['name']}): `{p['command']}`" for p in archive.parts(kind, None)]


def _profile_rows(document: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for phase, row in document["phases"].items():
        top = row.get("top") or []
        rows.append({"backend": document["backend"], "device": document["device"],
                     "phase": phase,
                     "wall ms": "-" if row.get("wall_ms") is None else significant(row["wall_ms"]),
                     "kernel ms": significant(row["kernel_ms"]) if row.get("kernels") else "-",
                     "kernels": row.get("kernels", 0),
                     "costliest kernel": f"{top[0]['name']} ({significant(top[0]['ms'])} ms)"
                     if top else "-"})
    return rows


def _profile_page(archive: Archive, site: Path) -> list[Path]:
    import pandas as pd

    parts = archive.parts("profile")
    if not parts:
        return []
    lines = ["# Kernel profiles of a fast-mode frame", "",
             "- `linkbench profile BACKEND --case fast`: the box at 256 bins, A_min 1/1024, AR; "
             "per phase the fast call's wall time (median), the kernels' device time and the "
             "costliest kernel (none where the backend times no kernels on the device).", "",
             *_commands(archive, "profile"), ""]
    for part in parts:
        document = load_json(archive.path(part), "profile JSON", archive.root)
        lines += [f"## {part['name']}: NP {document['NP']}, NL {document['NL']}", "",
                  markdown_table(pd.DataFrame(_profile_rows(document))), ""]
    write_atomic(site / "profile.md", "\n".join(lines))
    return [site / "profile.md"]


def _figure7(archive: Archive, site: Path) -> list[Path]:
    written = []
    for part in archive.parts("figure7"):
        for name in ("figure7.png", "figure7.md"):
            source = archive.path(part) / name
            if source.exists():
                data = read_bytes(source, "Figure 7 file", archive.root)
                if name.endswith(".md"):  # the card's own text, its tables parted for width
                    data = split_wide_markdown(data.decode("utf-8")).encode()
                write_atomic(site / name, data)
                written.append(site / name)
    return written


def _parts_table(archive: Archive) -> list[str]:
    pages = {"run": lambda p: f"[{p['name']}](runs/{p['name']}/table1.md)",
             "frames": lambda p: "[dynamic.md](dynamic.md)",
             "profile": lambda p: "[profile.md](profile.md)",
             "figure7": lambda p: "[figure7.md](figure7.md)"}
    lines = ["| part | kind | status | exit | started | ended | page |",
             "|:---|:---|:---|---:|:---|:---|:---|"]
    for p in archive.manifest["parts"]:
        made = ((archive.path(p) / "manifest.json").exists() if p["kind"] == "run"
                else p["status"] == "ok")
        lines.append(f"| {p['name']} | {p['kind']} | **{p['status']}** | {p['exit']} | "
                     f"{p['started'] or '-'} | {p['ended'] or '-'} | "
                     f"{pages[p['kind']](p) if made else '-'} |")
    return lines


def _resumed(archive: Archive) -> list[str]:
    """The commands that resumed the publication (``resumed.txt``, one a line), if any."""
    path = archive.root / RESUMED_NAME
    if not path.is_file():
        return []
    commands = read_text(path, "resumed commands", archive.root).splitlines()
    return [f"- Resumed with: `{command}`" for command in commands if command.strip()]


def _index(archive: Archive, site: Path, name: str) -> Path:
    manifest = archive.manifest
    card = manifest["card"]
    clocks = ", ".join(f"{k} {v}" for k, v in sorted((card.get("clocks") or {}).items())) or "-"
    versions = ", ".join(f"{k} {v}" for k, v in sorted((manifest.get("versions") or {}).items())
                         if v) or "-"
    switches = ", ".join(f"{k}={v}" for k, v in sorted((manifest.get("switches") or {}).items()))
    lines = [f"# linkbench on {card['name']}, {manifest['started'][:10]}", "",
             f"- Archive: `{name}` (every table and chart here is made from it: "
             f"`linkbench report {name} --site DIR`)",
             f"- Card: {card['name']} ({card['kind']}); driver {card.get('driver') or '-'}; "
             f"memory {card.get('memory') or '-'}",
             f"- Clocks: {clocks}",
             f"- Commit: `{manifest['commit']}` ({manifest['tree']} tree)",
             f"- Command: `{manifest.get('command') or '-'}`", *_resumed(archive),
             f"- Started {manifest['started']}, ended {manifest['ended']}, host "
             f"{manifest.get('host') or '-'}",
             f"- Versions: {versions}", f"- Switches: {switches or '-'}", "",
             "## Parts", "", *_parts_table(archive), ""]
    if (site / "dynamic.md").exists():
        lines += ["![frame rates](frames.png)", ""]
    if (site / "figure7.png").exists():
        lines += ["## Figure 7", "", "![Figure 7](figure7.png)", ""]
    write_atomic(site / "README.md", "\n".join(lines))
    return site / "README.md"


def write_archive_site(archive: Archive, site: Path, shared_plotly: Path | None = None,
                       name: str | None = None) -> list[Path]:
    """Writes a card's page from ``archive`` into ``site`` (see the module); ``shared_plotly``
    is a shared compressed plotly.js that the runs' index.html load (default: inline);
    ``name`` is how the page names its archive (default: the archive's file name).

    Returns:
        The paths written, sorted.
    """
    site = Path(site)
    name = name or archive.source.name
    written = [*_run_pages(archive, site, shared_plotly), *_dynamic_page(archive, site),
               *_profile_page(archive, site), *_figure7(archive, site)]
    write_atomic(site / "figures.json", figures_json([archive_figures(archive, name)]))
    written += [site / "figures.json", _index(archive, site, name)]
    return sorted(written)


def report_archive(source: Path, site: Path | None, plotly_js: Path | None, echo) -> None:
    """``linkbench report ARCHIVE --site DIR [--plotly-js FILE]``: the card's page.

    Raises:
        ConfigError: no ``--site``, or an output inside the archive directory.
        ResultsError: the archive breaks the reading rules (``framework.report.archive``).
    """
    from framework.core.atomic import check_not_inputs, check_outputs
    from framework.core.errors import ConfigError
    from framework.report.archive import opened
    from framework.report.plotly_js import write_shared

    if site is None:
        raise ConfigError("command line", "--site", "-", "--site DIR: an archive makes a "
                          "card's page")
    check_outputs({"--plotly-js": plotly_js}, force=True, directories={"--site": site})
    check_not_inputs({"--site": site, "--plotly-js": plotly_js}, [source])
    with opened(source) as archive:
        if plotly_js is not None:
            echo(f"wrote {write_shared(plotly_js)}")
        for path in write_archive_site(archive, site, plotly_js):
            echo(f"wrote {path}")


__all__ = ["report_archive", "write_archive_site"]
