"""Rendering on Warp (ALGORITHM.md section 7): one thread per pixel casts its camera ray, finds
the deepest compact patch hit and looks up its exitant light; tone mapping to 8-bit sRGB can run
on the device too (``render_display``).

The image buffers are kept per device and image size (``Canvases``, the backend's, the leading
argument of both stages), and on CUDA the render (and tone map) is replayed from a graph
captured on them, so a frame allocates nothing and reads only its pixels to the host.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import warp as wp

from backends.warp.device_graphs import Graphs, arrays_key
from backends.warp.kernels.render import render_kernel, tone_map_kernel
from backends.warp.light import WarpLight
from backends.warp.light_sparse import WarpSparseLight
from backends.warp.scene import WarpScene, WarpTree
from framework.toolkit import (GAMMA, Camera, Recent, RenderOptions, camera_rays, frame_graph,
                               pixels_into)


@functools.lru_cache(maxsize=4)
def device_rays(camera: Camera, device: str) -> wp.array:
    """``camera_rays(camera)``'s directions on ``device``, (height * width,) vec3d, uploaded
    once per camera and device (an animation renders every frame from one camera)."""
    frame_graph.creating("the rays of a new camera")  # a cache miss: the upload would be captured
    _, directions = camera_rays(camera)
    return wp.array(directions.reshape(-1, 3), dtype=wp.vec3d, device=device)


@dataclass
class Canvas:
    """The buffers of one image size: ``image`` (height * width,) vec3 linear RGB and
    ``pixels`` (3 * height * width,) uint8 sRGB, row-major, on the device; ``host`` the pixels'
    pinned host copy on CUDA (None on the CPU), which a read goes through: a copy from pinned
    memory runs at the link's bandwidth, one into pageable memory is staged by the driver."""

    image: wp.array
    pixels: wp.array
    host: wp.array | None


class Canvases:
    """Canvases by (device, width, height), and the graphs of the renders on them; the most
    recent MAX_SIZES sizes kept. A canvas is overwritten by the next render of its size, so
    each stage returns pixels the canvas does not hold: a host copy from a GPU."""

    MAX_SIZES = 4

    def __init__(self):
        self.canvases: Recent[Canvas] = Recent(self.MAX_SIZES)
        self.graphs = Graphs(2 * self.MAX_SIZES)

    def canvas(self, camera: Camera, device: str) -> Canvas:
        """The buffers for ``camera``'s image size on ``device``."""
        pixels = camera.width * camera.height

        def new() -> Canvas:
            host = (wp.empty(3 * pixels, dtype=wp.uint8, device="cpu", pinned=True)
                    if wp.get_device(device).is_cuda else None)
            return Canvas(wp.empty(pixels, dtype=wp.vec3, device=device),
                          wp.empty(3 * pixels, dtype=wp.uint8, device=device), host)

        return self.canvases.take((str(device), camera.width, camera.height), new)


def _render_image(canvases: Canvases, scene: WarpScene, tree: WarpTree, state: WarpLight,
                  camera: Camera, options: RenderOptions, exposure: float | None) -> Canvas:
    """Linear RGB radiance per pixel into the canvas's ``image`` and, where ``exposure`` is
    given, its tone-mapped ``pixels``; on CUDA from a graph."""
    position, _ = camera_rays(camera)
    rays = device_rays(camera, str(scene.device))
    canvas = canvases.canvas(camera, scene.device)
    image, device = canvas.image, scene.device

    # Lout's bins a patch: the dense storage's n/2, the sparse storage's one value a patch
    bins = 1 if isinstance(state, WarpSparseLight) else scene.geometry.config.front_bins

    def issue() -> None:
        wp.launch(render_kernel, dim=rays.shape[0], device=device,
                  inputs=[scene.data, scene.lights, wp.vec3d(*position), rays, tree.compact,
                          tree.first_child, state.exitant, bins, int(options.smooth), image])
        if exposure is not None:
            wp.launch(tone_map_kernel, dim=image.shape[0], device=device,
                      inputs=[image, float(exposure), 1.0 / GAMMA, canvas.pixels])

    arrays = arrays_key(rays, tree.compact, tree.first_child, state.exitant, image, canvas.pixels)
    key = ("render", scene.graph_key(), *arrays, tuple(position), bins, bool(options.smooth),
           exposure)
    canvases.graphs.run(device, key, issue)
    return canvas


def render(canvases: Canvases, scene: WarpScene, tree: WarpTree, state: WarpLight,
           camera: Camera, options: RenderOptions) -> np.ndarray:
    """Linear RGB radiance per pixel, (height, width, 3) float32 on the host; rays from
    ``framework.core.image.camera_rays``. ``options.outlines`` is drawn by the framework."""
    canvas = _render_image(canvases, scene, tree, state, camera, options, None)
    return canvas.image.numpy().reshape(camera.height, camera.width, 3).astype(np.float32)


def render_display(canvases: Canvases, scene: WarpScene, tree: WarpTree, state: WarpLight,
                   camera: Camera, options: RenderOptions, exposure: float = 1.0) -> np.ndarray:
    """``render`` tone-mapped on the device (``tone_map_kernel``): (height, width, 3) uint8 on
    the host, a quarter of the bytes of the radiance."""
    return issue_display(canvases, scene, tree, state, camera, options, exposure)()


def issue_display(canvases: Canvases, scene: WarpScene, tree: WarpTree, state: WarpLight,
                  camera: Camera, options: RenderOptions,
                  exposure: float = 1.0) -> Callable[..., np.ndarray]:
    """``render_display`` enqueued, the copy of its pixels to the canvas's pinned host memory
    included (on CUDA; nothing waits): returns ``read(out=None)``, which waits for the pixels
    and returns a (height, width, 3) uint8 host copy of them, in ``out`` where given
    (``Backend.issue_display``)."""
    canvas = _render_image(canvases, scene, tree, state, camera, options, float(exposure))
    if canvas.host is not None:
        wp.copy(canvas.host, canvas.pixels)
    frame_graph.note(("pixels", *arrays_key(canvas.pixels, canvas.host)), canvas)

    def read(out: np.ndarray | None = None) -> np.ndarray:
        if canvas.host is not None:
            wp.synchronize_stream(canvas.pixels.device.stream)
        # a copy the canvas does not hold: the next render of this size overwrites the canvas
        pixels = (canvas.host if canvas.host is not None else canvas.pixels).numpy()
        pixels = pixels.reshape(camera.height, camera.width, 3)
        return pixels.copy() if out is None else pixels_into(out, pixels)

    return read
