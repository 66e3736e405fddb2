"""Device posing of a moving scene's faces and lights (``framework.dynamic.rigid``).

Each face or light of a moving group maps as ``pivot + translation + R (x - pivot)`` (origin)
and ``R x`` (edges), then its frame, area and bounding box follow as the host's
``framework.core.geometry`` builds them. Every operation is the host's float64 operation in the
host's order, and the module is built without contraction (``fuse_fp`` off: no fused
multiply-add), so each record is the host's bit for bit once rounded to float32.
"""

from __future__ import annotations

import warp as wp

from backends.warp.kernels.light import AreaLight
from backends.warp.patch import Face

wp.set_module_options({"enable_backward": False, "fuse_fp": False})


@wp.func
def rotate(r: wp.mat33d, x: wp.vec3d) -> wp.vec3d:
    """``R x`` as ``rigid.rotate``: ``(R[:, 0] x0 + R[:, 1] x1) + R[:, 2] x2``."""
    return wp.vec3d((r[0, 0] * x[0] + r[0, 1] * x[1]) + r[0, 2] * x[2],
                    (r[1, 0] * x[0] + r[1, 1] * x[1]) + r[1, 2] * x[2],
                    (r[2, 0] * x[0] + r[2, 1] * x[1]) + r[2, 2] * x[2])


@wp.func
def cross(a: wp.vec3d, b: wp.vec3d) -> wp.vec3d:
    """``np.cross`` of two 3-vectors, in its order."""
    return wp.vec3d(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0])


@wp.func
def length(x: wp.vec3d) -> wp.float64:
    """``np.linalg.norm`` of a 3-vector: ``sqrt((x0^2 + x1^2) + x2^2)``."""
    return wp.sqrt((x[0] * x[0] + x[1] * x[1]) + x[2] * x[2])


@wp.func
def scaled(x: wp.vec3d, divisor: wp.float64) -> wp.vec3d:
    """``x / divisor`` per component (IEEE division)."""
    return wp.vec3d(x[0] / divisor, x[1] / divisor, x[2] / divisor)


@wp.func
def fold_min(m: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """One step of NumPy's minimum over the corners: ``m`` where strictly smaller, else ``c``
    (of +0 and -0 the later corner wins, as in ``corners.min(axis=0)``)."""
    return wp.vec3d(wp.where(m[0] < c[0], m[0], c[0]), wp.where(m[1] < c[1], m[1], c[1]),
                    wp.where(m[2] < c[2], m[2], c[2]))


@wp.func
def fold_max(m: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """``fold_min`` for the maximum."""
    return wp.vec3d(wp.where(m[0] > c[0], m[0], c[0]), wp.where(m[1] > c[1], m[1], c[1]),
                    wp.where(m[2] > c[2], m[2], c[2]))


@wp.func
def posed_point(x: wp.vec3d, r: wp.mat33d, pivot: wp.vec3d, shift: wp.vec3d) -> wp.vec3d:
    """``(pivot + translation) + R (x - pivot)`` (``Pose.point``), ``shift`` the translation."""
    return (pivot + shift) + rotate(r, x - pivot)


#: float64 per group of the pose rows (``framework.core.poses.POSE_STRIDE``).
POSE_STRIDE = wp.constant(15)


@wp.func
def pose_vector(poses: wp.array(dtype=wp.float64), start: wp.int32) -> wp.vec3d:
    return wp.vec3d(poses[start], poses[start + 1], poses[start + 2])


@wp.func
def posed_item(index: wp.int32, origin: wp.array(dtype=wp.vec3d), u: wp.array(dtype=wp.vec3d),
               v: wp.array(dtype=wp.vec3d), group: wp.array(dtype=wp.int32),
               poses: wp.array(dtype=wp.float64)):
    """(origin, u, v) of rest face or light ``index`` in its group's pose (group -1: at rest),
    from the pose rows (``PoseTable.rows``: per group R row-major, pivot, translation)."""
    o = origin[index]
    a = u[index]
    b = v[index]
    g = group[index]
    if g >= 0:
        p = g * POSE_STRIDE
        r = wp.mat33d(poses[p], poses[p + 1], poses[p + 2], poses[p + 3], poses[p + 4],
                      poses[p + 5], poses[p + 6], poses[p + 7], poses[p + 8])
        o = posed_point(o, r, pose_vector(poses, p + 9), pose_vector(poses, p + 12))
        a = rotate(r, a)
        b = rotate(r, b)
    return o, a, b


@wp.kernel
def pose_faces_kernel(origin: wp.array(dtype=wp.vec3d), u: wp.array(dtype=wp.vec3d),
                      v: wp.array(dtype=wp.vec3d), albedo: wp.array(dtype=wp.vec3),
                      emission: wp.array(dtype=wp.vec3), group: wp.array(dtype=wp.int32),
                      poses: wp.array(dtype=wp.float64), faces: wp.array(dtype=Face),
                      albedo_out: wp.array(dtype=wp.vec3),
                      emission_out: wp.array(dtype=wp.vec3)):
    """Face f: its rest ``origin``, ``u``, ``v`` (float64) posed by its group's pose (group -1:
    at rest), then the record as ``geometry.face_arrays`` and the upload make it (normal
    ``u x v / |u x v|``, tangent ``u / |u|``, bitangent ``n x t``, area, the corners' box); its
    TREE depth (``levels``) stays. Albedo and emission are copied."""
    f = wp.tid()
    o, a, b = posed_item(f, origin, u, v, group, poses)
    c = cross(a, b)
    area = length(c)
    normal = scaled(c, area)
    tangent = scaled(a, length(a))
    bitangent = cross(normal, tangent)
    ou = o + a
    ov = o + b
    ouv = ou + b
    record = faces[f]
    record.origin = wp.vec3(o)
    record.u = wp.vec3(a)
    record.v = wp.vec3(b)
    record.normal = wp.vec3(normal)
    record.tangent = wp.vec3(tangent)
    record.bitangent = wp.vec3(bitangent)
    record.area = wp.float32(area)
    record.box_min = wp.vec3(fold_min(fold_min(fold_min(o, ou), ov), ouv))
    record.box_max = wp.vec3(fold_max(fold_max(fold_max(o, ou), ov), ouv))
    record.origin64 = o
    record.u64 = a
    record.v64 = b
    record.normal64 = normal
    record.tangent64 = tangent
    record.bitangent64 = bitangent
    faces[f] = record
    albedo_out[f] = albedo[f]
    emission_out[f] = emission[f]


@wp.kernel
def pose_lights_kernel(origin: wp.array(dtype=wp.vec3d), u: wp.array(dtype=wp.vec3d),
                       v: wp.array(dtype=wp.vec3d), radiance: wp.array(dtype=wp.vec3),
                       group: wp.array(dtype=wp.int32), poses: wp.array(dtype=wp.float64),
                       lights: wp.array(dtype=AreaLight)):
    """Light l posed as a face is, then its record as ``geometry.light_arrays`` makes it
    (area ``|u x v|``, normal ``u x v / area``, or ``u x v`` for a degenerate light)."""
    index = wp.tid()
    o, a, b = posed_item(index, origin, u, v, group, poses)
    c = cross(a, b)
    area = length(c)
    divisor = area
    if area <= wp.float64(0.0):
        divisor = wp.float64(1.0)
    light = AreaLight()
    light.origin = o
    light.u = a
    light.v = b
    light.normal = scaled(c, divisor)
    light.area = area
    light.radiance = radiance[index]
    lights[index] = light
