"""Direct light in torch (ALGORITHM.md section 6): E_direct at the centre of every compact leaf
from each area light, sampled on a 4 x 4 grid of sample centres, with two-sided visibility of
the segment to each sample against all faces. The light's cosines are float32, the shadow
segments float64 (``GEOMETRY``), as the reference's. The samples and the faces' planes are
tables of the uploaded scene (``LightTable``): a frame's direct light reads nothing from the
host.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from backends.torch import device_graphs, kernels
from backends.torch.device_graphs import addresses
from backends.torch.light import StatePool
from backends.torch.patch import dot
from backends.torch.scene import TorchScene, Tree, gather, whole
from framework.toolkit import SceneGeometry

SHADOW_OFFSET = 1e-5       # m, along the receiver normal, so a segment never hits its own face
BLOCK_ELEMENTS = 1 << 22   # leaves x samples x faces per block: bounds the memory of the test
# Faces above which each leaf's segments to a light are tested against the faces whose boxes
# meet the box of the leaf's point and the light's samples only (``culled_blocked``): every
# segment against every face costs leaves x samples x faces (the 975-face room: 13 s a frame
# on the CPU, 19 ms on an H100).
CULLED_FACES = 64
BOX_MARGIN = 1e-5          # of (1 + the largest coordinate), m: float32 boxes stay conservative
PLANE_MARGIN = 1e-3        # of BOX_MARGIN: float64 plane sides far above their rounding


def plane_arrays(geometry: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """What the shadow test needs of the faces, float64 host arrays from the host's faces.

    With n = u x v, A = (v x n) / |n|^2 and B = (n x u) / |n|^2, a point x of a face's plane
    has parameters a = (x - o) . A and b = (x - o) . B (the triple products of
    ``framework.core.image.ray_parallelogram``), so a segment's crossing of every face comes
    from two small matrix products.

    Returns:
        (planes (3F, 3): the rows n, A, B of every face, the columns of the projection; offsets
        (3F,): o . n, o . A, o . B).
    """
    faces = geometry.faces
    normal = np.cross(faces.u, faces.v)
    norm2 = dot(normal, normal)[:, None]
    columns = np.concatenate([normal, np.cross(faces.v, normal) / norm2,
                              np.cross(normal, faces.u) / norm2])
    offsets = dot(np.tile(faces.origin, (3, 1)), columns)
    return columns, offsets


def segments_blocked(planes: tuple[torch.Tensor, torch.Tensor], start: torch.Tensor,
                     end: torch.Tensor) -> torch.Tensor:
    """Whether each segment from ``start[c]`` to ``end[s]`` ((C, 3) and (S, 3) GEOMETRY)
    crosses a face (closed parallelogram, ``plane_arrays``), from either side, within its open
    interior t in (0, 1). Returns (C, S) bool.

    Both ends are projected on the faces' planes once ((C, 3F) and (S, 3F) products); a
    segment's plane distances are their differences."""
    columns, offsets = planes
    faces = offsets.shape[0] // 3

    def projected(points: torch.Tensor) -> torch.Tensor:            # (3, N, F): n, A, B
        return (points @ columns).view(-1, 3, faces).transpose(0, 1)

    from_start = projected(start)
    at_start = (from_start - offsets.view(3, 1, faces)).unsqueeze(2)  # (3, C, 1, F)
    along = projected(end).unsqueeze(1) - from_start.unsqueeze(2)     # (3, C, S, F)
    denom = along[0]
    t = -at_start[0] / denom                                          # (C, S, F)
    a = at_start[1] + t * along[1]
    b = at_start[2] + t * along[2]
    crossing = (denom != 0.0) & (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0)
    return (crossing & (b >= 0.0) & (b <= 1.0)).any(dim=-1)


