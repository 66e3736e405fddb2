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
    configs = list(dict.fromkeys(point.config for point in loaded.points))
    target = backend_from_options(backend, device)
    typer.echo(MARKDOWN_HEADER)
    for config in configs:
        _, host = link_creation(target, loaded.scene, config)
        lines = markdown_rows(config.label(), level_memory(host.tree, host.recoded, config))
        typer.echo("\n".join(lines if per_level else lines[-1:]))


def register(app: typer.Typer) -> None:
    app.command()(memory)
