"""``linkbench quality``: each configuration's image against a path-traced reference, with times.

The reference is Mitsuba 3 (``scalar_rgb``, the optional extra ``linkbench[quality]``), rendered
once per scene, camera, size, samples and depth and cached (``harness.quality.pathtraced``). The
metrics are ``harness.quality.metrics``'s; ``--out DIR`` writes the report of
``report.quality_report`` (table, CSV, Pareto plot, error images) with the command, date and
versions in its header.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from framework.cli.options import camera_for, config_from_options
from framework.core.atomic import check_outputs
from framework.core.config import LinkConfig, check_bounces, format_amin
from framework.core.errors import ConfigError
from framework.core.registry import create_backend, get_backend, pick_device
from framework.harness.measure.environment import environment
from framework.harness.models.memory import check_memory
from framework.harness.quality.pathtraced import MitsubaMissingError, load_mitsuba
from framework.harness.quality.points import QualityPoint, QualitySettings, evaluate
from framework.harness.sweep.scenario import load_scene_or_scenario

ListOpt = Annotated[str, typer.Option(help="Comma-separated values.")]


def _items(text: str, key: str) -> list[str]:
    items = [part.strip() for part in text.split(",") if part.strip()]
    if not items:
        raise ConfigError("command line", key, text, "a comma-separated list, e.g. 64,256")
    return items


def _integers(text: str, key: str) -> list[int]:
    items = _items(text, key)
    if not all(item.isascii() and item.isdigit() for item in items):
        raise ConfigError("command line", key, text, "comma-separated non-negative integers")
    return [int(item) for item in items]


def configurations(methods: str, bins: str, amins: str, push_downs: str) -> list[LinkConfig]:
    """bins x A_min x method x push-down from the comma lists of the options.

    Raises:
        ConfigError: naming the option whose value is bad.
    """
    return [config_from_options(n, a, m, p) for m in _items(methods, "--method")
            for n in _integers(bins, "--bins") for a in _items(amins, "--amin")
            for p in _integers(push_downs, "--push-down")]


def _check_settings(samples: int, block: int, repeats: int) -> None:
    for key, value, high in (("--samples", samples, 1 << 16), ("--block", block, 4096),
                             ("--repeats", repeats, 100)):
        if not 1 <= value <= high:
            raise ConfigError("command line", key, value, f"an integer in [1, {high}]")


def _echo(point: QualityPoint) -> None:
    c = point.config
    typer.echo(f"K={point.bounces} {c.method.upper()} {c.bins:4d} bins A_min "
               f"{format_amin(c.a_min):>6} m={c.push_down}: NL={point.num_links:8d} "
               f"links {point.link_ms:9.1f} ms frame {point.frame_ms:9.1f} ms  "
               f"error {point.metrics.error:6.1%} bias {point.metrics.bias:+6.1%}")


def report_header(backend: str, device: str, size: str, settings: QualitySettings,
                  bounces: list[int]) -> str:
    """The report's header: command, date, versions, CPU and the settings of the comparison."""
    env = environment()
    packages = ", ".join(f"{name} {version}" for name, version in env["packages"].items()
                         if version)
    mitsuba = load_mitsuba().__version__
    depths = ", ".join(f"K={k}: depth {k + 2}" for k in bounces)
    return (f"# Quality against a path tracer\n\n"
            f"Command: `linkbench quality {shlex.join(sys.argv[2:])}`  \n"
            f"Date: {env['date']}; commit {env['commit']}  \n"
            f"Versions: Python {env['python']}, {packages}, mitsuba {mitsuba}  \n"
            f"Times: backend {backend} on {device} ({env['cpu']}, {env['cpu_count']} cores), "
            f"fastest of {settings.repeats} run(s), wall clock after a synchronise  \n"
            f"Reference: Mitsuba 3 path tracer, scalar_rgb, {settings.samples} spp, {size}, "
            f"{depths}; the light masked  \n"
            f"Metric: relative mean absolute error of luminance over {settings.block} x "
            f"{settings.block} block means; bias signed (positive: linkbench brighter); "
            f"linkbench {'smoothed' if settings.smooth else 'flat'}\n")


def quality(scene_file: Annotated[Path, typer.Argument(help="Scene or scenario YAML file.")],
            method: ListOpt = "ar,iv", bins: ListOpt = "64,256",
            amin: ListOpt = "1/16,1/64,1/256,1/1024", push_down: ListOpt = "0",
            bounces: ListOpt = "3",
            samples: Annotated[int, typer.Option(help="Path-traced samples per pixel.")] = 512,
            size: Annotated[str, typer.Option(help="WIDTHxHEIGHT of both images.")] = "128x128",
            block: Annotated[int, typer.Option(help="Tile side of the metric (pixels).")] = 16,
            smooth: Annotated[bool, typer.Option(help="Smoothed linkbench images.")] = True,
            repeats: Annotated[int, typer.Option(help="Timed runs per configuration.")] = 1,
            backend: Annotated[str, typer.Option(help="Registered backend name.")] = "reference",
            device: Annotated[Optional[str], typer.Option(help="Device name or kind.")] = None,
            out: Annotated[Optional[Path], typer.Option(help="Write the report into this "
                                                        "directory.")] = None,
            force: Annotated[bool, typer.Option(help="Overwrite an existing report.")] = False,
            memory_limit_gb: Annotated[float, typer.Option()] = 8.0) -> None:
    """Render each configuration and compare it with a path-traced reference (Mitsuba 3).

    Prints error and bias per configuration; --out DIR writes quality.md, quality.csv,
    pareto.png and error images. Bounce count K is compared with path depth K + 2."""
    configs = configurations(method, bins, amin, push_down)
    ks = [check_bounces(k, key="--bounces") for k in _integers(bounces, "--bounces")]
    _check_settings(samples, block, repeats)
    if out is not None:
        check_outputs({f"--out ({name})": out / name  # every file, before the path tracer
                       for name in ("quality.md", "quality.csv", "pareto.png")}, force)
    scene = load_scene_or_scenario(scene_file)
    camera = camera_for(scene, None, None, None, size)
    for config in configs:
        check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb",
                     image=(camera.width, camera.height))
    try:
        load_mitsuba()
    except MitsubaMissingError as error:
        typer.secho(f"error: {error}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2) from error
    device = pick_device(get_backend(backend), device or "all").name
    settings = QualitySettings(samples=samples, block=block, smooth=smooth, repeats=repeats)
    points = evaluate(create_backend(backend, device), scene, camera, configs, ks, settings,
                      progress=_echo)
    if out is not None:
        from framework.report.quality_report import write_report

        header = report_header(backend, device, f"{camera.width} x {camera.height}", settings,
                               ks)
        for path in write_report(points, out, header):
            typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Adds ``quality`` to the ``linkbench`` app."""
    app.command("quality")(quality)

