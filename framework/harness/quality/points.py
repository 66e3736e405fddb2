"""Quality beside speed: each configuration rendered, timed and compared with a path tracer.

For every configuration (bins x A_min x method x push-down) and bounce count K,
``evaluate`` creates links and K bounces on one backend (the framework's flow, timed with
the backend's clock after a synchronise: link creation, then direct light, init and the K
bounces; the frame time is their sum), renders the camera's image and compares it with the
path-traced reference of the same scene and camera (``harness.quality.pathtraced``, cached; depth
K + 2 with lights, ``depth_for_bounces``) by ``harness.quality.metrics``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.image import first_hits
from framework.core.scene import Camera, Scene
from framework.core.stages import Backend, RenderOptions
from framework.core.timing import StageTimer
from framework.flow.pipeline import create_links
from framework.flow.transport import transport
from framework.harness.quality.pathtraced import PathTraced, depth_for_bounces, path_traced
from framework.harness.quality.metrics import QualityMetrics, compare_images


@dataclass(frozen=True)
class QualitySettings:
    """How the reference is made and the images compared.

    Attributes:
        samples: path-traced samples per pixel; block: tile side of the metric (pixels);
        smooth: linkbench renders with bilinear smoothing; repeats: timed runs per
        configuration (the fastest is kept); seed: the path tracer's seed.
    """

    samples: int = 512
    block: int = 16
    smooth: bool = True
    repeats: int = 1
    seed: int = 0


@dataclass(frozen=True)
class QualityPoint:
    """One configuration's speed and quality at K bounces.

    Attributes:
        link_ms: link creation (ms, fastest of the repeats); light_ms: direct light, init and
        K bounces (ms); frame_ms: their sum. radiance: (H, W, 3) float32 linkbench's image.
    """

    config: LinkConfig
    bounces: int
    num_patches: int
    num_links: int
    link_ms: float
    light_ms: float
    metrics: QualityMetrics
    radiance: np.ndarray

    @property
    def frame_ms(self) -> float:
        """Link creation plus light transport (ms)."""
        return self.link_ms + self.light_ms


def _timed(backend: Backend, action: Callable[[], object]) -> tuple[object, float]:
    backend.synchronize()
    started = time.perf_counter()
    result = action()
    backend.synchronize()
    return result, (time.perf_counter() - started) * 1e3


def run_configuration(backend: Backend, scene: Scene, camera: Camera, config: LinkConfig,
                      bounces: int, settings: QualitySettings) -> tuple[np.ndarray, float, float,
                                                                        tuple[int, int]]:
    """Link creation, K bounces and the rendered image on ``backend``, timed (the clock is the
    host's after ``synchronize``, so device work is waited for).

    Returns:
        (radiance (H, W, 3) float32 host, link ms, light ms, (NP, NL)); times are the fastest
        of ``settings.repeats`` runs.
    """
    best_links, best_light = np.inf, np.inf
    geometry = SceneGeometry.build(scene, config)
    off = StageTimer(backend.clock(), enabled=False)
    for _ in range(max(1, settings.repeats)):
        creation, link_ms = _timed(backend, lambda: create_links(backend, geometry, off))
        light, light_ms = _timed(backend, functools.partial(
            transport, backend, creation.scene, creation.tree, creation.recoded, bounces, off))
        best_links, best_light = min(best_links, link_ms), min(best_light, light_ms)
    radiance = backend.render(creation.scene, creation.tree, light.light, camera,
                              RenderOptions(smooth=settings.smooth))
    counts = creation.counts
    return (np.asarray(radiance, dtype=np.float32), best_links, best_light,
            (counts.num_patches, counts.num_links))


def compared_pixels(scene: Scene, camera: Camera, reference: PathTraced) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
    """(first-hit face (H, W) int64, valid (H, W) bool): a face is hit, the path tracer sees
    the same first hit, and no light is within one pixel (the reference's pixels are box
    filtered, so a pixel whose centre misses a light may still hold part of its radiance,
    which is about a hundred times a wall's)."""
    hits = first_hits(SceneGeometry.build(scene, LinkConfig(64, 1.0, "ar")), camera)
    light = np.pad(hits.light >= 0, 1)
    near_light = np.zeros(hits.face.shape, dtype=bool)
    for dy in range(3):
        for dx in range(3):
            near_light |= light[dy:dy + hits.face.shape[0], dx:dx + hits.face.shape[1]]
    valid = (hits.face >= 0) & ~near_light & ~reference.occluded
    return hits.face, valid


def evaluate(backend: Backend, scene: Scene, camera: Camera, configs: Iterable[LinkConfig],
             bounces: Iterable[int], settings: QualitySettings,
             progress: Callable[[QualityPoint], None] | None = None) -> list[QualityPoint]:
    """Every configuration at every bounce count, against the path tracer.

    Raises:
        MitsubaMissingError: Mitsuba 3 is not installed (checked before any work).
    """
    names = tuple(face.name for face in scene.faces)
    references = {k: path_traced(scene, camera, settings.samples, depth_for_bounces(scene, k),
                                 settings.seed) for k in bounces}
    points = []
    for k, reference in references.items():
        face, valid = compared_pixels(scene, camera, reference)
        for config in configs:
            radiance, link_ms, light_ms, (patches, links) = run_configuration(
                backend, scene, camera, config, k, settings)
            metrics = compare_images(radiance, reference.radiance, face, valid, names,
                                     settings.block)
            point = QualityPoint(config, k, patches, links, link_ms, light_ms, metrics, radiance)
            points.append(point)
            if progress is not None:
                progress(point)
    return points
