"""The options the ``linkbench`` commands share, and their parsing into framework values.

One place for each option's name, help and check (``--backend``, ``--device``, ``--method``,
``--bins``, ``--amin``, ``--push-down``, ``--storage``, ``--bounces``, ``--force``, ``--memory-limit-gb``,
``--size`` and the camera overrides), so every command spells and checks them alike; a command
module imports from here, never from another command module.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from framework.core.config import (LinkConfig, check_bins, check_bounces, check_storage,
                                  parse_amin)
from framework.core.errors import ConfigError
from framework.core.registry import create_backend, get_backend, pick_device
from framework.core.scene import Camera, Scene, check_camera, check_image_size, is_number, vector3
from framework.core.stages import Backend, target_label
from framework.harness.measure.runs import LightRun, light_run

Scenario = Annotated[Path, typer.Argument(help="Scene or scenario YAML file.", exists=False)]
MethodOpt = Annotated[str, typer.Option("--method", help="ar (Antiradiance) or iv (Implicit "
                                        "Visibility).")]
BinsOpt = Annotated[int, typer.Option("--bins", help="Directional bins n = 4 k^2 (64, 256).")]
AminOpt = Annotated[str, typer.Option("--amin", help="A_min in m^2, e.g. 1/1024 or 0.001.")]
BouncesOpt = Annotated[int, typer.Option("--bounces", min=0, help="Light bounces K.")]
BackendOpt = Annotated[str, typer.Option("--backend", help="Registered backend name.")]
DeviceOpt = Annotated[Optional[str], typer.Option("--device", help="Device name or kind "
                                                  "(default: the backend's first device).")]
PushOpt = Annotated[int, typer.Option("--push-down", help="Push-down rounds m (0, 1, 2).")]
PushOverrideOpt = Annotated[Optional[int], typer.Option(
    "--push-down", help="Push-down rounds m (0, 1, 2), overrides the file.")]
StorageOpt = Annotated[str, typer.Option("--storage", help="Light storage: dense (the paper's "
                                          "bins) or sparse (docs/spec-choices.md).")]
StorageOverrideOpt = Annotated[Optional[str], typer.Option(
    "--storage", help="Light storage: dense (the paper's bins) or sparse "
    "(docs/spec-choices.md), overrides the file.")]
SizeOpt = Annotated[Optional[str], typer.Option("--size", help="WIDTHxHEIGHT.")]
ForceOpt = Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing output files.")]
MemoryOpt = Annotated[float, typer.Option("--memory-limit-gb", help="Refuse configurations "
                                          "estimated above this (GiB).")]
DEFAULT_MEMORY_LIMIT_GB = 8.0


def config_from_options(bins: int, amin: str, method: str, push_down: int,
                        storage: str = "dense") -> LinkConfig:
    """A LinkConfig from command-line values, with errors naming the option."""
    check_bins(bins, "command line", "--bins")
    if method not in ("ar", "iv"):
        raise ConfigError("command line", "--method", method, "ar or iv")
    if push_down not in (0, 1, 2):
        raise ConfigError("command line", "--push-down", push_down, "0, 1 or 2")
    return LinkConfig(bins, parse_amin(amin, "command line", "--amin"), method, push_down,
                      check_storage(storage))


def light_config(method: str, bins: int, amin: str, push_down: int, bounces: int,
                 storage: str = "dense") -> LinkConfig:
    """``config_from_options`` with ``--bounces`` checked too."""
    check_bounces(bounces, key="--bounces")
    return config_from_options(bins, amin, method, push_down, storage)


def backend_from_options(backend: str, device: str | None) -> Backend:
    """The backend named by ``--backend`` on ``--device`` (default: its first usable device).

    Raises:
        BackendUnavailableError: unknown or unavailable backend, absent device (one line).
        DeviceUnusableError: every matching device failed its probe.
    """
    return create_backend(backend, pick_device(get_backend(backend), device or "all").name)


def run_light(scene: Scene, config: LinkConfig, bounces: int, backend_name: str,
              device: str | None) -> tuple[Backend, LightRun]:
    """Link creation and ``bounces`` bounces of one configuration on the options' backend, with
    one line of counts and time printed."""
    backend = backend_from_options(backend_name, device)
    started = time.perf_counter()
    run = light_run(backend, scene, config, bounces)
    counts = run.creation.counts
    typer.echo(f"{config.label()} K={bounces} on {target_label(backend_name, backend.device)}: "
               f"NP={counts.num_patches} NL={counts.num_links} "
               f"({time.perf_counter() - started:.2f} s)")
    return backend, run


def _vector(text: str | None, key: str) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ConfigError("command line", key, text,
                          "three comma-separated numbers, e.g. 0.5,0.5,2")
    return vector3(values, "command line", key)


def parse_size(text: str | None) -> tuple[int, int] | None:
    """``WIDTHxHEIGHT`` (ASCII digits) as (width, height), bounded like a scene's camera.

    Raises:
        ConfigError: naming ``--size``.
    """
    if text is None:
        return None
    parts = text.lower().split("x")
    # str.isdigit() accepts '²' and other digits that int() refuses.
    if len(parts) != 2 or not all(p.isascii() and p.isdigit() for p in parts):
        raise ConfigError("command line", "--size", text, "WIDTHxHEIGHT, e.g. 512x512")
    return check_image_size(int(parts[0]), int(parts[1]), "command line", "--size")


def camera_for(scene: Scene, position: str | None, look_at: str | None, fov: float | None,
               size: str | None) -> Camera:
    """The scene's camera with the command line's overrides.

    Raises:
        ConfigError: a bad override, or no camera in the scene and no --camera-position and
            --look-at given.
    """
    pos, target = _vector(position, "--camera-position"), _vector(look_at, "--look-at")
    dims = parse_size(size)
    if scene.camera is None and (pos is None or target is None):
        raise ConfigError(scene.source, "camera", None,
                          "a camera in the scene, or --camera-position and --look-at")
    camera = scene.camera or Camera(position=pos, look_at=target)
    changes = {"position": pos, "look_at": target, "vertical_fov_deg": fov}
    if dims is not None:
        changes.update(width=dims[0], height=dims[1])
    camera = dataclasses.replace(camera, **{k: v for k, v in changes.items() if v is not None})
    if not is_number(camera.vertical_fov_deg) or not 0 < camera.vertical_fov_deg < 180:
        raise ConfigError("command line", "--fov", camera.vertical_fov_deg, "degrees in (0, 180)")
    if camera.position == camera.look_at:
        raise ConfigError("command line", "--look-at", camera.look_at,
                          "a point other than the camera position")
    overridden = pos is not None or target is not None
    return check_camera(camera, "command line" if overridden else scene.source, "camera")


def utc_stamp() -> str:
    """The UTC time as ``YYYYMMDDTHHMMSSZ``, for names of results."""
    return dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def fresh_results(command: str) -> Path:
    """A directory ``results/<command>-<UTC time>`` that does not exist yet (``-2``, ``-3``
    ... after the time where one does): where a command writes what no option placed."""
    base = Path("results") / f"{command}-{utc_stamp()}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path
