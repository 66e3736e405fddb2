"""Triton kernels of ``backends.torch.scene_pose``'s device posing on CUDA: the posed faces' tables
in one launch and the posed lights' in another, where the tensor code is about 120 kernels
(each of which a CUDA graph launches as one node, some 3 us of the host's time each in an
unarchived profile on an H200).

Each value is ``scene_pose``'s float64 operation in its order (``rigid.rotate``'s ``R x``, NumPy's
cross product, norm and three-term dot products, the corners' running minimum and maximum),
built without contraction, with IEEE float64 division and square root, and rounded once to its
table's dtype: the tables are the tensor code's, and so the host upload's, bit for bit.
"""

from __future__ import annotations

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    from backends.torch.kernels.refine import cross3, dot3, load3

    @triton.jit
    def _store3(table, row, x, y, z, live):
        """(x, y, z) into row ``row`` of a (rows, 3) table, converted to its dtype."""
        kind = table.dtype.element_ty
        tl.store(table + row * 3, x.to(kind), mask=live)
        tl.store(table + row * 3 + 1, y.to(kind), mask=live)
        tl.store(table + row * 3 + 2, z.to(kind), mask=live)

    @triton.jit
    def _posed(origin, u, v, group_ptr, poses_ptr, row, live):
        """(origin, u, v) of rest item ``row`` in its group's pose, nine float64 blocks:
        ``(pivot + translation) + R (o - pivot)``, ``R u``, ``R v``; group -1 stays at rest."""
        ox, oy, oz = load3(origin, row, live)
        ux, uy, uz = load3(u, row, live)
        vx, vy, vz = load3(v, row, live)
        group = tl.load(group_ptr + row, mask=live, other=-1)
        moving = live & (group >= 0)
        p = poses_ptr + tl.where(moving, group, 0) * 15
        r00 = tl.load(p, mask=moving, other=1.0)
        r01 = tl.load(p + 1, mask=moving, other=0.0)
        r02 = tl.load(p + 2, mask=moving, other=0.0)
        r10 = tl.load(p + 3, mask=moving, other=0.0)
        r11 = tl.load(p + 4, mask=moving, other=1.0)
        r12 = tl.load(p + 5, mask=moving, other=0.0)
        r20 = tl.load(p + 6, mask=moving, other=0.0)
        r21 = tl.load(p + 7, mask=moving, other=0.0)
        r22 = tl.load(p + 8, mask=moving, other=1.0)
        px, py, pz = load3(p + 9, 0, moving)
        tx, ty, tz = load3(p + 12, 0, moving)
        dx, dy, dz = ox - px, oy - py, oz - pz
        qx = (px + tx) + ((r00 * dx + r01 * dy) + r02 * dz)
        qy = (py + ty) + ((r10 * dx + r11 * dy) + r12 * dz)
        qz = (pz + tz) + ((r20 * dx + r21 * dy) + r22 * dz)
        ax = (r00 * ux + r01 * uy) + r02 * uz
        ay = (r10 * ux + r11 * uy) + r12 * uz
        az = (r20 * ux + r21 * uy) + r22 * uz
        bx = (r00 * vx + r01 * vy) + r02 * vz
        by = (r10 * vx + r11 * vy) + r12 * vz
        bz = (r20 * vx + r21 * vy) + r22 * vz
        return (tl.where(moving, qx, ox), tl.where(moving, qy, oy), tl.where(moving, qz, oz),
                tl.where(moving, ax, ux), tl.where(moving, ay, uy), tl.where(moving, az, uz),
                tl.where(moving, bx, vx), tl.where(moving, by, vy), tl.where(moving, bz, vz))

    @triton.jit
    def _fold(m, c, SMALLER: tl.constexpr):
        """One step of the corners' running minimum (maximum): ``m`` where strictly smaller
        (larger), else the next corner ``c``."""
        if SMALLER:
            return tl.where(m < c, m, c)
        return tl.where(m > c, m, c)

    @triton.jit
    def _box(ox, ux, vx, SMALLER: tl.constexpr):
        """The running minimum (maximum) over the corners o, o + u, o + v, (o + u) + v of one
        coordinate."""
        return _fold(_fold(_fold(ox, ox + ux, SMALLER), ox + vx, SMALLER), (ox + ux) + vx, SMALLER)


