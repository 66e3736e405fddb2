"""Writing frames as an animation: GIF through Pillow, mp4 through an ``ffmpeg`` executable.

Both are written atomically (``framework.core.image.atomic_write``) and never overwrite a file unless
asked. An mp4 needs ``ffmpeg`` on PATH (libx264); without it ``check_encoder`` says so before any
frame is computed, and a GIF remains available. A GIF stores each frame's delay in 1/100 s as a
16-bit number, so its playback rate is at least 1 / 655.35 s (``MIN_GIF_FPS``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from framework.core.atomic import check_output_file
from framework.core.errors import ConfigError, LinkbenchError
from framework.core.image import atomic_write

FORMATS = (".gif", ".mp4")
MIN_GIF_DELAY_MS = 20  # what browsers show; shorter delays are drawn slower, not faster
MAX_GIF_DELAY_MS = 655_350  # 65535 hundredths of a second
MIN_GIF_FPS = 1000.0 / MAX_GIF_DELAY_MS


class EncoderUnavailableError(LinkbenchError, RuntimeError):
    """No encoder for the requested animation format is installed."""


def gif_delay_ms(fps: float) -> int:
    """A GIF frame's delay at ``fps`` frames per second, in ms (at least MIN_GIF_DELAY_MS)."""
    return max(MIN_GIF_DELAY_MS, round(1000.0 / fps))


def check_encoder(path: Path, force: bool = False, fps: float | None = None,
                  source: str = "command line", key: str = "animation.playback_fps") -> str:
    """The format of ``path`` (``gif`` or ``mp4``), checked with the output path and the
    playback rate before any frame is computed.

    Args:
        fps: the playback rate (None: not checked); ``source`` and ``key`` name where it came
            from in errors.
    Raises:
        EncoderUnavailableError: an unknown suffix, or mp4 without ``ffmpeg`` on PATH.
        OutputExistsError: ``path`` exists and ``force`` is False.
        ConfigError: ``path`` is not a regular file or cannot be written (``check_output_file``),
            or a GIF's ``fps`` is below MIN_GIF_FPS.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise EncoderUnavailableError(f"{path}: suffix {suffix!r}, expected one of {list(FORMATS)}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise EncoderUnavailableError(f"{path}: writing mp4 needs the ffmpeg executable on PATH "
                                      "(none found); write a .gif instead")
    if suffix == ".gif" and fps is not None and gif_delay_ms(fps) > MAX_GIF_DELAY_MS:
        raise ConfigError(source, key, fps, f"at least {MIN_GIF_FPS:.6g} frames per second for "
                                            "a GIF (a frame shows for at most 655.35 s)")
    check_output_file(path, "--out", force)
    return suffix[1:]


def palette_image(pixels: np.ndarray):
    """(H, W, 3) uint8 as a Pillow palette image: an adaptive 256-colour palette (median cut),
    mapped with Floyd-Steinberg dithering. Without dithering, 256 colours draw contour lines
    into smooth shading that look like the banding of hierarchical radiosity."""
    from PIL import Image

    image = Image.fromarray(np.ascontiguousarray(pixels), mode="RGB")
    palette = image.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    return image.quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG)


def write_gif(path: Path, frames: Sequence[np.ndarray], fps: float, force: bool = False) -> Path:
    """Writes (H, W, 3) uint8 frames as a looping GIF at ``fps`` frames per second.

    Raises:
        EncoderUnavailableError: the GIF cannot hold the delays (identical frames are merged
            into one whose delay is their sum, and a delay is at most 655.35 s).
    """
    images = [palette_image(f) for f in frames]
    duration = gif_delay_ms(fps)

    def write(stream) -> None:
        try:
            images[0].save(stream, format="GIF", save_all=True, append_images=images[1:],
                           duration=duration, loop=0, optimize=True)
        except OverflowError:
            raise EncoderUnavailableError(
                f"{path}: {len(images)} frames at {fps:g} fps: identical frames merge into one "
                "of more than 655.35 s, which a GIF cannot hold; raise playback_fps") from None
    return atomic_write(path, write, force)


def _ffmpeg_command(ffmpeg: str, width: int, height: int, fps: float, target: str) -> list[str]:
    """Raw RGB frames on stdin -> H.264 mp4 (yuv420p needs even sizes: pad by one pixel)."""
    return [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
            "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-",
            "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-c:v", "libx264",
            "-movflags", "+faststart", target]


def write_mp4(path: Path, frames: Sequence[np.ndarray], fps: float, force: bool = False) -> Path:
    """Writes (H, W, 3) uint8 frames as an H.264 mp4 through ffmpeg, into a temporary file of
    the same directory that is then renamed over ``path``.

    Raises:
        EncoderUnavailableError: ffmpeg is missing or fails (its last message is given).
        OutputExistsError: ``path`` exists and ``force`` is False.
        ConfigError: ``path`` is not a regular file (``check_output_file``).
    """
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise EncoderUnavailableError(f"{path}: writing mp4 needs ffmpeg on PATH (none found)")
    path = check_output_file(path, "--out", force)  # os.replace below would replace a FIFO too
    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = frames[0].shape[:2]
    data = b"".join(np.ascontiguousarray(f).tobytes() for f in frames)
    # a short name of its own: the output's name may be as long as the file system allows
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".linkbench-", suffix=".mp4")
    os.close(handle)
    try:
        done = subprocess.run(_ffmpeg_command(ffmpeg, width, height, fps, temporary),
                              input=data, capture_output=True, check=False)
        if done.returncode != 0:
            message = done.stderr.decode(errors="replace").strip().splitlines()
            raise EncoderUnavailableError(f"{path}: ffmpeg failed: {message[-1:] or '?'}")
        os.replace(temporary, path)
    finally:
        Path(temporary).unlink(missing_ok=True)
    return path


def write_movie(path: Path, frames: Sequence[np.ndarray], fps: float, force: bool = False) -> Path:
    """Writes ``frames`` as a GIF or mp4, by the suffix of ``path``.

    Raises:
        EncoderUnavailableError, OutputExistsError: see ``check_encoder``.
        ValueError: no frames.
    """
    if not frames:
        raise ValueError("no frames to write")
    kind = check_encoder(path, force)
    return (write_gif if kind == "gif" else write_mp4)(Path(path), frames, fps, force)
