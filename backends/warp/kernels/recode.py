"""Bin encoding kernels (ALGORITHM.md section 4): bin search and recode, one thread per final
link; bin search and the form factor evaluate their geometry in float64."""

from __future__ import annotations

import warp as wp

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

from backends.warp.patch import (
    ANTIRADIANCE,
    METHOD_AR,
    METHOD_IV,
    PI,
    RADIANCE,
    SceneData,
    centre64,
    decode,
    form_factor,
    front_bin,
)


@wp.kernel
def bin_search_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                      receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                      fb_s: wp.array(dtype=wp.int32), fb_r: wp.array(dtype=wp.int32),
                      kind: wp.array(dtype=wp.int32)):
    """Per final link: receiver front bin of w^ = (c_s - c_r)/|c_s - c_r|, kind, and the
    sender's front bin of -w^ (RADIANCE) or +w^ (ANTIRADIANCE); float64 geometry."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    s = decode(scene, sender[tid])
    r = decode(scene, receiver[tid])
    face_s = scene.faces[s.face]
    face_r = scene.faces[r.face]
    d = centre64(face_s, s) - centre64(face_r, r)
    w = d / wp.length(d)
    fb_r[tid] = front_bin(scene, face_r, w)
    code = RADIANCE
    if scene.method == METHOD_AR and not (wp.dot(face_s.normal64, -d) > wp.float64(0.0)):
        code = ANTIRADIANCE
    kind[tid] = code
    if code == RADIANCE:
        fb_s[tid] = front_bin(scene, face_s, -w)
    else:
        fb_s[tid] = front_bin(scene, face_s, w)


@wp.kernel
def recode_kernel(scene: SceneData, sender: wp.array(dtype=wp.int32),
                  receiver: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  compact: wp.array(dtype=wp.int32), fb_s: wp.array(dtype=wp.int32),
                  fb_r: wp.array(dtype=wp.int32), src: wp.array(dtype=wp.int32),
                  dst: wp.array(dtype=wp.int32), weight: wp.array(dtype=wp.float32),
                  dist: wp.array(dtype=wp.float32), sender_index: wp.array(dtype=wp.int32)):
    """Per final link: src/dst bins of the compact tree, weight pi F / C_fb_r (IV: at least 1)
    with F the clipped point-to-polygon form factor, and the centre distance."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    s = decode(scene, sender[tid])
    r = decode(scene, receiver[tid])
    s_idx = compact[sender[tid]]
    src[tid] = s_idx * scene.half + fb_s[tid]
    dst[tid] = compact[receiver[tid]] * scene.half + fb_r[tid]
    sender_index[tid] = s_idx
    ratio = PI * form_factor(scene, s, r) / scene.cosine_weight[fb_r[tid]]
    if scene.method == METHOD_IV:
        ratio = wp.max(1.0, ratio)
    weight[tid] = ratio
    d = centre64(scene.faces[s.face], s) - centre64(scene.faces[r.face], r)
    dist[tid] = wp.float32(wp.length(d))
