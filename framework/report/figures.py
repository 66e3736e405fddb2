"""The figures a card's archive supports, and the README's performance section made from them.

Every figure is text as the pages print it (``formats.significant``), so a sentence that
quotes one quotes exactly what an archive holds. ``archive_figures`` reads one archive;
``latest`` picks the newest archive of every card under ``reports/``; ``readme_section`` is
the Markdown between the README's ``PERFORMANCE_BEGIN`` and ``PERFORMANCE_END`` marks.

    python -m framework.report.figures reports README.md     # rewrite figures.json, README
    python -m framework.report.figures reports README.md --check   # exit 1 where they differ
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from framework.core.stages import target_label
from framework.harness.results.frames import read_results
from framework.report.archive import Archive, opened
from framework.report.load import load_run
from framework.report.formats import significant
from framework.report.tables import _per_method

PERFORMANCE_BEGIN = "<!-- performance: generated from reports/figures.json; do not edit -->"
PERFORMANCE_END = "<!-- performance: end -->"
FIGURES_NAME = "figures.json"


def run_figures(archive: Archive) -> list[dict[str, Any]]:
    """One record per ok point x target of every run in ``archive``: link creation ms and
    M links/s in the mode the tables prefer, with the point's counts."""
    records = []
    for part in archive.parts("run", status=None):
        if not (archive.path(part) / "manifest.json").exists():
            continue
        per = _per_method(load_run(archive.path(part)))
        per = per[per["status"] == "ok"].sort_values(["backend", "device", "method", "bins",
                                                      "a_min"], ascending=[True] * 4 + [False])
        for row in per.itertuples():
            records.append({"part": part["name"], "target": target_label(row.backend, row.device),
                            "method": row.method, "bins": int(row.bins),
                            "a_min": row.a_min_label, "NL": int(row.NL), "mode": row.mode,
                            "LC ms": significant(row.LC_ms),
                            "M links/s": significant(row.links_per_s / 1e6)})
    return records


def frame_figures(archive: Archive) -> list[dict[str, Any]]:
    """One record per ok ``linkbench animate`` part: its target and frame rates."""
    records = []
    for part in archive.parts("frames"):
        summary, frames = read_results(archive.path(part))
        first = frames.iloc[0]
        records.append({"part": part["name"], "target": target_label(first["backend"],
                                                                     first["device"]),
                        "size": f"{int(first['width'])}x{int(first['height'])}",
                        "frames": int(summary["frames"]),
                        "fps median": significant(summary["fps_median"]),
                        "fps worst": significant(summary["fps_worst"])})
    return records


def archive_figures(archive: Archive, name: str) -> dict[str, Any]:
    """Every figure of ``archive`` (whose file or page is called ``name``), with its card,
    commit and date."""
    manifest = archive.manifest
    return {"archive": name, "card": manifest["card"]["name"], "commit": manifest["commit"],
            "tree": manifest["tree"], "date": manifest["started"][:10],
            "started": manifest["started"], "runs": run_figures(archive),
            "frames": frame_figures(archive),
            "parts not ok": [f"{p['name']} ({p['status']})" for p in manifest["parts"]
                             if p["status"] != "ok"]}


def archives_under(reports: Path) -> list[Path]:
    """Every committed archive: ``reports/<card>/<date>-<card>.tar.gz``, sorted."""
    return sorted(reports.glob("*/*.tar.gz"))


def latest(reports: Path) -> list[dict[str, Any]]:
    """The figures of the newest archive of every card under ``reports``, by card name."""
    newest: dict[str, dict[str, Any]] = {}
    for path in archives_under(reports):
        with opened(path) as archive:
            figures = archive_figures(archive, path.relative_to(reports).as_posix())
        known = newest.get(figures["card"])
        if known is None or figures["started"] > known["started"]:
            newest[figures["card"]] = figures
    return [newest[card] for card in sorted(newest)]


def headline(figures: dict[str, Any]) -> list[dict[str, Any]]:
    """Per target x method, the run record with the most links (the largest point the card
    measured), the first part's where two parts measured it."""
    best: dict[tuple[str, str], dict[str, Any]] = {}
    for record in figures["runs"]:
        key = (record["target"], record["method"])
        if key not in best or record["NL"] > best[key]["NL"]:
            best[key] = record
    return [best[key] for key in sorted(best)]


def _card_lines(figures: dict[str, Any]) -> list[str]:
    page = figures["archive"].removesuffix(".tar.gz")
    lines = [f"### {figures['card']}, {figures['date']}", "",
             f"Archive [`reports/{figures['archive']}`](reports/{figures['archive']}), page "
             f"[`reports/{page}/`](reports/{page}/README.md), commit `{figures['commit'][:12]}` "
             f"({figures['tree']} tree)."
             + (f" Parts not ok: {', '.join(figures['parts not ok'])}."
                if figures["parts not ok"] else ""), "",
             "| backend:device | method | bins | A_min | NL | mode | LC ms | M links/s |",
             "|:---|:---|---:|:---|---:|:---|---:|---:|"]
    lines += [f"| {r['target']} | {r['method'].upper()} | {r['bins']} | {r['a_min']} | "
              f"{r['NL']} | {r['mode']} | {r['LC ms']} | {r['M links/s']} |"
              for r in headline(figures)]
    if figures["frames"]:
        lines += ["", "| dynamic scene | frames | size | fps median | fps worst |",
                  "|:---|---:|:---|---:|---:|"]
        lines += [f"| {r['target']} | {r['frames']} | {r['size']} | {r['fps median']} | "
                  f"{r['fps worst']} |" for r in figures["frames"]]
    return lines


def readme_section(cards: list[dict[str, Any]]) -> str:
    """The README's performance section: per card its newest archive's largest point per
    backend and method, and its frame rates; every number is one of ``cards``' figures."""
    lines = [PERFORMANCE_BEGIN, ""]
    if not cards:
        lines += ["No archive yet.", ""]
    for figures in cards:
        lines += [*_card_lines(figures), ""]
    return "\n".join([*lines, PERFORMANCE_END])


def replace_section(readme: str, section: str) -> str:
    """``readme`` with the text between (and including) the performance marks replaced.

    Raises:
        ValueError: the README lacks the marks.
    """
    start, end = readme.find(PERFORMANCE_BEGIN), readme.find(PERFORMANCE_END)
    if start < 0 or end < start:
        raise ValueError(f"the README has no {PERFORMANCE_BEGIN!r} ... {PERFORMANCE_END!r}")
    return readme[:start] + section + readme[end + len(PERFORMANCE_END):]


def figures_json(cards: list[dict[str, Any]]) -> str:
    """``reports/figures.json``: the newest archive's figures of every card."""
    return json.dumps({"cards": cards}, indent=1, sort_keys=True) + "\n"


def main(argv: list[str]) -> int:
    """Rewrites (or with ``--check`` compares) ``REPORTS/figures.json`` and the README's
    performance section; 1 where ``--check`` finds them stale."""
    reports, readme = Path(argv[0]), Path(argv[1])
    cards = latest(reports)
    expected = {reports / FIGURES_NAME: figures_json(cards),
                readme: replace_section(readme.read_text(encoding="utf-8"),
                                        readme_section(cards))}
    stale = [path for path, text in expected.items()
             if not path.exists() or path.read_text(encoding="utf-8") != text]
    if "--check" in argv:
        for path in stale:
            print(f"{path}: differs from the archives under {reports}")
        return 1 if stale else 0
    for path in stale:
        path.write_text(expected[path], encoding="utf-8")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
