"""Rendering in torch, float32 (ALGORITHM.md section 7): nearest hit, tree descent, bin lookup
towards the camera and optional bilinear smoothing, all on the device; rays from
``framework.core.image.camera_rays``, the faces and lights from the uploaded scene's tables (a
frame's render reads nothing from the host but its image)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import torch

from backends.torch import device_graphs, kernels
from backends.torch.device_graphs import Graphs, addresses
from backends.torch.patch import dot, front_bin
from backends.torch.render_hits import tile_pixels, tiled_nearest_hits
from backends.torch.scene import FLOAT, INDEX, TorchScene, Tree, constant, gather
from framework.toolkit import (GAMMA, RAY_CHUNK, Camera, RenderOptions, SceneGeometry, camera_rays,
                               pixels_into)

CUDA_RAY_ELEMENTS = 1 << 24  # rays x parallelograms of one render chunk on a GPU
# Parallelograms (faces and lights) above which a GPU's rays are tested by screen tiles
# (``render_hits``): every ray against every target costs rays x targets (a 975-face room at
# 512 x 384: 61 s a frame on the CPU, 28 ms on an H100).
TILED_TARGETS = 64


def _nearest_chunk(start: torch.Tensor, direction: torch.Tensor, origin: torch.Tensor,
                   u: torch.Tensor, v: torch.Tensor, normal: torch.Tensor,
                   norm2: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``nearest_hits`` for one chunk of N rays (M >= 1 faces): (N, M, 3) temporaries."""
    # Elementwise, not a matmul: a BLAS product's rounding depends on N, so a chunk's
    # results would depend on its size.
    denom = dot(direction.unsqueeze(1), normal)                       # (N, M)
    t = ((origin - start) * normal).sum(dim=1) / denom
    hit = start + t.unsqueeze(-1) * direction.unsqueeze(1) - origin   # (N, M, 3)
    a = dot(torch.linalg.cross(hit, v.expand_as(hit), dim=-1), normal) / norm2
    b = dot(torch.linalg.cross(u.expand_as(hit), hit, dim=-1), normal) / norm2
    inside = (denom < 0.0) & (t > 0.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
    t = torch.where(inside, t, torch.inf)
    best, index = t.min(dim=1)
    rows = torch.arange(direction.shape[0], device=direction.device)
    return (torch.where(torch.isfinite(best), index, -1), best, a[rows, index], b[rows, index])


def nearest_hits(start: torch.Tensor, direction: torch.Tensor, origin: torch.Tensor,
                 u: torch.Tensor, v: torch.Tensor,
                 chunk: int = RAY_CHUNK) -> tuple[torch.Tensor, ...]:
    """Nearest hit of N rays among M parallelograms whose front (u x v side) faces the ray,
    ``chunk`` rays at a time (as ``framework.core.image.first_hits``), so the (rays, M, 3)
    temporaries grow with the faces, not with the pixels; each ray's result is its own, so
    the chunk changes nothing but the memory.

    Args:
        start: (3,) float32; direction: (N, 3) float32; origin, u, v: (M, 3) float32.
    Returns:
        (index (N,) int64, -1 for none; t, a, b (N,) float32, t = +inf for none).
    """
    count = direction.shape[0]
    if origin.shape[0] == 0:
        none = torch.full((count,), -1, dtype=INDEX, device=direction.device)
        inf = torch.full((count,), torch.inf, dtype=FLOAT, device=direction.device)
        return none, inf, torch.zeros_like(inf), torch.zeros_like(inf)
    normal = torch.linalg.cross(u, v, dim=-1)
    norm2 = dot(normal, normal)
    parts = [_nearest_chunk(start, direction[lo:lo + chunk], origin, u, v, normal, norm2)
             for lo in range(0, count, chunk)]
    if len(parts) == 1:
        return parts[0]
    return tuple(torch.cat(column) for column in zip(*parts))


def _cell_bits(a: torch.Tensor, depth: int) -> torch.Tensor:
    """(depth, N) int64: row l is the bit that picks the child along this axis at level l + 1,
    ``min(floor(a 2^(l+1)), 2^(l+1) - 1) & 1`` for a (N,) float32 in [0, 1]. Scaling by a power
    of two is exact, so the bits of the deepest cell index give every level's (one floor)."""
    cells = float(2 ** depth)
    index = torch.clamp(torch.floor(a * cells), max=cells - 1.0).to(INDEX)
    shifts = torch.arange(depth - 1, -1, -1, dtype=INDEX, device=a.device).unsqueeze(1)
    return (index.unsqueeze(0) >> shifts) & 1


def deepest_patches(scene: TorchScene, tree: Tree, face: torch.Tensor, a: torch.Tensor,
                    b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Descends the compact tree from each face's root to the deepest patch containing (a, b),
    one step per level of the deepest face (no host reads, four small kernels a level).

    The descent walks TREE indices and reads the T-long ``tree.compact`` and node table, never
    the compact arrays of NP rows, so its shapes do not change with NP (a captured render
    replays from frame to frame, ``RenderGraphs``). A patch's children are in the compact
    tree together, as consecutive compact indices, so this is the compact tree's own descent.

    Args:
        face: (N,) int64, -1 for none; a, b: (N,) float32 in [0, 1].
    Returns:
        (patch (N,) int64 compact index, -1 where there is none; level (N,) int64).
    """
    depth, child0 = scene.geometry.tree.depth, scene.nodes.child0
    in_tree = functools.partial(_in_tree, tree)
    roots = scene.tree_offset[face.clamp(min=0)]
    # Nodes are counted from 1 in the descent, 0 for none, and ``below[t]`` is the child 0 of
    # node t - 1 counted the same way where its children are in the compact tree (else 0), so
    # a step is one gather and one select without clamping.
    node = torch.where((face >= 0) & in_tree(roots), roots + 1, 0)
    below = torch.cat([torch.zeros(1, dtype=INDEX, device=scene.device),
                       torch.where((child0 >= 0) & in_tree(child0), child0 + 1, 0)])
    if depth:
        quadrant = _cell_bits(a, depth) + 2 * _cell_bits(b, depth)
        for step in range(depth):
            child = below[node]
            node = torch.where(child > 0, child + quadrant[step], node)
    node = node - 1
    found = node >= 0
    return (torch.where(found, gather(tree.compact, node.clamp(min=0)), -1),
            torch.where(found, gather(scene.nodes.level, node.clamp(min=0)), 0))


def _in_tree(tree: Tree, node: torch.Tensor) -> torch.Tensor:
    """Whether the TREE nodes ``node`` ((N,) int64, >= 0 where it matters) are compact patches."""
    return gather(tree.compact, node.clamp(min=0)) >= 0


def _lookup(exitant: torch.Tensor, patch: torch.Tensor, front: torch.Tensor) -> torch.Tensor:
    """Lout[patch, front] ((N, 3) float32), zero where patch is -1 (everywhere in a scene
    without links, whose compact tree, and so ``exitant``, is empty)."""
    if exitant.shape[0] == 0:
        return torch.zeros((patch.shape[0], 3), dtype=FLOAT, device=patch.device)
    value = exitant[patch.clamp(min=0), front]
    return torch.where((patch >= 0).unsqueeze(1), value, 0.0)


def _smoothed(scene: TorchScene, tree: Tree, exitant: torch.Tensor, face: torch.Tensor,
              a: torch.Tensor, b: torch.Tensor, level: torch.Tensor,
              front: torch.Tensor) -> torch.Tensor:
    """Bilinear interpolation in face parameter space between the values at the centres of the
    4 nearest cells of the hit leaf's own level (clamped to the face); each cell centre takes
    the deepest patch containing it (one descent of the 4 N centres). Shapes as
    ``deepest_patches``; returns (N, 3) float32."""
    cells = torch.pow(2.0, level.to(FLOAT))
    ca, cb = a * cells - 0.5, b * cells - 0.5
    ia, ib = torch.floor(ca), torch.floor(cb)
    fa, fb = ca - ia, cb - ib
    # Corners in the order (0, 0), (0, 1), (1, 0), (1, 1) of (da, db), as (4, N).
    da = constant((0.0, 0.0, 1.0, 1.0), FLOAT, scene.device).unsqueeze(1)
    db = constant((0.0, 1.0, 0.0, 1.0), FLOAT, scene.device).unsqueeze(1)
    sa = (torch.minimum((ia + da).clamp(min=0), cells - 1) + 0.5) / cells
    sb = (torch.minimum((ib + db).clamp(min=0), cells - 1) + 0.5) / cells
    weight = torch.where(da > 0, fa, 1.0 - fa) * torch.where(db > 0, fb, 1.0 - fb)
    count = face.shape[0]
    patch, _ = deepest_patches(scene, tree, face.repeat(4), sa.reshape(-1), sb.reshape(-1))
    value = _lookup(exitant, patch, front.repeat(4)).view(4, count, 3)
    total = weight[0].unsqueeze(1) * value[0]
    for corner in range(1, 4):   # summed in the corner order, as one running total
        total = total + weight[corner].unsqueeze(1) * value[corner]
    return total


@functools.lru_cache(maxsize=4)
def device_rays(camera: Camera, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """``camera_rays(camera)`` on ``device`` as float32: origin (3,) and directions (N, 3),
    uploaded once per camera and device (an animation renders every frame from one camera)."""
    position, directions = camera_rays(camera)
    return (torch.tensor(position, dtype=FLOAT, device=device),
            torch.tensor(directions.reshape(-1, 3), dtype=FLOAT, device=device))


def render(graphs: Graphs, scene: TorchScene, tree: Tree, state, camera: Camera,
           options: RenderOptions) -> np.ndarray:
    """Linear RGB radiance seen through every pixel centre.

    Faces show Lout of the deepest patch containing the hit, in the front bin towards the
    camera (bilinearly smoothed if ``options.smooth``); lights show their radiance; misses are
    black. Outlines are the framework's. On CUDA the device's work replays from ``graphs``
    where the same tensors come again (``_on_device``).

    Returns:
        (height, width, 3) float32 NumPy array on the host.
    """
    image = _on_device(graphs, scene, tree, state, camera, options, None)
    return image.view(camera.height, camera.width, 3).cpu().numpy().astype(np.float32)


def render_display(graphs: Graphs, scene: TorchScene, tree: Tree, state, camera: Camera,
                   options: RenderOptions, exposure: float = 1.0) -> np.ndarray:
    """``render`` tone-mapped on the device as ``framework.core.image.tone_map`` does (float32):
    (height, width, 3) uint8 on the host, a quarter of the bytes of the radiance."""
    return issue_display(graphs, scene, tree, state, camera, options, exposure)()


def issue_display(graphs: Graphs, scene: TorchScene, tree: Tree, state, camera: Camera,
                  options: RenderOptions, exposure: float = 1.0) -> Callable[..., np.ndarray]:
    """``render_display`` issued (``Backend.issue_display``): on CUDA the render and the copy
    of its pixels into pinned host memory are enqueued, and ``read(out=None)`` waits for them
    and copies the pixels into ``out`` ((height, width, 3) uint8, made before the frames) or a
    new array."""
    display = _on_device(graphs, scene, tree, state, camera, options, float(exposure))
    shape = (camera.height, camera.width, 3)
    if display.device.type != "cuda":
        pixels = display.view(shape).numpy()  # a new tensor of this render
        return lambda out=None: pixels_into(out, pixels)
    host = _pinned(tuple(display.shape), display.dtype)
    host.copy_(display, non_blocking=True)

    def read(out: np.ndarray | None = None) -> np.ndarray:
        torch.cuda.current_stream(display.device).synchronize()
        pinned = host.view(shape).numpy()   # overwritten by the next render of this size
        return pinned.copy() if out is None else pixels_into(out, pinned)
    return read


@functools.lru_cache(maxsize=4)
def _pinned(shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """A pinned host tensor kept per shape and dtype (a copy into pinned memory runs at the
    link's bandwidth; one into pageable memory is staged by the driver)."""
    return torch.empty(shape, dtype=dtype, pin_memory=True)


def _image(scene: TorchScene, tree: Tree, state, camera: Camera, options: RenderOptions,
           exposure: float | None) -> torch.Tensor:
    """(height * width, 3) on the device: float32 radiance (``exposure`` None) or uint8 sRGB
    tone-mapped at ``exposure``."""
    image = _radiance(scene, tree, state, camera, options)
    if exposure is None:
        return image
    display = (image * exposure).clamp(0.0, 1.0).pow(1.0 / GAMMA) * 255.0 + 0.5
    return display.to(torch.uint8)


def _on_device(graphs: Graphs, scene: TorchScene, tree: Tree, state, camera: Camera,
               options: RenderOptions, exposure: float | None) -> torch.Tensor:
    """``_image``: on CUDA through ``graphs`` under ``render_key`` (the frames of a moving scene
    in fast mode bring the same posed buffer, compact indices and light arrays, so one graph
    replays); the result is then the graph's output tensor, overwritten by its next replay."""
    run = functools.partial(_image, scene, tree, state, camera, options, exposure)
    if not device_graphs.captures_on(scene.device) or tiled(scene):
        return run()  # a tiled render's sizes follow the frame's candidates: not capturable
    return graphs.run(render_key(scene, tree, state, camera, options, exposure), scene.device,
                      run)


def render_key(scene: TorchScene, tree: Tree, state, camera: Camera, options: RenderOptions,
               exposure: float | None) -> tuple:
    """Everything a render reads, as (device, camera, options, exposure, the scene's layout
    sizes, and the address and shape of the rays, the posed buffer, the node and offset tables,
    the compact indices and Lout)."""
    geometry = scene.geometry
    tensors = [*device_rays(camera, scene.device), scene.posed, scene.nodes.child0,
               scene.nodes.level, scene.tree_offset, tree.compact, state.exitant]
    return (str(scene.device), camera, options, exposure, geometry.tree.depth,
            geometry.faces.count, geometry.lights.count, geometry.bins.k,
            addresses(tensors))


def target_arrays(geometry: SceneGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, u, v) of the faces followed by the lights, (F + NLt, 3) float64 host arrays
    (``upload`` rounds them into ``LightTable``'s targets): one nearest-hit pass over both (a
    tie goes to the face, the lower index, as a light is drawn only where it is strictly
    nearer)."""
    faces, lights = geometry.faces, geometry.lights
    return tuple(np.concatenate([getattr(faces, name), getattr(lights, name)])
                 for name in ("origin", "u", "v"))


def tiled(scene: TorchScene) -> bool:
    """Whether ``scene``'s render tests its rays by screen tiles: always on the CPU (the box's
    18 targets: 0.7 s a frame tiled, 1.2 s every ray against every target), on a GPU above
    TILED_TARGETS faces and lights (below, one captured graph of dense tests replays)."""
    return scene.device.type == "cpu" or scene.lights.target_origin.shape[0] > TILED_TARGETS


def _ray_chunk(scene: TorchScene, targets: int) -> int:
    """Rays rendered at a time: RAY_CHUNK on the CPU (its temporaries stay in cache); on a GPU
    as many as keep the (rays, targets, 3) temporaries within CUDA_RAY_ELEMENTS, so a frame is
    a few hundred kernels rather than a few hundred per chunk."""
    if scene.device.type == "cpu":
        return RAY_CHUNK
    return max(RAY_CHUNK, CUDA_RAY_ELEMENTS // max(targets, 1))


def _radiance(scene: TorchScene, tree: Tree, state, camera: Camera,
              options: RenderOptions) -> torch.Tensor:
    """(height * width, 3) float32 radiance on the device (see ``render``)."""
    start, direction = device_rays(camera, scene.device)
    lights = scene.lights
    targets = (lights.target_origin, lights.target_u, lights.target_v)
    if tiled(scene) and targets[0].shape[0]:
        hits = tiled_nearest_hits(start, direction, tile_pixels(camera.height, camera.width,
                                                                scene.device), *targets)
        return _radiance_of(scene, tree, state, start, direction, hits, options)
    if kernels.enabled(scene.device):
        return radiance_by_kernel(scene, tree, state, start, direction, options)
    chunk = _ray_chunk(scene, targets[0].shape[0])
    parts = [_radiance_of(scene, tree, state, start, direction[lo:lo + chunk],
                          nearest_hits(start, direction[lo:lo + chunk], *targets,
                                       chunk=chunk), options)
             for lo in range(0, direction.shape[0], chunk)]
    return parts[0] if len(parts) == 1 else torch.cat(parts)


def _radiance_of(scene: TorchScene, tree: Tree, state, start: torch.Tensor,
                 direction: torch.Tensor, hits: tuple[torch.Tensor, ...],
                 options: RenderOptions) -> torch.Tensor:
    """Radiance of N rays ``start + t direction`` ((N, 3) float32) whose ``nearest_hits``
    are ``hits``, (N, 3) float32."""
    faces = scene.faces
    index, _, a, b = hits
    is_light = index >= scene.num_faces
    face = torch.where(is_light, -1, index)
    frame = face.clamp(min=0)
    front = front_bin(-direction, faces.tangent[frame], faces.bitangent[frame],
                      faces.normal[frame], scene.geometry.bins.k)
    patch, level = deepest_patches(scene, tree, face, a, b)
    if options.smooth:
        value = _smoothed(scene, tree, state.exitant, face, a, b, level, front)
        value = torch.where((patch >= 0).unsqueeze(1), value, 0.0)
    else:
        value = _lookup(state.exitant, patch, front)
    count = scene.geometry.lights.count
    if count:
        light = (index - scene.num_faces).clamp(0, count - 1)
        value = torch.where(is_light.unsqueeze(1), scene.lights.light_radiance[light], value)
    return value


def radiance_by_kernel(scene: TorchScene, tree: Tree, state, start: torch.Tensor,
                       direction: torch.Tensor, options: RenderOptions) -> torch.Tensor:
    """``_radiance_of`` of ``nearest_hits`` for the N rays ``start + t direction`` ((N, 3)
    float32), every ray against every target, in one launch of ``kernels.render``'s
    ``radiance_kernel`` (compiled on CUDA, interpreted on CPU tensors): (N, 3) float32."""
    from backends.torch.kernels.render import radiance_kernel

    geometry, lights, faces = scene.geometry, scene.lights, scene.faces
    exitant, count = state.exitant, direction.shape[0]
    out = torch.empty((count, 3), dtype=FLOAT, device=scene.device)
    tables = [t.contiguous() for t in (lights.target_origin, lights.target_u, lights.target_v,
                                       faces.tangent, faces.bitangent, faces.normal)]
    kernels.launch(radiance_kernel, count, start.contiguous(), direction.contiguous(), count,
                   *tables[:3], tables[0].shape[0], scene.num_faces, *tables[3:],
                   geometry.bins.k, scene.tree_offset, scene.nodes.child0, scene.nodes.level,
                   tree.compact, geometry.tree.depth, exitant, *exitant.stride(),
                   lights.light_radiance.contiguous(), geometry.lights.count, out,
                   SMOOTH=bool(options.smooth))
    return out