def pose_faces_kernel(origin, u, v, albedo, emission, group, poses, f, out_origin, out_u,
                      out_v, out_normal, out_tangent, out_bitangent, out_plane, out_albedo,
                      out_emission, out_box_min, out_box_max, normal64, tangent64, bitangent64,
                      frame_origin, frame_u, frame_v, frame_area, planes, offsets, target_origin,
                      target_u, target_v, BLOCK: tl.constexpr):
    """Face i < f posed (``scene_pose.face_tables`` and the faces' part of ``light_tables``):
    from its rest (F, 3) float64 ``origin``, ``u``, ``v``, ``albedo``, ``emission``, its
    ``group`` (int64, -1 at rest) and the float64 pose rows, the float32 FaceTable columns
    ``out_*``, the float64 ``*64`` and ``frame_*`` tables, the (3F, 3) float64 plane rows n,
    A, B with their (3F,) offsets, and the float32 targets' rows of the faces."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = i < f
    ox, oy, oz, ux, uy, uz, vx, vy, vz = _posed(origin, u, v, group, poses, i, live)
    cx, cy, cz = cross3(ux, uy, uz, vx, vy, vz)
    area = tl.sqrt(dot3(cx, cy, cz, cx, cy, cz))
    nx, ny, nz = cx / area, cy / area, cz / area
    length = tl.sqrt(dot3(ux, uy, uz, ux, uy, uz))
    ex, ey, ez = ux / length, uy / length, uz / length
    bx, by, bz = cross3(nx, ny, nz, ex, ey, ez)
    _store3(out_origin, i, ox, oy, oz, live)
    _store3(frame_origin, i, ox, oy, oz, live)
    _store3(target_origin, i, ox, oy, oz, live)
    _store3(out_u, i, ux, uy, uz, live)
    _store3(frame_u, i, ux, uy, uz, live)
    _store3(target_u, i, ux, uy, uz, live)
    _store3(out_v, i, vx, vy, vz, live)
    _store3(frame_v, i, vx, vy, vz, live)
    _store3(target_v, i, vx, vy, vz, live)
    _store3(out_normal, i, nx, ny, nz, live)
    _store3(normal64, i, nx, ny, nz, live)
    _store3(out_tangent, i, ex, ey, ez, live)
    _store3(tangent64, i, ex, ey, ez, live)
    _store3(out_bitangent, i, bx, by, bz, live)
    _store3(bitangent64, i, bx, by, bz, live)
    tl.store(frame_area + i, area, mask=live)
    tl.store(out_plane + i, dot3(nx, ny, nz, ox, oy, oz).to(tl.float32), mask=live)
    rx, ry, rz = load3(albedo, i, live)
    _store3(out_albedo, i, rx, ry, rz, live)
    rx, ry, rz = load3(emission, i, live)
    _store3(out_emission, i, rx, ry, rz, live)
    _store3(out_box_min, i, _box(ox, ux, vx, True), _box(oy, uy, vy, True),
            _box(oz, uz, vz, True), live)
    _store3(out_box_max, i, _box(ox, ux, vx, False), _box(oy, uy, vy, False),
            _box(oz, uz, vz, False), live)
    norm2 = dot3(cx, cy, cz, cx, cy, cz)
    ax, ay, az = cross3(vx, vy, vz, cx, cy, cz)
    ax, ay, az = ax / norm2, ay / norm2, az / norm2
    qx, qy, qz = cross3(cx, cy, cz, ux, uy, uz)
    qx, qy, qz = qx / norm2, qy / norm2, qz / norm2
    _store3(planes, i, cx, cy, cz, live)
    _store3(planes, f + i, ax, ay, az, live)
    _store3(planes, 2 * f + i, qx, qy, qz, live)
    tl.store(offsets + i, dot3(ox, oy, oz, cx, cy, cz), mask=live)
    tl.store(offsets + f + i, dot3(ox, oy, oz, ax, ay, az), mask=live)
    tl.store(offsets + 2 * f + i, dot3(ox, oy, oz, qx, qy, qz), mask=live)


def pose_lights_kernel(origin, u, v, radiance, group, poses, n, f, point, point64, normal,
                       sample_radiance, sample_area, light_radiance, target_origin, target_u,
                       target_v, SIDE: tl.constexpr, BLOCK: tl.constexpr):
    """Light j < n posed (``scene_pose.light_tables``' lights): its SIDE x SIDE sample centres
    ``(o + a u) + b v`` (rows SIDE^2 j + k, float32 and float64), their normal ``u x v /
    |u x v|`` (``u x v`` where the area is 0), radiance and area ``|u x v| / SIDE^2`` (float32),
    its radiance, and its targets' rows f + j (float32); rest (L, 3) float64 tables in."""
    j = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = j < n
    ox, oy, oz, ux, uy, uz, vx, vy, vz = _posed(origin, u, v, group, poses, j, live)
    cx, cy, cz = cross3(ux, uy, uz, vx, vy, vz)
    area = tl.sqrt(dot3(cx, cy, cz, cx, cy, cz))
    divisor = tl.where(area > 0.0, area, 1.0)
    nx, ny, nz = cx / divisor, cy / divisor, cz / divisor
    rx, ry, rz = load3(radiance, j, live)
    _store3(light_radiance, j, rx, ry, rz, live)
    _store3(target_origin, f + j, ox, oy, oz, live)
    _store3(target_u, f + j, ux, uy, uz, live)
    _store3(target_v, f + j, vx, vy, vz, live)
    dA = area / (SIDE * SIDE)
    for k in tl.static_range(SIDE * SIDE):
        a = (k // SIDE + 0.5) / SIDE
        b = (k % SIDE + 0.5) / SIDE
        px, py, pz = (ox + a * ux) + b * vx, (oy + a * uy) + b * vy, (oz + a * uz) + b * vz
        row = j * (SIDE * SIDE) + k
        _store3(point, row, px, py, pz, live)
        _store3(point64, row, px, py, pz, live)
        _store3(normal, row, nx, ny, nz, live)
        _store3(sample_radiance, row, rx, ry, rz, live)
        tl.store(sample_area + row, dA.to(tl.float32), mask=live)
