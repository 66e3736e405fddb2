"""Light transport kernels (ALGORITHM.md sections 5-6): the area light and its shadow segments,
and gather. Direct light and the leaves' exitant radiance (init and local), one block per
patch, are in ``per_patch``; push and pull, over lists of the inner patches of each level, in
``levels``.

Light state arrays are flat over (patch, front bin): index ``p * n/2 + b``. They have room for
more patches than a tree's NP (a state is reused while the tree's NP varies from frame to
frame), so the kernels are launched over that capacity and read NP (or a level's count) on the
device: a captured bounce replays whatever NP the frame has.

Transport computes in float32. Direct light evaluates its geometry (solid angles and the
segment-face visibility test) in float64 from the faces' float64 data: a shadow segment that
grazes a face edge must be decided as in the reference, or a whole light sample flips.
"""

from __future__ import annotations

import warp as wp

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.patch import RADIANCE, Face

SAMPLES_PER_SIDE = wp.constant(4)
SAMPLES_PER_LIGHT = wp.constant(16)
SHADOW_OFFSET = wp.constant(wp.float64(1e-5))


@wp.struct
class AreaLight:
    """One area light: parallelogram ``origin + a u + b v`` (float64), normal of u x v, area,
    RGB radiance."""

    origin: wp.vec3d
    u: wp.vec3d
    v: wp.vec3d
    normal: wp.vec3d
    area: wp.float64
    radiance: wp.vec3


@wp.func
def segment_blocked(faces: wp.array(dtype=Face), start: wp.vec3d, end: wp.vec3d) -> wp.bool:
    """Whether the open segment start -> end crosses any face (closed parallelogram), from
    either side; the parametrisation of ``framework.core.image.ray_parallelogram``."""
    direction = end - start
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    for f in range(faces.shape[0]):
        face = faces[f]
        normal = wp.cross(face.u64, face.v64)
        denom = wp.dot(direction, normal)
        if denom != zero:
            t = wp.dot(face.origin64 - start, normal) / denom
            if t > zero and t < one:
                rel = start + t * direction - face.origin64
                norm2 = wp.dot(normal, normal)
                a = wp.dot(wp.cross(rel, face.v64), normal) / norm2
                b = wp.dot(wp.cross(face.u64, rel), normal) / norm2
                if a >= zero and a <= one and b >= zero and b <= one:
                    return True
    return False


@wp.kernel
def gather_ar_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                     kind: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                     count: wp.array(dtype=wp.int32), exitant: wp.array(dtype=wp.vec3),
                     previous: wp.array(dtype=wp.vec3), incident: wp.array(dtype=wp.vec3)):
    """Per link: ``Lin[dst] += w Lout[src]`` (RADIANCE) or ``-= w Lin_prev[src]``, atomically."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    value = -previous[src[tid]]
    if kind[tid] == RADIANCE:
        value = exitant[src[tid]]
    wp.atomic_add(incident, dst[tid], weight[tid] * value)


@wp.kernel
def gather_iv_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                     weight: wp.array(dtype=wp.float32), dist: wp.array(dtype=wp.float32),
                     count: wp.array(dtype=wp.int32), exitant: wp.array(dtype=wp.vec3),
                     incident: wp.array(dtype=wp.vec3), dmin: wp.array(dtype=wp.float32)):
    """Per link (one per receiver bin): ``Lin[dst] = w Lout[src]``, ``dmin[dst] = dist``."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    incident[dst[tid]] = weight[tid] * exitant[src[tid]]
    dmin[dst[tid]] = dist[tid]


@wp.kernel
def gather_ar_segments_kernel(src: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                              weight: wp.array(dtype=wp.float32),
                              ends: wp.array(dtype=wp.int32),
                              num_patches: wp.array(dtype=wp.int32), half: wp.int32,
                              exitant: wp.array(dtype=wp.vec3), previous: wp.array(dtype=wp.vec3),
                              incident: wp.array(dtype=wp.vec3)):
    """Per receiver bin i below NP n/2, links sorted by receiver bin (``ends[i]``: where bin
    i's links end, and bin i + 1's begin): ``Lin[i] = sum w Lout[src]`` over its RADIANCE
    links ``- sum w Lin_prev[src]`` over its ANTIRADIANCE ones, summed by one thread and
    written once (no atomics, and no zeroing before)."""
    i = wp.tid()
    if i >= num_patches[0] * half:
        return
    begin = int(0)
    if i > 0:
        begin = ends[i - 1]
    total = wp.vec3()
    for k in range(begin, ends[i]):
        value = -previous[src[k]]
        if kind[k] == RADIANCE:
            value = exitant[src[k]]
        total += weight[k] * value
    incident[i] = total
