"""``linkbench animate SCENARIO.yaml``: a fully dynamic scene, rebuilt and rendered every frame.

Each frame poses the scene at its time, then creates links and the compact tree, computes direct
light and K bounces, and renders, all from scratch; the per-frame times (LC, direct light, IT,
render, whole frame) go to a tidy table and the frames to a GIF or mp4.
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from framework.cli.options import (BackendOpt, DeviceOpt, PushOverrideOpt, SizeOpt,
                                   StorageOverrideOpt, camera_for, parse_size, utc_stamp)
from framework.cli.console import make_console
from framework.core.atomic import check_distinct, check_output_directory
from framework.core.config import check_bounces, check_storage
from framework.core.errors import ConfigError
from framework.core.registry import create_backend, get_backend, pick_device
from framework.core.stages import target_label
from framework.dynamic.animated import AnimatedScenario
from framework.dynamic.frames import (FRAME_GRAPH, POSING, FrameResult, device_posing,
                                     frame_camera, frame_graphs, prepare_ms, run_frames)
from framework.dynamic.movie import check_encoder, write_movie
from framework.flow.pipeline import MODES
from framework.flow.schedule import frame_schedule
from framework.harness.sweep.animation_file import load_animated_scenario
from framework.harness.measure.environment import environment
from framework.harness.results.frames import (
    context_of,
    frame_rows,
    refuse_existing,
    stage_rows,
    summarize,
    write_results,
)
from framework.harness.results.directory import safe_name
from framework.harness.sweep.scenario import resolve

FramesOpt = Annotated[Optional[int], typer.Option("--frames", min=1, help="Frames over one "
                                                  "loop (default: the file's).")]
ResultsOpt = Annotated[Optional[Path], typer.Option("--results", help="Directory of the "
                                                    "per-frame tables (new files only; "
                                                    "none written without it).")]
ModeOpt = Annotated[str, typer.Option("--mode", help="staged or fast.")]
WarmupOpt = Annotated[int, typer.Option("--warmup", min=0, help="Untimed frames first.")]
MAX_FRAMES = 100_000  # frames are kept for the movie; the memory estimate counts them too
PHASE_LABELS = {"scene": "scene (host)", "lc": "LC", "direct": "direct light", "it": "IT",
                "render": "render", "device": "device", "frame": "frame"}


def with_overrides(scenario: AnimatedScenario, bounces: int | None, push_down: int | None,
                   size: str | None, storage: str | None = None) -> AnimatedScenario:
    """The scenario with the command line's bounces, push-down rounds, image size and light
    storage.

    Raises:
        ConfigError: a bad override, naming the option.
    """
    config, render = scenario.config, scenario.render
    if push_down is not None:
        if push_down not in (0, 1, 2):
            raise ConfigError("command line", "--push-down", push_down, "0, 1 or 2")
        config = dataclasses.replace(config, push_down=push_down)
    if storage is not None:
        config = dataclasses.replace(config, storage=check_storage(storage))
    if size is not None:
        camera = camera_for(scenario.scene, None, None, None, size)
        render = dataclasses.replace(render, width=camera.width, height=camera.height)
    if bounces is not None:
        check_bounces(bounces, key="--bounces")
    return dataclasses.replace(scenario, config=config, render=render,
                               bounces=scenario.bounces if bounces is None else bounces)


def run_id(scenario: AnimatedScenario, backend: str, device: str) -> str:
    """``<scenario>-<backend>-<device>-<UTC time>``, one safe path component whatever the names
    hold (``results.safe_name``): the run's id in its rows."""
    name = f"{safe_name(scenario.name)}-{backend}-{device.replace(':', '-')}"
    return f"{safe_name(name)}-{utc_stamp()}"


def check_animation_outputs(out: Path, results: Path | None, force: bool, fps: float,
                            source: str) -> None:
    """The animation file, its format and playback rate, and the results directory where one
    is asked for, all checked before the frames run, and distinct.

    Raises:
        ConfigError, OutputExistsError, EncoderUnavailableError: see ``check_encoder``,
            ``check_output_directory`` and ``refuse_existing``.
    """
    check_distinct({"--out": out, "--results": results})
    check_encoder(out, force, fps, source)
    if results is not None:
        check_output_directory(results, "--results")
        refuse_existing(results)


def _summary_table(summary: dict, title: str) -> Table:
    table = Table(title=title)
    for column in ("phase", "median ms"):
        table.add_column(column, justify="right")
    for phase, ms in summary["median_ms"].items():
        table.add_row(PHASE_LABELS.get(phase, phase), f"{ms:.1f}")
    return table


def _progress(console) -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[last]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    console=console, transient=False)


def _steps(done: list[FrameResult], bounces: int) -> dict[str, Any]:
    """The manifest's record of the frames' steps: the frame schedule's labels, and how many
    frames ran link creation, light and render again on a regrown plan."""
    schedule = [step.label() for step in frame_schedule(bounces)]
    return {"frame_steps": schedule,
            "frames_run_again": sum(len(result.steps) > len(schedule) for result in done)}


