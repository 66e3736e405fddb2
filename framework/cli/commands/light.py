"""``linkbench render`` and ``linkbench solve``: the light half for one configuration.

Both create links, compute direct light and K bounces on one backend and device; ``render`` writes
an image, ``solve`` the per-leaf results. Outputs are written atomically and never overwrite an
existing file unless ``--force``; every output is checked before any work
(``framework.core.atomic.check_outputs``).
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from framework.cli.commands.links import config_from_options
from framework.core.atomic import check_outputs
from framework.core.config import LinkConfig, check_bounces, format_amin
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.image import (
    atomic_write,
    draw_outlines,
    outline_mask,
    patch_image,
    tone_map,
    write_png,
    write_raw,
)
from framework.core.registry import create_backend, get_backend, pick_device
from framework.core.scene import Camera, Scene, check_camera, check_image_size, is_number, load_scene, vector3
from framework.core.stages import Backend, RenderOptions, target_label
from framework.core.treeindex import decode
from framework.harness.models.memory import check_memory
from framework.harness.measure.runs import LightRun, light_run

SOLVE_ARRAYS = {
    "key": "(NLf,) int64 global TREE index of each compact leaf",
    "face": "(NLf,) int64 face index", "level": "(NLf,) int64 patch level",
    "i": "(NLf,) int64 patch column (a)", "j": "(NLf,) int64 patch row (b)",
    "centre": "(NLf, 3) float64 patch centre (m)", "area": "(NLf,) float64 patch area (m^2)",
    "direct": "(NLf, 3) float64 E_direct irradiance",
    "exitant": "(NLf, 3) float64 exitant radiance Lout (diffuse: the same in every bin)",
    "num_patches": "NP, patches of the compact tree", "num_links": "NL, links after reduction",
    "num_leaves": "NLf",
    "method, bins, a_min, a_min_text, push_down, bounces, backend, device": "the configuration",
}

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
ForceOpt = Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing output files.")]
MemoryOpt = Annotated[float, typer.Option("--memory-limit-gb", help="Refuse configurations "
                                          "estimated above this (GiB).")]
DEFAULT_MEMORY_LIMIT_GB = 8.0


def load_scene_or_scenario(path: Path) -> Scene:
    """The scene of a scene file or of a scenario file (``framework.harness.sweep.scenario``); plain scene
    files only while that module is not installed."""
    try:
        scenario = importlib.import_module("framework.harness.sweep.scenario")
    except ModuleNotFoundError as error:
        if error.name != "framework.harness.sweep.scenario":
            raise
        return load_scene(path)
    return scenario.load_scene_or_scenario(path)


def _config(method: str, bins: int, amin: str, push_down: int, bounces: int) -> LinkConfig:
    check_bounces(bounces, key="--bounces")
    return config_from_options(bins, amin, method, push_down)


def _check_exposure(exposure: float) -> float:
    if not is_number(exposure) or exposure < 0:
        raise ConfigError("command line", "--exposure", exposure, "a finite number >= 0")
    return exposure


def _run(scene: Scene, config: LinkConfig, bounces: int, backend_name: str,
         device: str | None) -> tuple[Backend, LightRun]:
    device = pick_device(get_backend(backend_name), device or "all").name
    backend = create_backend(backend_name, device)
    started = time.perf_counter()
    run = light_run(backend, scene, config, bounces)
    counts = run.creation.counts
    typer.echo(f"{config.label()} K={bounces} on {target_label(backend_name, device)}: "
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


def leaf_results(geometry: SceneGeometry, run: LightRun) -> dict[str, np.ndarray]:
    """The per-leaf arrays of ``solve`` (see SOLVE_ARRAYS), host NumPy."""
    tree = run.host.tree
    leaves = tree.leaves
    key = tree.key[leaves]
    face, level, i, j = decode(geometry.tree, key)
    size = 1.0 / (1 << level).astype(np.float64)
    faces = geometry.faces
    centre = (faces.origin[face] + ((i + 0.5) * size)[:, None] * faces.u[face]
              + ((j + 0.5) * size)[:, None] * faces.v[face])
    counts = run.creation.counts
    return {"key": key, "face": face, "level": level, "i": i, "j": j, "centre": centre,
            "area": faces.area[face] * size * size, "direct": run.field.direct[leaves],
            "exitant": run.field.exitant[leaves].mean(axis=1),
            "num_patches": np.int64(counts.num_patches), "num_links": np.int64(counts.num_links),
            "num_leaves": np.int64(leaves.size)}


def render(scene_file: Scenario, out: Annotated[Path, typer.Option("--out", help="PNG to write.")],
           method: MethodOpt = "ar", bins: BinsOpt = 64, amin: AminOpt = "1/64",
           bounces: BouncesOpt = 3, backend: BackendOpt = "reference", device: DeviceOpt = None,
           push_down: PushOpt = 0,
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
    config = _config(method, bins, amin, push_down, bounces)
    _check_exposure(exposure)
    check_outputs({"--out": out, "--raw": raw}, force)
    scene = load_scene_or_scenario(scene_file)
    camera = camera_for(scene, camera_position, look_at, fov, size)
    check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb",
                 image=(camera.width, camera.height))
    chosen, run = _run(scene, config, bounces, backend, device)
    radiance = chosen.render(run.creation.scene, run.creation.tree, run.light.light, camera,
                             RenderOptions(smooth=smooth, outlines=patches))
    pixels = tone_map(radiance, exposure)
    if patches:
        geometry = SceneGeometry.build(scene, config)
        pixels = draw_outlines(pixels, outline_mask(patch_image(geometry, run.host.tree, camera)))
    typer.echo(f"wrote {write_png(out, pixels, force)}")
    if raw is not None:
        typer.echo(f"wrote {write_raw(raw, radiance, force)}")


def solve(scene_file: Scenario,
          out: Annotated[Path, typer.Option("--out", help="The .npz file to write.")],
          method: MethodOpt = "ar", bins: BinsOpt = 64, amin: AminOpt = "1/64",
          bounces: BouncesOpt = 3, backend: BackendOpt = "reference", device: DeviceOpt = None,
          push_down: PushOpt = 0, force: ForceOpt = False,
          memory_limit_gb: MemoryOpt = DEFAULT_MEMORY_LIMIT_GB) -> None:
    """Create links and K bounces, and write the per-leaf results as a compressed .npz."""
    config = _config(method, bins, amin, push_down, bounces)
    check_outputs({"--out": out}, force)
    scene = load_scene_or_scenario(scene_file)
    check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb")
    chosen, run = _run(scene, config, bounces, backend, device)
    arrays = leaf_results(SceneGeometry.build(scene, config), run)
    arrays.update(method=np.str_(method), bins=np.int64(bins), a_min=np.float64(config.a_min),
                  a_min_text=np.str_(format_amin(config.a_min)), push_down=np.int64(push_down),
                  bounces=np.int64(bounces), backend=np.str_(backend),
                  device=np.str_(chosen.device))
    atomic_write(out, lambda stream: np.savez_compressed(stream, **arrays), force)
    typer.echo(f"wrote {out}")


solve.__doc__ += "\n\nArrays (NLf = number of compact leaves):\n\n" + "\n\n".join(
    f"{name}: {text}" for name, text in SOLVE_ARRAYS.items())


def register(app: typer.Typer) -> None:
    """Adds ``render`` and ``solve`` to the ``linkbench`` app."""
    app.command("render")(render)
    app.command("solve")(solve)
