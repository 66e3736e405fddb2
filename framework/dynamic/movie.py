"""Writing frames as an animation: GIF through Pillow, mp4 through an ``ffmpeg`` executable.

Both are written atomically (``framework.core.image.atomic_write``) and never overwrite a file unless
asked. An mp4 needs ``ffmpeg`` on PATH (libx264); without it ``check_encoder`` says so before any
frame is computed, and a GIF remains available.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from framework.core.errors import LinkbenchError
from framework.core.image import OutputExistsError, atomic_write

FORMATS = (".gif", ".mp4")


class EncoderUnavailableError(LinkbenchError, RuntimeError):
    """No encoder for the requested animation format is installed."""


def check_encoder(path: Path, force: bool = False) -> str:
    """The format of ``path`` (``gif`` or ``mp4``), checked before any frame is computed.

    Raises:
        EncoderUnavailableError: an unknown suffix, or mp4 without ``ffmpeg`` on PATH.
        OutputExistsError: ``path`` exists and ``force`` is False.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise EncoderUnavailableError(f"{path}: suffix {suffix!r}, expected one of {list(FORMATS)}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise EncoderUnavailableError(f"{path}: writing mp4 needs the ffmpeg executable on PATH "
                                      "(none found); write a .gif instead")
    if Path(path).exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force to overwrite it")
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
    """Writes (H, W, 3) uint8 frames as a looping GIF at ``fps`` frames per second."""
    images = [palette_image(f) for f in frames]
    duration = max(20, round(1000.0 / fps))

    def write(stream) -> None:
        images[0].save(stream, format="GIF", save_all=True, append_images=images[1:],
                       duration=duration, loop=0, optimize=True)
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
    """
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise EncoderUnavailableError(f"{path}: writing mp4 needs ffmpeg on PATH (none found)")
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force to overwrite it")
    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = frames[0].shape[:2]
    data = b"".join(np.ascontiguousarray(f).tobytes() for f in frames)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".mp4")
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