def _last(result: FrameResult) -> str:
    c = result.counts
    return f"NP {c.num_patches} NL {c.num_links} {result.phases['frame']:.0f} ms"


def animate(scenario_file: Annotated[Path, typer.Argument(help="Animated scenario YAML.")],
            out: Annotated[Path, typer.Option("--out", help="Animation to write: .gif or .mp4.")],
            frames: FramesOpt = None, backend: BackendOpt = "reference", device: DeviceOpt = None,
            bounces: Annotated[Optional[int], typer.Option("--bounces", min=0)] = None,
            push_down: PushOverrideOpt = None, storage: StorageOverrideOpt = None,
            size: SizeOpt = None, results: ResultsOpt = None,
            mode: ModeOpt = "staged", warmup: WarmupOpt = 1,
            force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite --out.")] = False,
            pose_ahead: Annotated[bool, typer.Option(
                "--pose-ahead/--no-pose-ahead", help="Pose the next frame while this one "
                "renders on the device: on a host thread, or where posed on the device its "
                "pose table.")] = True,
            posing: Annotated[str, typer.Option(
                "--posing", metavar="auto|host|device", help="Pose each frame on the device "
                "from the groups' poses (auto: where the backend can) or on the host.")] = "auto",
            frame_graph: Annotated[str, typer.Option(
                "--frame-graph", metavar="auto|on|off", help="Replay each fast frame posed on "
                "the device as one graph (auto: where the backend can); its stages are then "
                "not timed apart: off times them.")] = "auto",
            ) -> None:
    """Animate a fully dynamic scene: every frame rebuilds links, tree, direct light and K
    bounces, then renders. Writes the animation, and with --results the per-frame times (CSV +
    JSON); reports the median and the worst frame rate."""
    if mode not in MODES:
        raise ConfigError("command line", "--mode", mode, f"one of {list(MODES)}")
    if posing not in POSING:
        raise ConfigError("command line", "--posing", posing, f"one of {list(POSING)}")
    if frame_graph not in FRAME_GRAPH:
        raise ConfigError("command line", "--frame-graph", frame_graph,
                          f"one of {list(FRAME_GRAPH)}")
    if frames is not None and (frames < 1 or frames > MAX_FRAMES):
        raise ConfigError("command line", "--frames", frames, f"an integer in [1, {MAX_FRAMES}]")
    loaded = load_animated_scenario(resolve(scenario_file, scenes=True), frames=frames,
                                    size=parse_size(size))
    scenario = with_overrides(loaded, bounces, push_down, size, storage)
    device = pick_device(get_backend(backend), device or "all").name
    check_animation_outputs(out, results, force, scenario.playback_fps, scenario.source)
    chosen = create_backend(backend, device)
    on_device = device_posing(chosen, posing)
    graphed = frame_graphs(chosen, mode, posing, frame_graph) is not None
    count = frames or scenario.frames
    console = make_console()
    console.print(f"{scenario.name}: {scenario.config.label()} K={scenario.bounces} "
                  f"{scenario.render.width}x{scenario.render.height}, {count} frames on "
                  f"{target_label(backend, device)}, posed on the "
                  f"{'device' if on_device else 'host'}"
                  f"{', each frame one graph' if graphed else ''}")
    build = prepare_ms(chosen, scenario)
    with _progress(console) as progress:
        task = progress.add_task("frames", total=count, last="")
        done = run_frames(chosen, scenario, count, frame_camera(scenario), mode, warmup,
                          on_frame=lambda r: progress.update(task, advance=1, last=_last(r)),
                          pose_ahead=pose_ahead, posing=posing, frame_graph=frame_graph)
    context = context_of(results.name if results else run_id(scenario, backend, device),
                         scenario, backend, device)
    table = frame_rows(context, done)
    summary = summarize(table, build, warmup)
    manifest = {"command": shlex.join(["linkbench", *sys.argv[1:]]), "scenario": str(scenario_file),
                "mode": mode, "pose_ahead": pose_ahead,
                "posing": "device" if on_device else "host", "frame_graph": graphed,
                "storage": scenario.config.storage, "output": str(out),
                "playback_fps": scenario.playback_fps, "environment": environment(),
                **_steps(done, scenario.bounces)}
    # The movie first: should it fail, no results are left behind to refuse a re-run.
    movie = write_movie(out, [r.pixels for r in done], scenario.playback_fps, force)
    paths = (write_results(results, manifest, summary, table, stage_rows(context, done))
             if results else [])
    console.print(_summary_table(summary, f"median per frame ({target_label(backend, device)})"))
    console.print(f"fps: median {summary['fps_median']:.2f}, worst frame "
                  f"{summary['fps_worst']:.2f} ({summary['frame_ms_worst']:.0f} ms); "
                  f"NP {summary['NP']}, NL {summary['NL']}")
    console.print(f"wrote {movie}; " + (f"results: {', '.join(str(p) for p in paths)}" if paths
                  else "per-frame tables not written (--results DIR writes them)"))


def register(app: typer.Typer) -> None:
    """Adds ``animate`` and ``figure7`` to the ``linkbench`` app."""
    app.command("animate")(animate)
