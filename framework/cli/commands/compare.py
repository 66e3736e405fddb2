"""``linkbench compare A B``: B against baseline A, per point x backend x device x mode x stage.

Exit status 0 when nothing is slower, 1 on a regression (a slower stage or a broken point), so
CI can run it after a benchmark.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from framework.report import compare_runs, load
from framework.report.render import markdown_table

SHOWN = ["point", "backend", "device", "mode", "stage", "median_ms_a", "median_ms_b", "ratio",
         "rel_iqr_a", "rel_iqr_b", "verdict"]


def compare(baseline: Path = typer.Argument(..., help="Run A (baseline): run directory or "
                                            "pytest-benchmark JSON."),
            candidate: Path = typer.Argument(..., help="Run B, compared against A."),
            threshold: float = typer.Option(0.05, help="Smallest relative change that counts."),
            stage: Optional[list[str]] = typer.Option(None, "--stage", "-s",
                                                      help="Compare only these stages "
                                                           "(repeatable), e.g. link_creation."),
            show_all: bool = typer.Option(False, "--all", help="List unchanged keys too."),
            ) -> None:
    """Faster / slower / same per key, beyond the threshold and the noise (IQR) of both runs.

    Exits 1 if anything is slower or a point that passed in A fails in B.
    """
    result = compare_runs(load(baseline), load(candidate), threshold, stage)
    frame = result.frame if show_all else result.frame[result.frame["verdict"] != "same"]
    counts = result.frame["verdict"].value_counts().to_dict()
    typer.echo(f"# {candidate} against {baseline} (threshold {threshold:g})\n")
    typer.echo(", ".join(f"{counts.get(v, 0)} {v}" for v in ("slower", "faster", "same")))
    if len(frame):
        frame = frame.assign(rel_iqr_a=100 * frame["rel_iqr_a"], rel_iqr_b=100 * frame["rel_iqr_b"])
        typer.echo("\n" + markdown_table(frame[SHOWN].rename(
            columns={"median_ms_a": "A ms", "median_ms_b": "B ms", "rel_iqr_a": "A IQR %",
                     "rel_iqr_b": "B IQR %", "ratio": "B / A ratio"})))
    for title, lines in (("broken", result.broken), ("counts changed", result.counts_changed),
                         ("only in A", result.only_a), ("only in B", result.only_b)):
        if lines:
            typer.echo(f"\n{title} ({len(lines)}):\n" + "\n".join(f"  {line}" for line in lines))
    if result.failed:
        typer.echo(f"\nREGRESSION: {len(result.regressions)} slower, {len(result.broken)} broken")
        raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Adds ``compare`` to the ``linkbench`` app."""
    app.command()(compare)
