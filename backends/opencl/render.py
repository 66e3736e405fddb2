"""Rendering on OpenCL (ALGORITHM.md section 7): host side of ``kernels/render.cl``. The
framework's camera rays are cast on the device; ``render_display`` also tone-maps there."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from backends.opencl.device_runtime import DeviceArray, Runtime
from backends.opencl.light import VEC4, LightState
from backends.opencl.patch import vec4
from backends.opencl.scene import DeviceScene, Tree
from framework.toolkit import GAMMA, Camera, RenderOptions, camera_rays


@functools.lru_cache(maxsize=4)
def device_rays(runtime: Runtime, camera: Camera) -> DeviceArray:
    """``camera_rays(camera)``'s directions as float4 on the runtime's device, uploaded once per
    runtime and camera (an animation renders every frame from one camera)."""
    _, directions = camera_rays(camera)
    return runtime.upload(vec4(directions.reshape(-1, 3)))


def _render_image(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
                  camera: Camera, options: RenderOptions, bins: int | None) -> DeviceArray:
    """Linear RGB radiance per pixel on the device, (height * width,) float4, row-major; Lout
    read with ``bins`` stored bins a patch (None: n/2, the dense storage's)."""
    position, _ = camera_rays(camera)
    rays = device_rays(runtime, camera)
    pixels = camera.width * camera.height
    image = runtime.empty(pixels, VEC4)
    runtime.launch("light", "render", pixels, rays, pixels, *(float(x) for x in position),
                   *scene.args, tree.compact, tree.first_child, state.exitant,
                   bins or scene.geometry.config.front_bins, scene.geometry.bins.k, scene.lights,
                   scene.geometry.lights.count, bool(options.smooth), image)
    return image


def render(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState, camera: Camera,
           options: RenderOptions, bins: int | None = None) -> np.ndarray:
    """Linear RGB radiance per pixel (section 7), (height, width, 3) float32 on the host;
    ``bins`` as ``_render_image``'s. Outlines are drawn by the framework."""
    image = _render_image(runtime, scene, tree, state, camera, options, bins)
    return runtime.to_host(image)[:, :3].reshape(camera.height, camera.width, 3).copy()


def render_display(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
                   camera: Camera, options: RenderOptions, exposure: float = 1.0,
                   bins: int | None = None) -> np.ndarray:
    """``render`` tone-mapped on the device (kernel ``tone_map``): (height, width, 3) uint8 on
    the host, a sixteenth of the bytes of the float4 radiance."""
    return issue_display(runtime, scene, tree, state, camera, options, exposure, bins)()


def issue_display(runtime: Runtime, scene: DeviceScene, tree: Tree, state: LightState,
                  camera: Camera, options: RenderOptions, exposure: float = 1.0,
                  bins: int | None = None) -> Callable[..., np.ndarray]:
    """``render_display`` enqueued (``Backend.issue_display``): ``read(out=None)`` reads the
    pixels (blocking) into ``out`` (C-contiguous (height, width, 3) uint8) or a new array."""
    image = _render_image(runtime, scene, tree, state, camera, options, bins)
    count = camera.width * camera.height
    pixels = runtime.empty(3 * count, np.uint8)
    runtime.launch("light", "tone_map", count, image, count, float(exposure), 1.0 / GAMMA,
                   pixels)
    shape = (camera.height, camera.width, 3)

    def read(out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            return runtime.to_host(pixels).reshape(shape)
        runtime.to_host_into(pixels, out.reshape(-1))
        return out
    return read
