"""``linkbench solve``: one configuration's per-leaf light results as a compressed ``.npz``.

Creates links, computes direct light and K bounces on one backend and device, and writes each
compact leaf's key, geometry, direct light and exitant radiance (``SOLVE_ARRAYS``), atomically and
never over an existing file unless ``--force``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from framework.cli import options
from framework.cli.options import (DEFAULT_MEMORY_LIMIT_GB, AminOpt, BackendOpt, BinsOpt,
                                   BouncesOpt, DeviceOpt, ForceOpt, MemoryOpt, MethodOpt, PushOpt,
                                   Scenario, StorageOpt, light_config)
from framework.core.atomic import check_outputs
from framework.core.config import format_amin
from framework.core.geometry import SceneGeometry
from framework.core.image import atomic_write
from framework.core.treeindex import decode
from framework.harness.measure.runs import LightRun
from framework.harness.models.memory import check_memory
from framework.harness.sweep.scenario import load_scene_or_scenario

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


def solve(scene_file: Scenario,
          out: Annotated[Path, typer.Option("--out", help="The .npz file to write.")],
          method: MethodOpt = "ar", bins: BinsOpt = 64, amin: AminOpt = "1/64",
          bounces: BouncesOpt = 3, backend: BackendOpt = "reference", device: DeviceOpt = None,
          push_down: PushOpt = 0, storage: StorageOpt = "dense", force: ForceOpt = False,
          memory_limit_gb: MemoryOpt = DEFAULT_MEMORY_LIMIT_GB) -> None:
    """Create links and K bounces, and write the per-leaf results as a compressed .npz."""
    config = light_config(method, bins, amin, push_down, bounces, storage)
    check_outputs({"--out": out}, force)
    scene = load_scene_or_scenario(scene_file)
    check_memory(scene, config, memory_limit_gb, "command line", "--memory-limit-gb")
    chosen, run = options.run_light(scene, config, bounces, backend, device)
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
    app.command("solve")(solve)
