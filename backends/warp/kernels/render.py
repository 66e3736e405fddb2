"""Rendering kernel (ALGORITHM.md section 7), one thread per pixel.

The ray cast and the descent of the compact tree follow ``framework.core.image.first_hits`` and
``deepest_patches`` and run in float64 (the hit's face and cell must be those of the reference),
the looked-up radiance is float32.
"""

from __future__ import annotations

import warp as wp

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.kernels.light import AreaLight
from backends.warp.patch import Face, SceneData, front_bin


@wp.func
def no_hit() -> wp.vec4d:
    """(t = +inf, a, b, index -1): no hit."""
    return wp.vec4d(wp.float64(wp.inf), wp.float64(0.0), wp.float64(0.0), wp.float64(-1.0))


@wp.func
def hit_parallelogram(origin: wp.vec3d, u: wp.vec3d, v: wp.vec3d, start: wp.vec3d,
                      d: wp.vec3d) -> wp.vec4d:
    """(t, a, b, 1) of a front-facing hit with t > 0 and a, b in [0, 1], else no_hit()."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    normal = wp.cross(u, v)
    denom = wp.dot(d, normal)
    if not (denom < zero):
        return no_hit()
    t = wp.dot(origin - start, normal) / denom
    rel = start + t * d - origin
    norm2 = wp.dot(normal, normal)
    a = wp.dot(wp.cross(rel, v), normal) / norm2
    b = wp.dot(wp.cross(u, rel), normal) / norm2
    if t > zero and a >= zero and a <= one and b >= zero and b <= one:
        return wp.vec4d(t, a, b, one)
    return no_hit()


@wp.func
def nearest_face(faces: wp.array(dtype=Face), start: wp.vec3d, d: wp.vec3d) -> wp.vec4d:
    """(t, a, b, face index) of the nearest front-facing face hit (ties: lowest index)."""
    best = no_hit()
    for f in range(faces.shape[0]):
        face = faces[f]
        hit = hit_parallelogram(face.origin64, face.u64, face.v64, start, d)
        if hit[0] < best[0]:
            best = wp.vec4d(hit[0], hit[1], hit[2], wp.float64(f))
    return best


@wp.func
def nearest_light(lights: wp.array(dtype=AreaLight), start: wp.vec3d, d: wp.vec3d) -> wp.vec4d:
    """(t, a, b, light index) of the nearest light seen from its emitting side."""
    best = no_hit()
    for l in range(lights.shape[0]):
        light = lights[l]
        hit = hit_parallelogram(light.origin, light.u, light.v, start, d)
        if hit[0] < best[0]:
            best = wp.vec4d(hit[0], hit[1], hit[2], wp.float64(l))
    return best


@wp.func
def deepest_patch(scene: SceneData, compact: wp.array(dtype=wp.int32),
                  first_child: wp.array(dtype=wp.int32), face: wp.int32, a: wp.float64,
                  b: wp.float64) -> wp.vec2i:
    """(compact index, level) of the deepest patch of ``face`` containing (a, b); (-1, 0) if
    the face has no patch. At level l the cell is min(floor(a 2^l), 2^l - 1)."""
    patch = compact[scene.offset[face]]
    level = int(0)
    if patch < 0:
        return wp.vec2i(-1, 0)
    while first_child[patch] >= 0:
        scale = wp.float64(1 << (level + 1))
        qa = int(wp.min(wp.floor(a * scale), scale - wp.float64(1.0))) & 1
        qb = int(wp.min(wp.floor(b * scale), scale - wp.float64(1.0))) & 1
        patch = first_child[patch] + qa + 2 * qb
        level += 1
    return wp.vec2i(patch, level)


@wp.func
def lookup(exitant: wp.array(dtype=wp.vec3), bins: wp.int32, patch: wp.int32,
           fb: wp.int32) -> wp.vec3:
    """Lout[patch, fb] of ``bins`` stored bins a patch (n/2 dense, 1 sparse: one value a
    patch), zero where patch is -1."""
    if patch < 0:
        return wp.vec3()
    return exitant[patch * bins + wp.min(fb, bins - 1)]


@wp.func
def smoothed(scene: SceneData, compact: wp.array(dtype=wp.int32),
             first_child: wp.array(dtype=wp.int32), exitant: wp.array(dtype=wp.vec3),
             bins: wp.int32, face: wp.int32, a: wp.float64, b: wp.float64, level: wp.int32,
             fb: wp.int32) -> wp.vec3:
    """Bilinear interpolation between the centres of the 4 nearest cells of the leaf's level,
    cells clamped to the face; each cell centre shows the deepest patch containing it."""
    one = wp.float64(1.0)
    half_cell = wp.float64(0.5)
    cells = wp.float64(1 << level)
    ca = a * cells - half_cell
    cb = b * cells - half_cell
    ia = wp.floor(ca)
    ib = wp.floor(cb)
    fa = ca - ia
    fb_weight = cb - ib
    total = wp.vec3()
    for corner in range(4):
        da = wp.float64(corner % 2)
        db = wp.float64(corner / 2)
        wa = (one - fa) * (one - da) + fa * da
        wb = (one - fb_weight) * (one - db) + fb_weight * db
        sa = (wp.clamp(ia + da, wp.float64(0.0), cells - one) + half_cell) / cells
        sb = (wp.clamp(ib + db, wp.float64(0.0), cells - one) + half_cell) / cells
        cell = deepest_patch(scene, compact, first_child, face, sa, sb)
        total += wp.float32(wa * wb) * lookup(exitant, bins, cell[0], fb)
    return total


@wp.kernel
def render_kernel(scene: SceneData, lights: wp.array(dtype=AreaLight), position: wp.vec3d,
                  directions: wp.array(dtype=wp.vec3d), compact: wp.array(dtype=wp.int32),
                  first_child: wp.array(dtype=wp.int32), exitant: wp.array(dtype=wp.vec3),
                  bins: wp.int32, smooth: wp.int32, image: wp.array(dtype=wp.vec3)):
    """Per pixel: a light's radiance where a light is strictly nearer than the nearest face,
    else Lout of the deepest patch at the hit in the front bin towards the camera (``bins``
    stored bins a patch: n/2 dense, 1 sparse)."""
    pixel = wp.tid()
    d = directions[pixel]
    hit = nearest_face(scene.faces, position, d)
    light = nearest_light(lights, position, d)
    if light[3] >= wp.float64(0.0) and light[0] < hit[0]:
        image[pixel] = lights[int(light[3])].radiance
        return
    if hit[3] < wp.float64(0.0):
        image[pixel] = wp.vec3()
        return
    face = int(hit[3])
    fb = front_bin(scene, scene.faces[face], -d)
    cell = deepest_patch(scene, compact, first_child, face, hit[1], hit[2])
    value = lookup(exitant, bins, cell[0], fb)
    if smooth != 0 and cell[0] >= 0:
        value = smoothed(scene, compact, first_child, exitant, bins, face, hit[1], hit[2],
                         cell[1], fb)
    image[pixel] = value


@wp.kernel
def tone_map_kernel(image: wp.array(dtype=wp.vec3), exposure: wp.float32, inverse_gamma: wp.float32,
                    pixels: wp.array(dtype=wp.uint8)):
    """Per pixel: ``round(255 clamp(exposure L, 0, 1)^(1/gamma))`` of each channel to 8 bits,
    as ``framework.core.image.tone_map`` does on the host (float32)."""
    pixel = wp.tid()
    value = image[pixel]
    for channel in range(3):
        display = wp.pow(wp.clamp(exposure * value[channel], 0.0, 1.0), inverse_gamma)
        pixels[3 * pixel + channel] = wp.uint8(int(display * 255.0 + 0.5))
