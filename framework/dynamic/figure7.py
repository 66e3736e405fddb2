"""The paper's Figure 7: push-down of links against more patches.

Pushing the receiver end of links down one or two levels (ALGORITHM.md section 4, paper section
5.2) reduces banding, so fewer patches with push-down look as good as more patches without. The
figure shows, side by side and under the same camera, (a) many patches without push-down, (b) few
patches without push-down, (c) the same few patches with push-down, each labelled with NP, NL and
its measured frame time (links, tree, direct light, K bounces and render, from scratch). A
second row repeats the upper part of every image with the same contrast stretch, where banding
shows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from framework.core.config import LinkConfig, format_amin
from framework.core.image import atomic_write
from framework.core.scene import Scene
from framework.core.stages import Backend
from framework.dynamic.animated import AnimatedScenario, RenderSettings
from framework.dynamic.animation import Animation
from framework.dynamic.frames import FrameResult, frame_camera, prepare_ms, render_frame
from framework.dynamic.movie import palette_image

PAPER = ("Paper (GTX 260, Antiradiance, 3 bounces, 256 bins): left 21k patches at 13 fps "
         "without push-down; right 7.6k patches at 30 fps with push-down.")
CAPTION_HEIGHT = 58
PNG_BUDGET_BYTES = 240 * 1024
MARGIN = 6
DETAIL_FRACTION = 0.45
DETAIL_GAIN = 3.0


@dataclass
class Panel:
    """One configuration of the figure: its label, its median frame and the frames timed."""

    label: str
    config: LinkConfig
    frame: FrameResult
    frame_ms: list[float]


def panel_configs(bins: int, many: float, few: float,
                  push_down: int) -> list[tuple[str, LinkConfig]]:
    """(label, LinkConfig) of the three panels, all Antiradiance."""
    return [("(a)", LinkConfig(bins, many, "ar", 0)), ("(b)", LinkConfig(bins, few, "ar", 0)),
            ("(c)", LinkConfig(bins, few, "ar", push_down))]


def rms_difference(pixels: np.ndarray, reference: np.ndarray) -> float:
    """RMS difference of two (H, W, 3) uint8 images, in 8-bit display values."""
    delta = pixels.astype(np.float64) - reference.astype(np.float64)
    return float(np.sqrt(np.mean(delta * delta)))


def static_scenario(scene: Scene, config: LinkConfig, bounces: int, size: int) -> AnimatedScenario:
    """A scenario without motion, so a still is timed exactly as an animation frame."""
    return AnimatedScenario(name="figure7", source=scene.source,
                            animation=Animation(scene=scene, groups=(), duration=1.0),
                            config=config, bounces=bounces, frames=1,
                            render=RenderSettings(width=size, height=size, smooth=True))


def measure_panel(backend: Backend, scene: Scene, label: str, config: LinkConfig, bounces: int,
                  size: int, repeats: int = 1) -> Panel:
    """Renders one panel ``repeats`` times (after the backend's build) and keeps the median."""
    scenario = static_scenario(scene, config, bounces, size)
    prepare_ms(backend, scenario)
    camera = frame_camera(scenario)
    frames = [render_frame(backend, scenario, 0.0, camera) for _ in range(repeats)]
    order = np.argsort([f.phases["frame"] for f in frames])
    return Panel(label, config, frames[int(order[len(order) // 2])],
                 [f.phases["frame"] for f in frames])


def _caption(panel: Panel) -> list[str]:
    c, counts, phases = panel.config, panel.frame.counts, panel.frame.phases
    return [f"{panel.label} A_min {format_amin(c.a_min)}, push-down {c.push_down}",
            f"NP {counts.num_patches}, NL {counts.num_links / 1e3:.0f}k",
            f"{phases['frame']:.0f} ms/frame (LC {phases['lc']:.0f}, IT {phases['it']:.0f})"]


def _font(draw, lines: list[str], width: int):
    """The largest default font (9-13 px) whose longest caption line fits ``width``."""
    from PIL import ImageFont

    for size in range(13, 8, -1):
        font = ImageFont.load_default(size=size)
        if max(draw.textlength(line, font=font) for line in lines) <= width:
            return font
    return font


def detail(pixels: np.ndarray, centre: np.ndarray, gain: float = DETAIL_GAIN) -> np.ndarray:
    """The upper part of an image (ceiling and back wall, where banding shows), contrast
    stretched about ``centre`` ((3,) float, the same for every panel) by ``gain``.

    Args:
        pixels: (H, W, 3) uint8. Returns (round(DETAIL_FRACTION H), W, 3) uint8.
    """
    rows = pixels[:round(DETAIL_FRACTION * pixels.shape[0])].astype(np.float64)
    return np.clip(centre + gain * (rows - centre), 0, 255).round().astype(np.uint8)


def compose(panels: list[Panel]) -> np.ndarray:
    """The panels side by side with their captions below, then a row of their contrast-stretched
    details (``detail``), (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    height, width = panels[0].frame.pixels.shape[:2]
    first = panels[0].frame.pixels
    centre = first[:round(DETAIL_FRACTION * height)].reshape(-1, 3).mean(axis=0)
    details = [detail(p.frame.pixels, centre) for p in panels]
    top = height + CAPTION_HEIGHT + 2 * MARGIN
    canvas = Image.new("RGB", (len(panels) * (width + MARGIN) + MARGIN,
                               top + details[0].shape[0] + 20 + MARGIN), "white")
    draw = ImageDraw.Draw(canvas)
    font = _font(draw, [line for p in panels for line in _caption(p)], width)
    for index, panel in enumerate(panels):
        left = MARGIN + index * (width + MARGIN)
        canvas.paste(Image.fromarray(panel.frame.pixels), (left, MARGIN))
        for line, text in enumerate(_caption(panel)):
            draw.text((left, height + MARGIN + 4 + 17 * line), text, fill=(0, 0, 0), font=font)
        canvas.paste(Image.fromarray(details[index]), (left, top + 20))
    draw.text((MARGIN, top + 2), f"upper part of each image, contrast x{DETAIL_GAIN:g} "
              "(the same for all three): banding", fill=(0, 0, 0), font=font)
    return np.asarray(canvas)


def _png_bytes(image) -> bytes:
    import io

    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def write_figure(path: Path, pixels: np.ndarray, force: bool = False,
                 budget: int = PNG_BUDGET_BYTES) -> Path:
    """Writes the figure as an RGB PNG, or as a Floyd-Steinberg dithered palette PNG where the
    RGB file would exceed ``budget`` bytes (a palette without dithering would draw contours of
    its own into smooth shading, which is exactly what the figure is about)."""
    from PIL import Image

    image = Image.fromarray(np.ascontiguousarray(pixels), mode="RGB")
    data = _png_bytes(image)
    if len(data) > budget:
        data = _png_bytes(palette_image(pixels))
    return atomic_write(path, lambda stream: stream.write(data), force)


def _table(panels: list[Panel]) -> list[str]:
    header = ("| panel | bins | A_min | push-down | NP | NL | LC ms | direct ms | IT ms | "
              "render ms | frame ms | fps | RMS vs (a) |")
    rows = [header, "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    reference = panels[0].frame.pixels
    for p in panels:
        c, n, t = p.config, p.frame.counts, p.frame.phases
        rows.append(f"| {p.label} | {c.bins} | {format_amin(c.a_min)} | {c.push_down} | "
                    f"{n.num_patches} | {n.num_links} | {t['lc']:.0f} | {t['direct']:.0f} | "
                    f"{t['it']:.0f} | {t['render']:.0f} | {t['frame']:.0f} | "
                    f"{1e3 / t['frame']:.2f} | {rms_difference(p.frame.pixels, reference):.2f} |")
    return rows


def markdown(panels: list[Panel], figure: str, backend: str, device: str, bounces: int,
             command: str) -> str:
    """The report: what is compared, the table of counts and times, the paper's numbers."""
    ratio = panels[0].frame.counts.num_patches / max(panels[-1].frame.counts.num_patches, 1)
    intro = ("Hierarchical radiosity shows banding where neighbouring receivers gather from "
             "senders at different levels. Pushing the receiver end of every link down to the "
             "children of its receiver (paper section 5.2) spreads each sender over finer "
             f"receivers without adding patches. (a) has {ratio:.1f}x the patches of (b) and (c); "
             "(b) and (c) have the same patches, without and with push-down. The lower row shows "
             "the upper part of each image (ceiling and back wall) with its contrast stretched "
             "alike, where banding shows. The last column of the table is each image's RMS "
             "difference from (a), in 8-bit display values: it measures how far the overall "
             "light moves, not banding, which (a) has too.")
    method = (f"Antiradiance, {bounces} bounces, bilinear smoothing of leaf values; every panel "
              f"is one frame built from scratch on `{backend}` ({device}); times are the median "
              "frame, host wall clock, per phase (LC: upload and link creation; direct: direct "
              "and initial light; IT: the bounces).")
    if panels[0].config.storage != "dense":
        method += (f" The light is kept in the {panels[0].config.storage} storage "
                   f"(storage={panels[0].config.storage}; docs/spec-choices.md).")
    lines = ["# Figure 7: push-down against more patches", "", f"![Figure 7]({figure})", "",
             intro, "", method, "", *_table(panels), "", PAPER, "", f"Made with `{command}`.", ""]
    return "\n".join(lines)


def write_markdown(path: Path, text: str, force: bool = False) -> Path:
    """Writes the report atomically (refusing an existing file unless ``force``)."""
    return atomic_write(path, lambda s: s.write(text.encode()), force)

