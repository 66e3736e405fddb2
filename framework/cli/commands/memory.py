"""``linkbench memory SCENARIO``: where the light's memory goes, per transport stage and tree
level, in the dense and the sparse light storage (``framework.harness.models.light_memory``)."""

from __future__ import annotations

from pathlib import Path

import typer

from framework.cli.options import BackendOpt, DeviceOpt, backend_from_options
from framework.harness.measure.runs import link_creation
from framework.harness.models.light_memory import MARKDOWN_HEADER, level_memory, markdown_rows
from framework.harness.sweep.scenario import load_scenario


def memory(scenario: Path = typer.Argument(..., help="Scenario YAML file (its configurations "
                                           "are used, its backends are not)."),
           backend: BackendOpt = "reference", device: DeviceOpt = None,
           per_level: bool = typer.Option(False, "--per-level", help="One row per tree level "
                                          "besides the sum."),
           ) -> None:
    """Prints a Markdown table: per configuration (and level), the bins each stage touches as a
    % of the level's bins and the MiB of every light array, dense and sparse (float4 values,
    int32 keys and indices)."""
    loaded = load_scenario(scenario)
    points = {(point.scene, point.config): point for point in loaded.points}
    target = backend_from_options(backend, device)
    typer.echo(MARKDOWN_HEADER)
    for (scene, config), point in points.items():
        _, host = link_creation(target, loaded.scene_of(point), config)
        label = f"{scene} {config.label()}" if scene else config.label()
        lines = markdown_rows(label, level_memory(host.tree, host.recoded, config))
        typer.echo("\n".join(lines if per_level else lines[-1:]))


def register(app: typer.Typer) -> None:
    app.command()(memory)
