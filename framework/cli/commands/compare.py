"""``linkbench compare A B``: B against baseline A, per point x backend x device x mode x stage.

Exit status 0 when nothing is slower, 1 on a regression (a slower stage or a broken point), 2
when ``--strict`` refuses two runs that differ in card, driver, timing method or measure
settings; so CI can run it after a benchmark.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from framework.report import compare_runs, load
from framework.report.compare import METRICS, VERDICTS, too_few_line
from framework.report.formats import markdown_table

SHOWN = ["point", "backend", "device", "mode", "stage", "n_a", "n_b", "median_a", "median_b",
         "ratio", "ratio_low", "ratio_high", "rel_iqr_a", "rel_iqr_b", "p", "verdict", "note"]
REFUSED = 2


def _print_lines(title: str, lines: list[str]) -> None:
    if lines:
        typer.echo(f"\n{title} ({len(lines)}):\n" + "\n".join(f"  {line}" for line in lines))


def _table(frame, metric: str) -> str:
    frame = frame.assign(rel_iqr_a=100 * frame["rel_iqr_a"], rel_iqr_b=100 * frame["rel_iqr_b"])
    return markdown_table(frame[SHOWN].rename(columns={
        "median_a": f"A {metric}", "median_b": f"B {metric}", "rel_iqr_a": "A IQR %",
        "rel_iqr_b": "B IQR %", "ratio": "B / A ratio", "ratio_low": "95 % low",
        "ratio_high": "95 % high", "n_a": "A n", "n_b": "B n"}))


def compare(baseline: Path = typer.Argument(..., help="Run A (baseline): run directory or "
                                            "pytest-benchmark JSON."),
            candidate: Path = typer.Argument(..., help="Run B, compared against A."),
            threshold: float = typer.Option(0.05, help="Smallest relative change that counts."),
            stage: Optional[list[str]] = typer.Option(None, "--stage", "-s",
                                                      help="Compare only these stages "
                                                           "(repeatable), e.g. link_creation."),
            metric: str = typer.Option("ms", help=f"What to compare: {', '.join(METRICS)}."),
            strict: bool = typer.Option(False, "--strict", metavar="",
                                        help="Refuse (exit 2) runs that differ in card, "
                                                    "driver, timing method or measure settings."),
            show_all: bool = typer.Option(False, "--all", metavar="", help="List unchanged keys too."),
            ) -> None:
    """Faster / slower / same / undecided per key, from a rank test of the repetitions
    (Mann-Whitney U, false discoveries controlled over all keys) and the threshold.

    Exits 1 if anything is slower or a point that passed in A fails in B.
    """
    result = compare_runs(load(baseline), load(candidate), threshold, stage, metric)
    typer.echo(f"# {candidate} against {baseline} (threshold {threshold:g}, metric {metric})\n")
    typer.echo(f"A: commit {result.commits[0]}\nB: commit {result.commits[1]}")
    if result.differences:
        word = "refused" if strict else "warning"
        _print_lines(f"{word}: the runs differ, so the comparison may not be fair",
                     result.differences)
        if strict:
            raise typer.Exit(code=REFUSED)
    _print_lines("warning", result.warnings)
    counts = result.frame["verdict"].value_counts().to_dict()
    typer.echo("\n" + ", ".join(f"{counts.get(v, 0)} {v}" for v in VERDICTS))
    too_few = too_few_line(result.frame)
    if too_few:
        typer.echo(too_few)
    frame = result.frame if show_all else result.frame[result.frame["verdict"] != "same"]
    if len(frame):
        typer.echo("\n" + _table(frame, metric))
    _print_lines("broken", result.broken)
    _print_lines("counts changed", result.counts_changed)
    _print_lines("only in A", result.only_a)
    _print_lines("only in B", result.only_b)
    if result.failed:
        typer.echo(f"\nREGRESSION: {len(result.regressions)} slower, {len(result.broken)} broken")
        raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Adds ``compare`` to the ``linkbench`` app."""
    app.command()(compare)
