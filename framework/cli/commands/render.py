"""``linkbench render``: one configuration lit with K bounces and rendered to a PNG.

Creates links, computes direct light and K bounces on one backend and device, and writes an
image (and optionally its linear radiance). Outputs are written atomically and never overwrite an
existing file unless ``--force``; every output is checked before any work
(``framework.core.atomic.check_outputs``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from framework.cli import options
from framework.cli.options import (DEFAULT_MEMORY_LIMIT_GB, AminOpt, BackendOpt, BinsOpt,
                                   BouncesOpt, DeviceOpt, ForceOpt, MemoryOpt, MethodOpt, PushOpt,
                                   Scenario, StorageOpt, camera_for, light_config)
from framework.core.atomic import check_outputs
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.image import draw_outlines, outline_mask, patch_image, tone_map, write_png, write_raw
from framework.core.scene import is_number
from framework.core.stages import RenderOptions
from framework.harness.models.memory import check_memory
from framework.harness.sweep.scenario import load_scene_or_scenario


def _check_exposure(exposure: float) -> float:
    if not is_number(exposure) or exposure < 0:
        raise ConfigError("command line", "--exposure", exposure, "a finite number >= 0")
    return exposure


def render(scene_file: Scenario, out: Annotated[Path, typer.Option("--out", help="PNG to write.")],
           method: MethodOpt = "ar", bins: BinsOpt = 64, amin: AminOpt = "1/64",
           bounces: BouncesOpt = 3, backend: BackendOpt = "reference", device: DeviceOpt = None,
           push_down: PushOpt = 0, storage: StorageOpt = "dense",
           raw: Annotated[Optional[Path], typer.Option("--raw", help="Also write linear radiance, "
                                                       "(H, W, 3) float32 .npy.")] = None,
           patches: Annotated[bool, typer.Option("--patches", metavar="",
                                                 help="Draw patch outlines.")] = False,
           smooth: Annotated[bool, typer.Option("--smooth", metavar="", help="Bilinear smoothing of leaf "
                                                "values.")] = False,
           exposure: Annotated[float, typer.Option("--exposure", min=0.0)] = 1.0,
           camera_position: Annotated[Optional[str], typer.Option("--camera-position")] = None,
           look_at: Annotated[Optional[str], typer.Option("--look-at")] = None,
           fov: Annotated[Optional[float], typer.Option("--fov", help="Vertical fov, deg.")] = None,
           size: Annotated[Optional[str], typer.Option("--size", help="WIDTHxHEIGHT.")] = None,
           force: ForceOpt = False, memory_limit_gb: MemoryOpt = DEFAULT_MEMORY_LIMIT_GB) -> None:
    """Create links, light the scene with K bounces and render it to a PNG.

    Display: clamp(exposure L, 0, 1)^(1/2.2) as 8-bit sRGB. The camera is the scene's unless
    overridden; --patches draws the compact tree's patch outlines (the paper's Figure 6)."""
    config = light_config(method, bins, amin, push_down, bounces, storage)
    _check_exposure(exposure)
    check_outputs({"--out": out, "--raw": raw}, force)
    scene = load_scene_or_scenario(scene_file)
    camera = camera_for(scene, camera_position, look_at, fov, size)
    check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb",
                 image=(camera.width, camera.height))
    chosen, run = options.run_light(scene, config, bounces, backend, device)
    radiance = chosen.render(run.creation.scene, run.creation.tree, run.light.light, camera,
                             RenderOptions(smooth=smooth, outlines=patches))
    pixels = tone_map(radiance, exposure)
    if patches:
        geometry = SceneGeometry.build(scene, config)
        pixels = draw_outlines(pixels, outline_mask(patch_image(geometry, run.host.tree, camera)))
    typer.echo(f"wrote {write_png(out, pixels, force)}")
    if raw is not None:
        typer.echo(f"wrote {write_raw(raw, radiance, force)}")


def register(app: typer.Typer) -> None:
    app.command("render")(render)
