"""Light kernels that give each compact patch one block of ``PATCH_LANES`` lanes (ALGORITHM.md
sections 5-6): direct light and the leaves' exitant radiance.

A thread per patch would run a patch's whole loop alone (16 light samples, each testing every
face; or the n/2 bins of its Lin) and touch its n/2 bins with a stride of n/2 between the
threads of a warp. Here the lanes of a block share one patch: they split its loop, sum their
parts with one ``wp.tile_sum`` and then write its bins side by side, so a warp's stores are
contiguous. Launched over ``patches * lanes`` threads, ``lanes = patch_lanes(device)``; a
whole block returns or none of it (every test that ends a thread is on its patch).

On the CPU a block is one lane unless ``wp.config.enable_cpu_blocks`` is set (Warp's CPU tile
semantics); the kernels read the lanes from ``wp.block_dim()``, so they compute the same there.
"""

from __future__ import annotations

import warp as wp

from backends.warp.kernels.light import (SAMPLES_PER_LIGHT, SAMPLES_PER_SIDE, SHADOW_OFFSET,
                                         AreaLight, segment_blocked)
from backends.warp.patch import Face, SceneData, centre64, decode

#: Lanes per patch: one warp.
PATCH_LANES = 32

wp.set_module_options({"enable_backward": False, "block_dim": PATCH_LANES})


def patch_lanes(device: wp.Device) -> int:
    """The lanes a block of these kernels has on ``device``: PATCH_LANES on CUDA (and on the
    CPU with ``wp.config.enable_cpu_blocks``), else 1."""
    return PATCH_LANES if device.is_cuda or wp.config.enable_cpu_blocks else 1


@wp.func
def sample_irradiance(light: AreaLight, sample: wp.int32, faces: wp.array(dtype=Face),
                      x: wp.vec3d, n: wp.vec3d, start: wp.vec3d) -> wp.vec3d:
    """E from one of a light's 4 x 4 sample centres at x (normal n), with visibility from
    ``start`` (x lifted off its face)."""
    zero = wp.float64(0.0)
    per_side = wp.float64(4.0)
    a = (wp.float64(sample / SAMPLES_PER_SIDE) + wp.float64(0.5)) / per_side
    b = (wp.float64(sample % SAMPLES_PER_SIDE) + wp.float64(0.5)) / per_side
    y = light.origin + a * light.u + b * light.v
    offset = y - x
    dist2 = wp.dot(offset, offset)
    w = offset / wp.sqrt(dist2)
    geometric = (wp.max(zero, wp.dot(w, n)) * wp.max(zero, -wp.dot(w, light.normal)) / dist2
                 * light.area / wp.float64(16.0))
    if geometric > zero and not segment_blocked(faces, start, y):
        return geometric * wp.vec3d(light.radiance)
    return wp.vec3d()


@wp.kernel
def direct_light_kernel(scene: SceneData, lights: wp.array(dtype=AreaLight),
                        key: wp.array(dtype=wp.int32), first_child: wp.array(dtype=wp.int32),
                        num_patches: wp.array(dtype=wp.int32), direct: wp.array(dtype=wp.vec3)):
    """Per compact patch (a block): E_direct at a leaf's centre from every light's 4 x 4
    sample centres, with visibility, its lanes taking the (light, sample) pairs in turn; 0 at
    inner patches. Patches from ``num_patches[0]`` on do nothing."""
    lanes = wp.block_dim()
    p = wp.tid() / lanes
    if p >= num_patches[0]:
        return
    if first_child[p] >= 0:
        if wp.tid() % lanes == 0:
            direct[p] = wp.vec3()
        return
    patch = decode(scene, key[p])
    face = scene.faces[patch.face]
    x = centre64(face, patch)
    start = x + SHADOW_OFFSET * face.normal64
    part = wp.vec3d()
    pair = wp.tid() % lanes
    while pair < lights.shape[0] * SAMPLES_PER_LIGHT:
        part += sample_irradiance(lights[pair / SAMPLES_PER_LIGHT], pair % SAMPLES_PER_LIGHT,
                                  scene.faces, x, face.normal64, start)
        pair += lanes
    total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]
    if wp.tid() % lanes == 0:
        direct[p] = wp.vec3(total)


@wp.kernel
def leaf_exitant_kernel(scene: SceneData, key: wp.array(dtype=wp.int32),
                        first_child: wp.array(dtype=wp.int32), albedo: wp.array(dtype=wp.vec3),
                        emission: wp.array(dtype=wp.vec3), direct: wp.array(dtype=wp.vec3),
                        incident: wp.array(dtype=wp.vec3), use_incident: wp.int32,
                        exitant: wp.array(dtype=wp.vec3), previous: wp.array(dtype=wp.vec3),
                        keep_previous: wp.int32, num_patches: wp.array(dtype=wp.int32)):
    """Per compact leaf (a block): ``Lout = Le + rho (E_direct + sum_b C_b Lin) / pi`` in every
    bin (the Lin term only with ``use_incident``: init uses E_direct alone), each lane summing
    and writing every ``lanes``-th bin. With ``keep_previous`` (AR's local step) it also keeps
    the leaf's Lin as Lin_prev, the leaves' share of the copy after pull. Launched over a
    state's capacity: patches from ``num_patches[0]`` on do nothing."""
    lanes = wp.block_dim()
    p = wp.tid() / lanes
    if p >= num_patches[0] or first_child[p] >= 0:
        return
    half = scene.half
    lane = wp.tid() % lanes
    part = wp.vec3()
    if use_incident != 0:
        b = lane
        while b < half:
            part += scene.cosine_weight[b] * incident[p * half + b]
            b += lanes
    irradiance = direct[p] + wp.tile_sum(wp.tile(part, preserve_type=True))[0]
    f = decode(scene, key[p]).face
    value = emission[f] + wp.cw_mul(albedo[f], irradiance) / 3.14159265358979
    b = lane
    while b < half:
        exitant[p * half + b] = value
        if keep_previous != 0:
            previous[p * half + b] = incident[p * half + b]
        b += lanes
