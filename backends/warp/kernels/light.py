"""Light transport kernels (ALGORITHM.md sections 5-6): the area light and its shadow segments,
gather, push and pull. Direct light and the leaves' exitant radiance (init and local), one
block per patch, are in ``per_patch``.

Light state arrays are flat over (patch, front bin): index ``p * n/2 + b``. They have room for
more patches than a tree's NP (a state is reused while the tree's NP varies from frame to
frame), so local, push and pull are launched over that capacity and read NP from the tree's
one-element device count: a captured bounce replays whatever NP the frame has.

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
def push_ar_kernel(level: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32),
                   half: wp.int32, depth: wp.int32, incident: wp.array(dtype=wp.vec3),
                   num_patches: wp.array(dtype=wp.int32)):
    """Per (patch, bin) of level ``depth``: ``Lin[child] += Lin[parent]`` (parents final)."""
    tid = wp.tid()
    p = tid / half
    if p >= num_patches[0] or level[p] != depth:
        return
    incident[tid] = incident[tid] + incident[parent[p] * half + tid % half]


@wp.kernel
def push_iv_kernel(level: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32),
                   half: wp.int32, depth: wp.int32, incident: wp.array(dtype=wp.vec3),
                   dmin: wp.array(dtype=wp.float32),
                   num_patches: wp.array(dtype=wp.int32)):
    """Per (patch, bin) of level ``depth``: takes the parent's Lin and dmin where the parent's
    link is strictly shorter."""
    tid = wp.tid()
    p = tid / half
    if p >= num_patches[0] or level[p] != depth:
        return
    up = parent[p] * half + tid % half
    if dmin[up] < dmin[tid]:
        incident[tid] = incident[up]
        dmin[tid] = dmin[up]


@wp.func
def children_mean(values: wp.array(dtype=wp.vec3), child: wp.int32, half: wp.int32,
                  b: wp.int32) -> wp.vec3:
    """The mean of bin b over the 4 children starting at compact index ``child``."""
    total = (values[child * half + b] + values[(child + 1) * half + b]
             + values[(child + 2) * half + b] + values[(child + 3) * half + b])
    return total * 0.25


@wp.kernel
def pull_kernel(level: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                half: wp.int32, depth: wp.int32, values: wp.array(dtype=wp.vec3),
                num_patches: wp.array(dtype=wp.int32)):
    """Per (patch, bin) of an inner patch of level ``depth``: the mean of its 4 children."""
    tid = wp.tid()
    p = tid / half
    if p >= num_patches[0]:
        return
    child = first_child[p]
    if level[p] != depth or child < 0:
        return
    values[tid] = children_mean(values, child, half, tid % half)


@wp.kernel
def pull_ar_kernel(level: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                   half: wp.int32, depth: wp.int32, exitant: wp.array(dtype=wp.vec3),
                   incident: wp.array(dtype=wp.vec3), previous: wp.array(dtype=wp.vec3),
                   num_patches: wp.array(dtype=wp.int32)):
    """AR, per (patch, bin) of an inner patch of level ``depth``: Lout and Lin the means of
    its 4 children's, and Lin_prev = Lin (the inner patches' share of the copy after pull)."""
    tid = wp.tid()
    p = tid / half
    if p >= num_patches[0]:
        return
    child = first_child[p]
    if level[p] != depth or child < 0:
        return
    b = tid % half
    exitant[tid] = children_mean(exitant, child, half, b)
    mean = children_mean(incident, child, half, b)
    incident[tid] = mean
    previous[tid] = mean
