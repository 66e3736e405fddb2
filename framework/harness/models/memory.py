"""A memory estimate for one configuration, checked before anything is allocated.

The estimate adds up every allocation that grows with the input, in exact Python integers (a
tiny A_min gives a perfect tree of 4^500 nodes: the estimate must refuse it, not overflow):

    bytes = T n 16 + T (n / 2) 32          the bins and the links of the tree
          + min(F (F - 1), C) 1024         one chunk of the root round (C pairs a chunk)
          + F (F - 1) 256                  what else grows with the face pairs
          + W H 1024                       rendering an image (when one is rendered)
          + frames W H 8                   the frames an animation keeps for its movie

- T, the perfect tree's node count (every node used), bounds the bins: n float4 bins of 16 B
  per node, incident and exitant, as the paper counts.
- Links: one per front bin of every node (exact for IV after reduction, generous for AR on the
  scenes we know), 32 B each (final link, recoded link and queue share).
- The root round streams the F (F - 1) ordered pairs of root patches in chunks of C pairs
  (``framework.flow.roots.ROOT_CHUNK``, 2^20 by default): only one chunk is queued at a time,
  and its FINAL links join the final links counted above. A chunk's pairs, the queue and the
  oracle's working set on it (patch corners, centres, normals of both ends) take about 930 B a
  link on the reference backend, the hungriest (torch about 200, OpenCL 80, Warp 40, on the
  CPU): at most about 1 GiB, whatever F. Only the pairs the root oracle does not cull are
  queued (the face-level cull of ``framework.flow.roots``: 24 to 49 % of the pairs on the
  shipped scenes), beside the cull's pass over every pair (a flag and a scan slot, 5 to 8 B, on
  OpenCL and Warp; the reference's and torch's transient gathers); the term still counts
  every pair of the chunk as a queued link, an upper bound, since the survivors are not known
  before the run.
- One thing grows with the F (F - 1) face pairs after the root round is chunked: a root pair
  that the root oracle neither culls nor splits is a final link of two root patches, which the
  tree term does not count: at most about half the pairs (a pair and its reverse both end final
  only where the faces face each other; 44 % of them on 3,000 random quads), about 100 B each
  on the reference (its pair, bins, recoded link and IV reduction). No backend keeps anything
  per face pair (Torch kept 32 B a pair until 2026-12-25: 3.2 GB at 10,000 faces).
  256 B a pair covers it with room: 3,000 faces 2.1 GiB; 5,000: 6 GiB; 10,000: 24 GiB
  (refused at the default 8 GiB).
- Rendering holds the rays, the hits and the radiance of every pixel: about 320 B a pixel on
  the reference backend and 800 on torch, whose ray casting is not chunked.
- An animation keeps every frame's uint8 sRGB pixels and the movie writer a palette image of
  each: 8 B a pixel a frame with room to spare.
"""

from __future__ import annotations

from decimal import Decimal

import numpy as np

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import face_arrays, max_levels
from framework.core.scene import Scene
from framework.core.yamlfile import short
from framework.flow.roots import num_root_pairs, root_chunk

BYTES_PER_BIN = 16
BYTES_PER_LINK = 32
BYTES_PER_ROOT_LINK = 1024
BYTES_PER_FACE_PAIR = 256
BYTES_PER_PIXEL = 1024
BYTES_PER_KEPT_PIXEL = 8
MAX_LIMIT_GB = 1e9


def tree_nodes(scene: Scene, a_min: float) -> int:
    """T, the perfect tree's node count, sum over faces of (4^(L_f + 1) - 1) / 3, exactly."""
    levels, counts = np.unique(max_levels(face_arrays(scene).area, a_min), return_counts=True)
    return sum(int(count) * ((4 ** (int(level) + 1) - 1) // 3)
               for level, count in zip(levels, counts))


def estimate_parts(scene: Scene, config: LinkConfig, image: tuple[int, int] | None = None,
                   frames: int = 0) -> dict[str, int]:
    """The estimate of the module docstring, term by term, in bytes (Python ints).

    Args:
        image: (width, height) of a rendered image, or None when nothing is rendered.
        frames: frames kept in memory (an animation's), each of ``image``'s size.
    Returns:
        ``tree`` (bins and links), ``root chunk``, ``face pairs``, ``image`` and ``frames``,
        in bytes.
    """
    nodes = tree_nodes(scene, config.a_min)
    faces = len(scene.faces)
    pixels = 0 if image is None else int(image[0]) * int(image[1])
    return {"tree": nodes * config.bins * BYTES_PER_BIN
            + nodes * config.front_bins * BYTES_PER_LINK,
            "root chunk": min(num_root_pairs(faces), root_chunk()) * BYTES_PER_ROOT_LINK,
            "face pairs": num_root_pairs(faces) * BYTES_PER_FACE_PAIR,
            "image": pixels * BYTES_PER_PIXEL,
            "frames": int(frames) * pixels * BYTES_PER_KEPT_PIXEL}


def estimate_bytes(scene: Scene, config: LinkConfig, image: tuple[int, int] | None = None,
                   frames: int = 0) -> int:
    """The estimate of the module docstring, in bytes, for ``scene`` under ``config``."""
    return sum(estimate_parts(scene, config, image, frames).values())


def gib(count: int) -> str:
    """``count`` bytes in GiB with two decimals; in scientific notation when a float cannot
    hold it."""
    if count < 2 ** 80:
        return f"{count / 2 ** 30:.2f}"
    return f"{Decimal(count) / Decimal(2 ** 30):.2e}"


def check_limit(limit_gb: object, source: str, key: str = "memory_limit_gb") -> float:
    """Validates a memory limit: a number of GiB in (0, MAX_LIMIT_GB] (NaN would switch the
    guard off).

    Raises:
        ConfigError: naming ``source`` and ``key``.
    """
    ok = isinstance(limit_gb, (int, float)) and not isinstance(limit_gb, bool)
    if not ok or not 0 < limit_gb <= MAX_LIMIT_GB:  # NaN fails the comparison too
        raise ConfigError(source, key, short(limit_gb),
                          f"a positive finite number of GiB, at most {MAX_LIMIT_GB:g}")
    return float(limit_gb)


def check_memory(scene: Scene, config: LinkConfig, limit_gb: float, source: str,
                 key: str = "memory_limit_gb", image: tuple[int, int] | None = None,
                 frames: int = 0) -> int:
    """Returns the estimate, or raises ConfigError when it is above ``limit_gb`` GiB.

    Call it before anything of the configuration is allocated (the root chunks included).

    Args:
        image, frames: see ``estimate_parts``.
    Raises:
        ConfigError: a bad ``limit_gb``, or the estimate over it, naming the configuration, the
            estimate, its largest term and the limit.
    """
    limit = check_limit(limit_gb, source, key)
    parts = estimate_parts(scene, config, image, frames)
    estimate = sum(parts.values())
    if estimate > limit * 2 ** 30:
        largest = max(parts, key=parts.get)
        raise ConfigError(source, key, f"{config.label()} needs an estimated "
                          f"{gib(estimate)} GiB ({largest}: {gib(parts[largest])} GiB)",
                          f"at most {limit:g} GiB (raise {key} or A_min)")
    return estimate
