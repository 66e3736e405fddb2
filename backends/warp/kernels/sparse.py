"""Kernels of the sparse light storage's bounce (docs/spec-choices.md, "Sparse light storage"),
one thread per link, relay triple, inner patch of a level or patch (AR's received bins summed
per patch over their sorted keys). Lout and the irradiance are one vec3 a patch; AR's G and
Lin_prev one vec3 a received or sender bin. Slots and indices are int32; ``LOSER`` marks an IV
link that never carries light (``framework.flow.sparse_layout``). Lists launched over a
capacity read their length on the device (``count[0]``); a level's inner patches come from
``kernels.levels``' lists.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

from backends.warp.kernels.levels import level_patch
from backends.warp.patch import RADIANCE, SceneData, face_of

LOSER = wp.constant(-2)


@wp.kernel
def gather_ar_sparse_kernel(src: wp.array(dtype=wp.int32), kind: wp.array(dtype=wp.int32),
                            weight: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
                            link_received: wp.array(dtype=wp.int32),
                            link_sender: wp.array(dtype=wp.int32), half: wp.int32,
                            exitant: wp.array(dtype=wp.vec3),
                            antiradiance: wp.array(dtype=wp.vec3),
                            gathered: wp.array(dtype=wp.vec3)):
    """Per link below count[0]: ``G[slot] += w Lout[src patch]`` (RADIANCE) or
    ``-= w Lin_prev[sender slot]``."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    value = wp.vec3()
    if kind[tid] == RADIANCE:
        value = exitant[src[tid] / half]
    else:
        value = -antiradiance[link_sender[tid]]
    wp.atomic_add(gathered, link_received[tid], weight[tid] * value)


@wp.kernel
def received_irradiance_kernel(received: wp.array(dtype=wp.int32),
                               patch_received: wp.array(dtype=wp.int32),
                               gathered: wp.array(dtype=wp.vec3),
                               cosine_weight: wp.array(dtype=wp.float32), half: wp.int32,
                               irradiance: wp.array(dtype=wp.vec3)):
    """Per patch slot p: ``e[p] = sum of C_b G[slot]`` over its received bins, the slots
    ``patch_received[p] .. patch_received[p + 1] - 1`` (the keys are sorted: a segmented sum,
    no atomics)."""
    p = wp.tid()
    total = wp.vec3()
    for r in range(patch_received[p], patch_received[p + 1]):
        total += cosine_weight[received[r] % half] * gathered[r]
    irradiance[p] = total


@wp.kernel
def gather_iv_sparse_kernel(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32),
                            weight: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
                            replaced: wp.array(dtype=wp.int32),
                            cosine_weight: wp.array(dtype=wp.float32), half: wp.int32,
                            exitant: wp.array(dtype=wp.vec3),
                            irradiance: wp.array(dtype=wp.vec3)):
    """Per winning link k below count[0]: ``d[receiver patch] += C_b (w_k Lout[src_k] -
    w_r Lout[src_r])``, r the link it replaces (none: 0)."""
    tid = wp.tid()
    if tid >= count[0]:
        return
    before = replaced[tid]
    if before == LOSER:
        return
    value = weight[tid] * exitant[src[tid] / half]
    if before >= 0:
        value = value - weight[before] * exitant[src[before] / half]
    wp.atomic_add(irradiance, dst[tid] / half, cosine_weight[dst[tid] % half] * value)


@wp.kernel
def push_sparse_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                       counts: wp.array(dtype=wp.int32), l: wp.int32,
                       first_child: wp.array(dtype=wp.int32),
                       irradiance: wp.array(dtype=wp.vec3)):
    """Per inner patch of level l: its irradiance added to its 4 children's."""
    p = level_patch(inner, starts, counts, l, wp.tid())
    if p < 0:
        return
    c = first_child[p]
    for q in range(4):
        irradiance[c + q] = irradiance[c + q] + irradiance[p]


@wp.kernel
def pull_sparse_kernel(inner: wp.array(dtype=wp.int32), starts: wp.array(dtype=wp.int32),
                       counts: wp.array(dtype=wp.int32), l: wp.int32,
                       first_child: wp.array(dtype=wp.int32), exitant: wp.array(dtype=wp.vec3)):
    """Per inner patch of level l: Lout = the mean of its 4 children's."""
    p = level_patch(inner, starts, counts, l, wp.tid())
    if p < 0:
        return
    c = first_child[p]
    exitant[p] = 0.25 * (exitant[c] + exitant[c + 1] + exitant[c + 2] + exitant[c + 3])


@wp.kernel
def relay_kernel(relay_received: wp.array(dtype=wp.int32),
                 relay_sender: wp.array(dtype=wp.int32), relay_factor: wp.array(dtype=wp.float32),
                 gathered: wp.array(dtype=wp.vec3), antiradiance: wp.array(dtype=wp.vec3)):
    """Per relay triple: ``Lin_prev[sender slot] += factor G[received slot]``."""
    tid = wp.tid()
    value = relay_factor[tid] * gathered[relay_received[tid]]
    wp.atomic_add(antiradiance, relay_sender[tid], value)


@wp.kernel
def leaf_sparse_kernel(scene: SceneData, key: wp.array(dtype=wp.int32),
                       first_child: wp.array(dtype=wp.int32),
                       num_patches: wp.array(dtype=wp.int32), albedo: wp.array(dtype=wp.vec3),
                       emission: wp.array(dtype=wp.vec3), direct: wp.array(dtype=wp.vec3),
                       irradiance: wp.array(dtype=wp.vec3), exitant: wp.array(dtype=wp.vec3)):
    """Per compact leaf below num_patches[0]: ``Lout = Le + rho (E_direct + E) / pi`` (its face
    found from its TREE key)."""
    p = wp.tid()
    if p >= num_patches[0] or first_child[p] >= 0:
        return
    f = face_of(scene.offset, scene.num_faces, key[p])
    exitant[p] = emission[f] + wp.cw_mul(albedo[f], direct[p] + irradiance[p]) / 3.14159265358979
