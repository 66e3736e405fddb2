"""Patch geometry on the device: the scene struct, TREE index decoding, corners, front bins and
the clipped point-to-polygon form factor (ALGORITHM.md sections 2-4), as Warp functions.

Every function here is a ``wp.func`` called by the kernels of this package, one thread per link
or per tree node; they compute in float32.
"""

from __future__ import annotations

import warp as wp

# Forward only: no adjoint kernels to generate and compile.
wp.set_module_options({"enable_backward": False})

CULL = wp.constant(0)
FINAL = wp.constant(1)
SPLIT_SENDER = wp.constant(2)
SPLIT_RECEIVER = wp.constant(3)
SPLIT_BOTH = wp.constant(4)

METHOD_AR = wp.constant(0)
METHOD_IV = wp.constant(1)

RADIANCE = wp.constant(0)
ANTIRADIANCE = wp.constant(1)

PI = wp.constant(3.14159265358979)
PI64 = wp.constant(wp.float64(3.141592653589793))


@wp.struct
class Face:
    """One face: parallelogram ``origin + a u + b v``, its frame, area, deepest level and
    bounding box (``box_min``, ``box_max``: the oracle's per-link tolerance), in float32
    (oracle, refine, tree) and in float64 (``*64``: bin search and recode)."""

    origin: wp.vec3
    u: wp.vec3
    v: wp.vec3
    normal: wp.vec3
    tangent: wp.vec3
    bitangent: wp.vec3
    area: wp.float32
    levels: wp.int32
    box_min: wp.vec3
    box_max: wp.vec3
    origin64: wp.vec3d
    u64: wp.vec3d
    v64: wp.vec3d
    normal64: wp.vec3d
    tangent64: wp.vec3d
    bitangent64: wp.vec3d


@wp.struct
class SceneData:
    """What every link kernel reads about the scene and the configuration.

    Attributes:
        faces: (F,) Face on the device.
        offset: (F + 1,) int32 first global TREE index of each face.
        num_faces: F.
        omega_bin: 4 pi / n.
        k: bands of z per hemisphere (n = 4 k^2).
        half: n / 2 front bins.
        method: METHOD_AR or METHOD_IV.
        cosine_weight: (n/2,) float32 C_fb.
    """

    faces: wp.array(dtype=Face)
    offset: wp.array(dtype=wp.int32)
    num_faces: wp.int32
    omega_bin: wp.float32
    k: wp.int32
    half: wp.int32
    method: wp.int32
    cosine_weight: wp.array(dtype=wp.float32)


@wp.struct
class Patch:
    """A decoded TREE node: face, level l, cell (i, j) and its local perfect-tree index t."""

    face: wp.int32
    level: wp.int32
    i: wp.int32
    j: wp.int32
    t: wp.int32


@wp.func
def level_start(level: wp.int32) -> wp.int32:
    """First local perfect-tree index of ``level`` (0..15): (4^l - 1) / 3, i.e. l bits 01."""
    return 0x55555555 & ((1 << (2 * level)) - 1)


@wp.func
def face_of(offset: wp.array(dtype=wp.int32), num_faces: wp.int32, x: wp.int32) -> wp.int32:
    """The face f with offset[f] <= x < offset[f + 1] (branchless binary search)."""
    lo = int(0)
    n = num_faces
    while n > 1:
        half = n / 2
        lo = wp.where(offset[lo + half] <= x, lo + half, lo)
        n -= half
    return lo


@wp.func
def level_of(t: wp.int32) -> wp.int32:
    """Level l of local index t: the number of l = 1..15 with (4^l - 1)/3 <= t, i.e. with
    4^l <= 3 t + 1."""
    key = wp.int64(3) * wp.int64(t) + wp.int64(1)
    level = int(0)
    for l in range(1, 16):
        level += wp.where(key >= (wp.int64(1) << wp.int64(2 * l)), 1, 0)
    return level


@wp.func
def compact_bits(code: wp.int32) -> wp.int32:
    """Gathers the even bits of ``code`` (bit 2k to bit k): one coordinate of a Morton code."""
    x = code & 0x55555555
    x = (x | (x >> 1)) & 0x33333333
    x = (x | (x >> 2)) & 0x0F0F0F0F
    x = (x | (x >> 4)) & 0x00FF00FF
    x = (x | (x >> 8)) & 0x0000FFFF
    return x


@wp.func
def decode(scene: SceneData, x: wp.int32) -> Patch:
    """Patch (face, level, i, j, t) of global TREE index x."""
    p = Patch()
    p.face = face_of(scene.offset, scene.num_faces, x)
    p.t = x - scene.offset[p.face]
    p.level = level_of(p.t)
    code = p.t - level_start(p.level)
    p.i = compact_bits(code)
    p.j = compact_bits(code >> 1)
    return p


@wp.func
def parent_index(scene: SceneData, p: Patch) -> wp.int32:
    """Global TREE index of the parent of a non-root patch: offset + (t - 1) / 4."""
    return scene.offset[p.face] + (p.t - 1) / 4


@wp.func
def child_index(scene: SceneData, p: Patch, q: wp.int32) -> wp.int32:
    """Global TREE index of child q (0..3) of a patch: offset + 4 t + 1 + q."""
    return scene.offset[p.face] + 4 * p.t + 1 + q


@wp.func
def splittable(scene: SceneData, p: Patch) -> wp.bool:
    """Whether the patch's area is at least A_min (level < L_f)."""
    return p.level < scene.faces[p.face].levels


