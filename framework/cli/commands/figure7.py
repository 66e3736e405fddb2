"""``linkbench figure7``: the paper's Figure 7, push-down against more patches.

Three panels of one scene rendered side by side (more patches without push-down; fewer with
and without it), each with its NP, NL and frame time (``framework.dynamic.figure7``); writes
the PNG to ``--out`` and a markdown report to ``--report``, or with neither both into a fresh
``results/figure7-<UTC time>/``.
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from framework.cli.console import make_console
from framework.cli.options import (DEFAULT_MEMORY_LIMIT_GB, MemoryOpt, StorageOpt,
                                   backend_from_options, fresh_results)
from framework.core.atomic import check_outputs
from framework.core.config import check_bins, check_bounces, check_storage, parse_amin
from framework.core.errors import ConfigError
from framework.core.scene import check_image_size
from framework.harness.models.memory import check_memory
from framework.harness.sweep.scenario import load_scene_or_scenario


def figure7_outputs(out: Path | None, report: Path | None) -> tuple[Path, Path | None]:
    """The PNG and the markdown report of ``figure7``: where asked (the report only with
    ``--report``), else both in a fresh ``results/figure7-<UTC time>/``.

    Raises:
        ConfigError: ``--report`` without ``--out`` (the report shows the PNG).
    """
    if out is None and report is not None:
        raise ConfigError("command line", "--report", str(report),
                          "given with --out (the PNG that the report shows)")
    if out is not None:
        return out, report
    directory = fresh_results("figure7")
    return directory / "figure7.png", directory / "figure7.md"


def figure7(out: Annotated[Optional[Path], typer.Option(
                "--out", help="PNG to write (default: a fresh results/figure7-<time>/ with the "
                "PNG and the report).")] = None,
            report: Annotated[Optional[Path], typer.Option(
                "--report", help="Markdown to write (with --out).")] = None,
            scene_file: Annotated[Path, typer.Option("--scene", help="Scene or scenario.")] = Path(
                "cornell_box"),
            bins: Annotated[int, typer.Option("--bins")] = 256,
            many: Annotated[str, typer.Option("--many", help="A_min of panel (a).")] = "1/1024",
            few: Annotated[str, typer.Option("--few", help="A_min of (b) and (c).")] = "1/256",
            push_down: Annotated[int, typer.Option("--push-down", help="1 or 2, panel (c).")] = 1,
            bounces: Annotated[int, typer.Option("--bounces", min=0)] = 3,
            storage: StorageOpt = "dense",
            size: Annotated[int, typer.Option("--size", min=16, help="Panel side, px.")] = 320,
            repeats: Annotated[int, typer.Option("--repeats", min=1, help="Timed frames per "
                                                 "panel (the median is shown).")] = 1,
            backend: Annotated[str, typer.Option("--backend")] = "reference",
            device: Annotated[Optional[str], typer.Option("--device")] = None,
            force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite outputs.")] = False,
            memory_limit_gb: MemoryOpt = DEFAULT_MEMORY_LIMIT_GB,
            ) -> None:
    """The paper's Figure 7: more patches without push-down against fewer patches with it,
    side by side with NP, NL and frame times; writes a PNG and, where asked or with neither
    path given, a short markdown report."""
    from framework.dynamic import figure7 as fig

    if push_down not in (1, 2):
        raise ConfigError("command line", "--push-down", push_down, "1 or 2")
    check_storage(storage)
    out, report = figure7_outputs(out, report)
    check_outputs({"--out": out, "--report": report}, force)
    check_bounces(bounces, key="--bounces")
    check_image_size(size, size, "command line", "--size")
    configs = [(label, dataclasses.replace(config, storage=storage)) for label, config in
               fig.panel_configs(check_bins(bins, key="--bins"), parse_amin(many, key="--many"),
                                 parse_amin(few, key="--few"), push_down)]
    scene = load_scene_or_scenario(scene_file)
    if scene.camera is None:
        raise ConfigError(scene.source, "camera", None, "a scene with a camera (the panels' view)")
    for _, config in configs:
        check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb",
                     image=(size, size), frames=len(configs) + repeats)
    chosen = backend_from_options(backend, device)
    device = chosen.device
    console = make_console()
    panels = []
    for label, config in configs:
        console.print(f"{label}: {config.label()} ...")
        panels.append(fig.measure_panel(chosen, scene, label, config, bounces, size, repeats))
    fig.write_figure(out, fig.compose(panels), force)
    size_kb = f"{out.stat().st_size / 1024:.0f} KB"
    if report is None:
        console.print(f"wrote {out} ({size_kb}); no report (--report MD writes one)")
        return
    command = shlex.join(["linkbench", *sys.argv[1:]])
    figure = os.path.relpath(out, report.parent)
    fig.write_markdown(report, fig.markdown(panels, figure, backend, device, bounces, command),
                       force)
    console.print(f"wrote {out} ({size_kb}) and {report}")


def register(app: typer.Typer) -> None:
    app.command("figure7")(figure7)
