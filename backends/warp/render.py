"""Rendering on Warp (ALGORITHM.md section 7): one thread per pixel casts its camera ray, finds
the deepest compact patch hit and looks up its exitant light; tone mapping to 8-bit sRGB can run
on the device too (``render_display``)."""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from backends.warp.kernels.render import render_kernel, tone_map_kernel
from backends.warp.light import WarpLight
from backends.warp.scene import WarpScene, WarpTree
from framework.core.image import GAMMA, camera_rays
from framework.core.scene import Camera
from framework.core.stages import RenderOptions


@functools.lru_cache(maxsize=4)
def device_rays(camera: Camera, device: str) -> wp.array:
    """``camera_rays(camera)``'s directions on ``device``, (height * width,) vec3d, uploaded
    once per camera and device (an animation renders every frame from one camera)."""
    _, directions = camera_rays(camera)
    return wp.array(directions.reshape(-1, 3), dtype=wp.vec3d, device=device)


def _render_image(scene: WarpScene, tree: WarpTree, state: WarpLight, camera: Camera,
                  options: RenderOptions) -> wp.array:
    """Linear RGB radiance per pixel on the device, (height * width,) vec3, row-major."""
    position, _ = camera_rays(camera)
    rays = device_rays(camera, str(scene.device))
    image = wp.empty(rays.shape[0], dtype=wp.vec3, device=scene.device)
    wp.launch(render_kernel, dim=rays.shape[0], device=scene.device,
              inputs=[scene.data, scene.lights, wp.vec3d(*position), rays, tree.compact,
                      tree.first_child, state.exitant, int(options.smooth), image])
    return image


def render(scene: WarpScene, tree: WarpTree, state: WarpLight, camera: Camera,
           options: RenderOptions) -> np.ndarray:
    """Linear RGB radiance per pixel, (height, width, 3) float32 on the host; rays from
    ``framework.core.image.camera_rays``. ``options.outlines`` is drawn by the framework."""
    image = _render_image(scene, tree, state, camera, options)
    return image.numpy().reshape(camera.height, camera.width, 3).astype(np.float32)


def render_display(scene: WarpScene, tree: WarpTree, state: WarpLight, camera: Camera,
                   options: RenderOptions, exposure: float = 1.0) -> np.ndarray:
    """``render`` tone-mapped on the device (``tone_map_kernel``): (height, width, 3) uint8 on
    the host, a quarter of the bytes of the radiance."""
    image = _render_image(scene, tree, state, camera, options)
    pixels = wp.empty(3 * image.shape[0], dtype=wp.uint8, device=scene.device)
    wp.launch(tone_map_kernel, dim=image.shape[0], device=scene.device,
              inputs=[image, float(exposure), 1.0 / GAMMA, pixels])
    return pixels.numpy().reshape(camera.height, camera.width, 3)