def culled_blocked(planes: tuple[torch.Tensor, torch.Tensor], start: torch.Tensor,
                   end: torch.Tensor, lights: int,
                   boxes: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """``segments_blocked`` testing each segment only against the faces whose bounding boxes
    (widened by BOX_MARGIN) meet the box of its start and its light's samples: a face outside
    it cannot be crossed. The crossings of the pairs tested are ``segments_blocked``'s
    operations element by element (the same values).

    Args:
        planes: ``plane_arrays`` on the device, (3, 3F) columns and (3F,) offsets, GEOMETRY.
        start: (C, 3) GEOMETRY; end: (S, 3) GEOMETRY light-major samples of ``lights`` lights
            (S / lights each, lights >= 1); boxes: the faces' (F, 3) float32 box_min, box_max.
    Returns:
        (C, S) bool.
    """
    columns, offsets = planes
    faces, count, samples = offsets.shape[0] // 3, start.shape[0], end.shape[0]
    per_light = samples // lights
    low, high = (b.to(start.dtype) for b in boxes)
    margin = BOX_MARGIN * (1.0 + torch.maximum(low.abs().amax(), high.abs().amax()))
    grouped = end.view(lights, per_light, 3)
    seg_low = torch.minimum(start.unsqueeze(1), grouped.amin(dim=1))   # (C, NLt, 3)
    seg_high = torch.maximum(start.unsqueeze(1), grouped.amax(dim=1))
    meets = ((seg_low.unsqueeze(2) <= high + margin) & (seg_high.unsqueeze(2) >= low - margin))
    from_start = (start @ columns).view(count, 3, faces)
    from_end = (end @ columns).view(samples, 3, faces)
    leaf, light, face = torch.nonzero(meets.all(dim=-1) & _straddles(
        from_start, from_end, offsets, lights, margin * PLANE_MARGIN)).unbind(1)  # K candidates
    sample = light.unsqueeze(1) * per_light + torch.arange(per_light, device=start.device)
    rows = from_start.transpose(1, 2).reshape(-1, 3)                   # (C F, 3): n, A, B
    begin = gather(rows, leaf * faces + face).unsqueeze(1)              # (K, 1, 3)
    at_start = begin - gather(offsets.view(3, faces).T.contiguous(), face).unsqueeze(1)
    ends = gather(from_end.transpose(1, 2).reshape(-1, 3), (sample * faces
                                                             + face.unsqueeze(1)).reshape(-1))
    along = ends.view(-1, per_light, 3) - begin                         # (K, per_light, 3)
    denom = along[..., 0]
    t = -at_start[..., 0] / denom
    a = at_start[..., 1] + t * along[..., 1]
    b = at_start[..., 2] + t * along[..., 2]
    crossing = (denom != 0.0) & (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0)
    crossing = crossing & (b >= 0.0) & (b <= 1.0)
    hits = torch.zeros(count * samples, dtype=torch.int32, device=start.device)
    hits.index_add_(0, (leaf.unsqueeze(1) * samples + sample).reshape(-1),
                    crossing.reshape(-1).to(torch.int32))
    return hits.view(count, samples) > 0


def _straddles(from_start: torch.Tensor, from_end: torch.Tensor, offsets: torch.Tensor,
               lights: int, margin: torch.Tensor) -> torch.Tensor:
    """(C, NLt, F) bool: whether a leaf's start and some sample of a light are not both on
    one side of a face's plane by more than ``margin`` (a segment with both ends strictly on
    one side gets ``t`` outside (0, 1) however it rounds). ``from_start`` (C, 3, F) and
    ``from_end`` (S, 3, F) are the ends' projections, ``offsets`` (3F,), GEOMETRY."""
    faces = from_start.shape[2]
    side = from_start[:, 0] - offsets[:faces]                           # (C, F)
    ends = (from_end[:, 0] - offsets[:faces]).view(lights, -1, faces)   # (NLt, S / NLt, F)
    above = (side > margin).unsqueeze(1) & (ends.amin(dim=1) > margin)
    below = (side < -margin).unsqueeze(1) & (ends.amax(dim=1) < -margin)
    return ~(above | below)


def _irradiance(scene: TorchScene, key: torch.Tensor, samples: tuple[torch.Tensor, ...],
                planes: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """E_direct at the centres of C leaves (TREE keys ``key``, (C,) int64) from S samples;
    (C, 3) float32. The light's geometry is float32, the shadow segments GEOMETRY."""
    point, light_normal, radiance, area, point64 = samples
    face = scene.nodes.face[key]
    centre, normal = scene.nodes.centre[key], scene.faces.normal[face]
    offset = point.unsqueeze(0) - centre.unsqueeze(1)                # (C, S, 3)
    dist2 = dot(offset, offset)
    w = offset / dist2.sqrt().unsqueeze(-1)
    cos_r = dot(w, normal.unsqueeze(1)).clamp(min=0.0)
    cos_l = (-dot(w, light_normal.unsqueeze(0))).clamp(min=0.0)
    geometric = cos_r * cos_l / dist2 * area
    start = scene.nodes.centre64[key] + SHADOW_OFFSET * scene.faces.normal64[face]
    if culled(scene):
        blocked = culled_blocked(planes, start, point64, scene.geometry.lights.count,
                                 (scene.faces.box_min, scene.faces.box_max))
    else:
        blocked = segments_blocked(planes, start, point64)
    return (geometric * ~blocked) @ radiance


def culled(scene: TorchScene) -> bool:
    """Whether ``scene``'s shadow test is ``culled_blocked``: more than CULLED_FACES faces, on
    the CPU. On an H100 the culled test took 24.4 ms a frame of the 975-face room against the
    captured test of every segment's 18.8 ms (reports/gpu/h100-2026-12-25-sparse-parity), so a
    card keeps the latter."""
    return scene.num_faces > CULLED_FACES and scene.device.type == "cpu"


def direct_light(pool: StatePool, scene: TorchScene, tree: Tree) -> torch.Tensor:
    """E_direct per compact patch (ALGORITHM.md 6), in blocks of leaves, into ``pool``'s array
    for ``tree``; on CUDA replayed from the pool's graphs where the same tensors come again
    (``direct_key``: the frames of a moving scene in fast mode bring the same ones).

    Returns:
        (C, 3) float32 irradiance per unit radiance, the first NP rows valid (the pool's room
        for the tree); zero at inner patches and when the scene has no lights.
    """
    direct, leaves = pool.direct(scene, tree), pool.walk(scene, tree).leaves
    if not device_graphs.captures_on(scene.device) or culled(scene):
        return _fill(scene, tree.key, leaves, direct)  # culled: sizes follow the candidates
    key = whole(tree.key)  # a planned tree's keys are a cut of one buffer for every frame
    return pool.graphs.run(direct_key(scene, key, leaves, direct), scene.device,
                           functools.partial(_fill, scene, key, leaves, direct))


def direct_key(scene: TorchScene, key: torch.Tensor, leaves: torch.Tensor,
               direct: torch.Tensor) -> tuple:
    """Everything direct light reads and writes: (device, the layout's sizes, the address and
    shape of the posed buffer, the node faces, the compact keys, the leaves and E_direct)."""
    geometry = scene.geometry
    return ("direct", str(scene.device), geometry.faces.count, geometry.lights.count,
            addresses([scene.posed, scene.nodes.face, key, leaves, direct]))


def _fill(scene: TorchScene, key: torch.Tensor, leaves: torch.Tensor,
          direct: torch.Tensor) -> torch.Tensor:
    """``direct`` ((C, 3) float32) zeroed, then E_direct at ``leaves`` ((L,) int64 compact
    indices; ``key`` (C,) int64 their TREE keys by compact index). Returns ``direct``."""
    direct.zero_()
    if scene.geometry.lights.count == 0:
        return direct
    lights = scene.lights
    if kernels.enabled(scene.device) and not culled(scene):
        return direct_by_kernel(scene, key, leaves, direct)
    samples = (lights.sample_point, lights.sample_normal, lights.sample_radiance,
               lights.sample_area, lights.sample_point64)
    planes = (lights.face_planes.T, lights.face_offsets)
    leaf_key = key[leaves]
    across = scene.geometry.lights.count * 3 if culled(scene) else samples[0].shape[0]
    block = max(1, BLOCK_ELEMENTS // (across * scene.num_faces))
    for lo in range(0, int(leaves.shape[0]), block):
        part = slice(lo, lo + block)
        direct[leaves[part]] = _irradiance(scene, leaf_key[part], samples, planes)
    return direct


def direct_by_kernel(scene: TorchScene, key: torch.Tensor, leaves: torch.Tensor,
                     direct: torch.Tensor) -> torch.Tensor:
    """``_fill``'s E_direct at ``leaves`` (every segment against every face) in one launch of
    ``kernels.direct``'s ``direct_kernel`` (compiled on CUDA, interpreted on CPU tensors), into
    ``direct`` ((C, 3) float32, zeroed by the caller). Returns ``direct``."""
    from backends.torch.kernels.direct import direct_kernel

    lights, faces, nodes = scene.lights, scene.faces, scene.nodes
    tables = [t.contiguous() for t in (
        nodes.centre, nodes.centre64, faces.normal, faces.normal64, lights.sample_point,
        lights.sample_normal, lights.sample_radiance, lights.sample_area, lights.sample_point64,
        lights.face_planes, lights.face_offsets)]
    kernels.launch(direct_kernel, int(leaves.shape[0]), leaves, int(leaves.shape[0]), key,
                   nodes.face, *tables[:9], int(tables[4].shape[0]), *tables[9:],
                   scene.num_faces, direct, SHADOW=SHADOW_OFFSET)
    return direct
