"""Image quality against a reference image: luminance error over block means, bias, per face.

The metric of ``linkbench quality``: luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` (linear
Rec. 709), averaged over the valid pixels of each ``block x block`` tile (the light, pixels
that hit no face, and pixels the reference cannot see as linkbench does are masked), then

    error = sum_t n_t |Y_t - Y*_t| / sum_t n_t Y*_t,   bias = sum_t n_t (Y_t - Y*_t) / sum_t n_t Y*_t

over tiles t with n_t valid pixels (Y* the reference). Block means keep the path tracer's
noise out of the error at a modest sample count; the bias is the signed part (positive:
linkbench is brighter). Per face: the signed relative difference of the summed luminance over
the pixels whose first hit is that face (faces the reference shows darker than FACE_FLOOR
times the mean are left out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from framework.core.errors import ConfigError

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
FACE_FLOOR = 0.05  # per-face errors only where a face averages 5 % of the mean luminance


def luminance(radiance: np.ndarray) -> np.ndarray:
    """Luminance of linear RGB: (H, W, 3) any float -> (H, W) float64."""
    return np.asarray(radiance, dtype=np.float64) @ LUMINANCE


@dataclass(frozen=True)
class QualityMetrics:
    """One image's quality against its reference.

    Attributes:
        error: relative mean absolute error of block-mean luminance (0.05 is 5 %).
        bias: relative signed error of block-mean luminance (positive: brighter).
        per_face: face name -> signed relative luminance difference over its pixels.
        error_image: (H, W) float64 signed luminance difference relative to the reference's
            mean luminance, 0 where masked.
        valid: (H, W) bool, the pixels compared.
    """

    error: float
    bias: float
    per_face: dict[str, float]
    error_image: np.ndarray
    valid: np.ndarray


def block_means(values: np.ndarray, valid: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Means of ``values`` over the valid pixels of each ``block x block`` tile.

    Args:
        values: (H, W) float64; valid: (H, W) bool; a partial last tile row/column counts.
    Returns:
        (means, counts): (ceil(H / block), ceil(W / block)) float64 and int64; mean 0 where
        a tile has no valid pixel.
    Raises:
        ConfigError: ``block`` is not a positive integer.
    """
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ConfigError("command line", "--block", block, "a positive integer (pixels)")
    rows = np.arange(values.shape[0]) // block
    cols = np.arange(values.shape[1]) // block
    tiles = (rows[:, None] * (cols[-1] + 1) + cols[None, :]).reshape(-1)
    shape = (rows[-1] + 1, cols[-1] + 1)
    count = np.bincount(tiles, weights=valid.reshape(-1), minlength=shape[0] * shape[1])
    total = np.bincount(tiles, weights=np.where(valid, values, 0.0).reshape(-1),
                        minlength=shape[0] * shape[1])
    means = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    return means.reshape(shape), count.astype(np.int64).reshape(shape)


def compare_images(ours: np.ndarray, reference: np.ndarray, face: np.ndarray, valid: np.ndarray,
                   face_names: tuple[str, ...], block: int = 16) -> QualityMetrics:
    """The metrics of ``ours`` against ``reference`` (module docstring).

    Args:
        ours, reference: (H, W, 3) linear RGB, any float dtype.
        face: (H, W) int64 first-hit face index, -1 for none; valid: (H, W) bool.
        face_names: the scene's face names, by index.
        block: tile side in pixels.
    Returns:
        QualityMetrics; error and bias are NaN when the reference is black everywhere valid.
    Raises:
        ConfigError: a bad ``block``.
    """
    y, y_ref = luminance(ours), luminance(reference)
    means, count = block_means(y, valid, block)
    means_ref, _ = block_means(y_ref, valid, block)
    scale = float(np.sum(count * means_ref))
    with np.errstate(invalid="ignore", divide="ignore"):
        error = float(np.sum(count * np.abs(means - means_ref)) / scale)
        bias = float(np.sum(count * (means - means_ref)) / scale)
    mean_ref = scale / max(int(count.sum()), 1)
    per_face = {}
    for index, name in enumerate(face_names):
        pixels = valid & (face == index)
        total_ref = float(y_ref[pixels].sum())
        # A face the reference shows nearly black (the ceiling in direct light: only its
        # edge pixels, box filtered, hold light) has no meaningful relative error.
        if pixels.any() and total_ref > FACE_FLOOR * mean_ref * pixels.sum():
            per_face[name] = float(y[pixels].sum()) / total_ref - 1.0
    image = np.where(valid, (y - y_ref) / mean_ref if mean_ref > 0 else 0.0, 0.0)
    return QualityMetrics(error=error, bias=bias, per_face=per_face, error_image=image,
                          valid=valid)


def error_pixels(error_image: np.ndarray, valid: np.ndarray, limit: float = 0.5) -> np.ndarray:
    """A signed error image as sRGB pixels: red where brighter, blue where darker, saturating at
    ``limit`` (relative to the reference's mean luminance); masked pixels are mid grey.

    Returns:
        (H, W, 3) uint8.
    """
    level = np.clip(error_image / limit, -1.0, 1.0)
    pixels = np.empty(error_image.shape + (3,), dtype=np.float64)
    pixels[..., 0] = 1.0 - np.maximum(-level, 0.0)
    pixels[..., 2] = 1.0 - np.maximum(level, 0.0)
    pixels[..., 1] = 1.0 - np.abs(level)
    pixels[~valid] = 0.5
    return np.round(pixels * 255.0).astype(np.uint8)