@wp.func
def point_at(face: Face, a: wp.float32, b: wp.float32) -> wp.vec3:
    """The point ``origin + a u + b v`` of a face."""
    return face.origin + a * face.u + b * face.v


@wp.func
def corner_offset(q: wp.int32) -> wp.vec2i:
    """Cell offsets (da, db) of corner q: (0, 0), (1, 0), (1, 1), (0, 1) for q = 0..3."""
    da = int(0)
    if q == 1 or q == 2:
        da = 1
    db = int(0)
    if q >= 2:
        db = 1
    return wp.vec2i(da, db)


@wp.func
def corner(scene: SceneData, p: Patch, q: wp.int32) -> wp.vec3:
    """Corner q of a patch, in the order (i, j), (i+1, j), (i+1, j+1), (i, j+1)."""
    size = 1.0 / float(1 << p.level)
    offset = corner_offset(q)
    return point_at(scene.faces[p.face], float(p.i + offset[0]) * size,
                    float(p.j + offset[1]) * size)


@wp.func
def centre(scene: SceneData, p: Patch) -> wp.vec3:
    """Centre of a patch, at a = (i + 1/2) / 2^l, b = (j + 1/2) / 2^l."""
    size = 1.0 / float(1 << p.level)
    return point_at(scene.faces[p.face], (float(p.i) + 0.5) * size, (float(p.j) + 0.5) * size)


@wp.func
def patch_area(scene: SceneData, p: Patch) -> wp.float32:
    """A_f / 4^l."""
    size = 1.0 / float(1 << p.level)
    return scene.faces[p.face].area * size * size


@wp.func
def front_bin(scene: SceneData, face: Face, w: wp.vec3d) -> wp.int32:
    """Front bin fb in [0, n/2) of unit direction w in the face's frame (z clamped to >= 0),
    in float64 with the reference's operation order."""
    k = scene.k
    zero = wp.float64(0.0)
    # + 0 turns -0 into +0: at the poles and on the phi = pi seam the sector must not depend
    # on the sign of a zero (the reference's sums start from +0).
    x = wp.dot(w, face.tangent64) + zero
    y = wp.dot(w, face.bitangent64) + zero
    z = wp.max(wp.dot(w, face.normal64), zero)
    kd = wp.float64(k)
    iz = wp.clamp(int(wp.floor((z + wp.float64(1.0)) * kd)), 0, 2 * k - 1)
    ip = wp.clamp(int(wp.floor((wp.atan2(y, x) + PI64) * kd / PI64)), 0, 2 * k - 1)
    return (iz - k) * 2 * k + ip


@wp.func
def point_at64(face: Face, a: wp.float64, b: wp.float64) -> wp.vec3d:
    """``origin + a u + b v`` of a face, in float64."""
    return face.origin64 + a * face.u64 + b * face.v64


@wp.func
def corner64(face: Face, p: Patch, q: wp.int32) -> wp.vec3d:
    """Corner q of a patch (order as ``corner``), evaluated in float64."""
    size = wp.float64(1.0) / wp.float64(1 << p.level)
    offset = corner_offset(q)
    return point_at64(face, wp.float64(p.i + offset[0]) * size,
                      wp.float64(p.j + offset[1]) * size)


@wp.func
def centre64(face: Face, p: Patch) -> wp.vec3d:
    """Centre of a patch, evaluated in float64."""
    size = wp.float64(1.0) / wp.float64(1 << p.level)
    half = wp.float64(0.5)
    return point_at64(face, (wp.float64(p.i) + half) * size, (wp.float64(p.j) + half) * size)


@wp.func
def lambert_term(a: wp.vec3d, b: wp.vec3d, normal: wp.vec3d) -> wp.float64:
    """gamma n . normalize(a x b) for one edge of the polygon seen from the receiver centre."""
    c = wp.cross(a, b)
    length = wp.length(c)
    if length > wp.float64(0.0):
        return wp.atan2(length, wp.dot(a, b)) * wp.dot(c, normal) / length
    return wp.float64(0.0)


@wp.func
def form_factor(scene: SceneData, s: Patch, r: Patch) -> wp.float32:
    """Point-to-polygon form factor from the centre of r (normal n_r) to sender patch s clipped
    to r's front half-space (Sutherland-Hodgman, streamed: each clipped vertex adds its Lambert
    edge term as soon as it is emitted). 0 for fewer than 3 vertices.

    Evaluated in float64: a sender clipped to a thin sliver sums O(1) edge terms to a small F,
    which float32 resolves only to about 2 %.
    """
    face_s = scene.faces[s.face]
    face_r = scene.faces[r.face]
    point = centre64(face_r, r)
    normal = face_r.normal64
    zero = wp.float64(0.0)
    total = zero
    count = int(0)
    first = wp.vec3d()
    previous = wp.vec3d()
    for q in range(4):
        p0 = corner64(face_s, s, q) - point
        p1 = corner64(face_s, s, (q + 1) % 4) - point
        h0 = wp.dot(p0, normal)
        h1 = wp.dot(p1, normal)
        for slot in range(2):
            emit = False
            vertex = p0
            if slot == 0:
                emit = h0 >= zero
            else:
                emit = (h0 >= zero) != (h1 >= zero)
                vertex = p0 + (h0 / (h0 - h1)) * (p1 - p0)
            if emit:
                if count == 0:
                    first = vertex
                else:
                    total += lambert_term(previous, vertex, normal)
                previous = vertex
                count += 1
    if count < 3:
        return 0.0
    total += lambert_term(previous, first, normal)
    return wp.float32(wp.abs(total) / (wp.float64(2.0) * PI64))
