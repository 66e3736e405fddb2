"""``linkbench links SCENE.yaml ... --out FILE.npz``: export one configuration's links."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from framework.cli.console import make_console
from framework.cli.options import StorageOpt, config_from_options
from framework.core.atomic import check_outputs
from framework.core.geometry import SceneGeometry
from framework.core.registry import get_backend, pick_device
from framework.core.stages import target_label
from framework.harness.results.export import link_arrays, write_npz
from framework.harness.models.memory import check_memory
from framework.harness.measure.runs import host_link_creation
from framework.harness.sweep.scenario import load_scene_or_scenario


def links(scene: Path = typer.Argument(..., help="Scene or scenario YAML file."),
          bins: int = typer.Option(..., help="Bins n = 4 k^2, e.g. 64 or 256."),
          amin: str = typer.Option(..., help="A_min in m^2, e.g. 1/1024."),
          method: str = typer.Option("ar", help="ar (Antiradiance) or iv (Implicit Visibility)."),
          push_down: int = typer.Option(0, help="Push-down rounds m (0, 1 or 2)."),
          storage: StorageOpt = "dense",
          backend: str = typer.Option("reference", help="Backend name."),
          device: Optional[str] = typer.Option(None, help="Device name or kind (default: the "
                                               "backend's first device)."),
          out: Path = typer.Option(..., help="Output .npz file (never overwritten without --force)."),
          force: bool = typer.Option(False, "--force", metavar="", help="Overwrite an existing --out."),
          memory_limit_gb: float = typer.Option(8.0, help="Refuse configurations estimated above this."),
          ) -> None:
    """Export final links, compact tree and recoded links of one configuration as .npz.

    Arrays: sender, receiver (+ _face/_level/_i/_j), tree_key/level/parent/first_child,
    recoded_src/dst/kind/weight/dist, tree_offset, face_names, and the scalars NP, NL, NL_final,
    bins, a_min, method, push_down, rounds, MB (see the README).
    """
    loaded = load_scene_or_scenario(scene)
    config = config_from_options(bins, amin, method, push_down, storage)
    check_outputs({"--out": out}, force)
    check_memory(loaded, config, memory_limit_gb, "command line", "--memory-limit-gb")
    device = pick_device(get_backend(backend), device or "all").name
    result, host = host_link_creation(backend, device, loaded, config)
    write_npz(out, link_arrays(SceneGeometry.build(loaded, config), host, result.counts), force)
    c = result.counts
    make_console().print(f"{config.label()} on {target_label(backend, device)}: NP={c.num_patches} "
                         f"NL={c.num_links} MB={c.megabytes:.2f} rounds={c.rounds} -> {out}")


def register(app: typer.Typer) -> None:
    app.command()(links)
