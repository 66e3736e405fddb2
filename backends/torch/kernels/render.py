"""Triton kernel of ``backends.torch.render``'s dense render on CUDA: one launch for the radiance
of every pixel, where the eager code takes about 280 (its (rays, targets, 3) temporaries of the
nearest hit, four small kernels a level of the tree descent, four descents more when smoothed).

Per pixel the kernel takes ``render._nearest_chunk``'s float32 operations target by target
(IEEE divisions, ``tl.div_rn``: a plain ``/`` is not correctly rounded, and an ulp in a hit's
a or b moves the smoothed value)
(the smallest t, the first target on a tie), the front bin towards the camera as
``patch.front_bin`` does in float32 (its atan2 taken in float64 by ``recode._atan2`` and
rounded once, within an ulp of torch's float32 atan2), the descent of
``render.deepest_patches`` over the node table (TREE indices, so its shape does not change with
NP), the bilinear smoothing of ``render._smoothed`` in its corner order, and the lights'
radiance; tone mapping stays in tensor ops after it.
"""

from __future__ import annotations

import math

import numpy as np

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    from backends.torch.kernels.recode import _atan2
    from backends.torch.kernels.refine import cross3, dot3, load3, row3

    _PI32: tl.constexpr = tl.constexpr(float(np.float32(math.pi)))

    @triton.jit
    def _descend(face, a, b, offset_ptr, child0_ptr, compact_ptr, depth, live):
        """``render.deepest_patches`` of one hit: (TREE node + 1, 0 for none) of the deepest
        compact patch of ``face`` (-1: none) containing (a, b)."""
        has = live & (face >= 0)
        root = tl.load(offset_ptr + face, mask=has, other=0)
        node = tl.where(has & (tl.load(compact_ptr + root, mask=has, other=-1) >= 0), root + 1, 0)
        cells = (1 << depth).to(tl.float32)
        top = cells - 1.0
        ia = tl.minimum(tl.floor(tl.where(has, a, 0.0) * cells), top).to(tl.int64)
        ib = tl.minimum(tl.floor(tl.where(has, b, 0.0) * cells), top).to(tl.int64)
        for step in range(depth):
            shift = depth - 1 - step
            quadrant = ((ia >> shift) & 1) + 2 * ((ib >> shift) & 1)
            at = node > 0
            child = tl.load(child0_ptr + node - 1, mask=at, other=-1)
            inner = at & (child >= 0)
            inner = inner & (tl.load(compact_ptr + child, mask=inner, other=-1) >= 0)
            node = tl.where(inner, child + 1 + quadrant, node)
        return node

    @triton.jit
    def _lookup(node, front, compact_ptr, exitant_ptr, s_patch, s_bin, c):
        """Lout[patch of ``node``, front][c], 0 where ``node`` is 0 (no patch)."""
        at = node > 0
        patch = tl.load(compact_ptr + node - 1, mask=at, other=0)
        return tl.load(exitant_ptr + patch * s_patch + front * s_bin + c, mask=at, other=0.0)


if triton is not None:
    @triton.jit
    def _corner(face, a, b, level, offset_ptr, child0_ptr, compact_ptr, depth, live,
                DA: tl.constexpr, DB: tl.constexpr):
        """One corner (DA, DB) of ``render._smoothed``: its bilinear weight and the deepest
        patch (node + 1) containing the centre of the cell DA, DB away at the hit's level."""
        cells = (tl.full(a.shape, 1, tl.int64) << level).to(tl.float32)
        ca, cb = a * cells - 0.5, b * cells - 0.5
        ia, ib = tl.floor(ca), tl.floor(cb)
        fa, fb = ca - ia, cb - ib
        sa = tl.div_rn(tl.minimum(tl.maximum(ia + DA, 0.0), cells - 1.0) + 0.5, cells)
        sb = tl.div_rn(tl.minimum(tl.maximum(ib + DB, 0.0), cells - 1.0) + 0.5, cells)
        if DA:
            wa = fa
        else:
            wa = 1.0 - fa
        if DB:
            wb = fb
        else:
            wb = 1.0 - fb
        return wa * wb, _descend(face, sa, sb, offset_ptr, child0_ptr, compact_ptr, depth, live)


def radiance_kernel(start_ptr, direction_ptr, n, origin_ptr, u_ptr, v_ptr, m, num_faces,
                    tangent_ptr, bitangent_ptr, normal_ptr, k, offset_ptr, child0_ptr, level_ptr,
                    compact_ptr, depth, exitant_ptr, s_patch, s_bin, s_channel,
                    light_radiance_ptr, num_lights, out_ptr, SMOOTH: tl.constexpr,
                    BLOCK: tl.constexpr):
    """Radiance of pixel i < n ((n, 3) float32 into ``out``), as ``render._radiance_of`` of
    ``render.nearest_hits``: rays ``start + t direction`` against the m targets (the faces,
    then the lights) whose front faces them, the hit face's Lout towards the camera (strides
    ``s_patch``, ``s_bin``, ``s_channel`` of Lout, so a sparse light's expanded view reads as
    it is), smoothed with SMOOTH; a light's radiance; black for a miss."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = i < n
    sx, sy, sz = tl.load(start_ptr), tl.load(start_ptr + 1), tl.load(start_ptr + 2)
    dx, dy, dz = load3(direction_ptr, i, live)
    best = tl.full((BLOCK,), float("inf"), tl.float32)
    index = tl.full((BLOCK,), -1, tl.int64)
    ha = tl.zeros((BLOCK,), dtype=tl.float32)
    hb = tl.zeros((BLOCK,), dtype=tl.float32)
    for j in range(m):
        ox, oy, oz = row3(origin_ptr, j)
        ux, uy, uz = row3(u_ptr, j)
        vx, vy, vz = row3(v_ptr, j)
        nx, ny, nz = cross3(ux, uy, uz, vx, vy, vz)
        norm2 = dot3(nx, ny, nz, nx, ny, nz)
        denom = dot3(dx, dy, dz, nx, ny, nz)
        t = tl.div_rn(dot3(ox - sx, oy - sy, oz - sz, nx, ny, nz), denom)
        px, py, pz = sx + t * dx - ox, sy + t * dy - oy, sz + t * dz - oz
        qx, qy, qz = cross3(px, py, pz, vx, vy, vz)
        a = tl.div_rn(dot3(qx, qy, qz, nx, ny, nz), norm2)
        qx, qy, qz = cross3(ux, uy, uz, px, py, pz)
        b = tl.div_rn(dot3(qx, qy, qz, nx, ny, nz), norm2)
        inside = (denom < 0.0) & (t > 0.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
        nearer = inside & (t < best)
        best = tl.where(nearer, t, best)
        index = tl.where(nearer, j, index)
        ha = tl.where(nearer, a, ha)
        hb = tl.where(nearer, b, hb)
    is_face = live & (index >= 0) & (index < num_faces)
    face = tl.where(is_face, index, -1)
    frame = tl.where(is_face, index, 0)
    tx, ty, tz = load3(tangent_ptr, frame, is_face)
    bx, by, bz = load3(bitangent_ptr, frame, is_face)
    fx, fy, fz = load3(normal_ptr, frame, is_face)
    x = dot3(-dx, -dy, -dz, tx, ty, tz) + 0.0
    y = dot3(-dx, -dy, -dz, bx, by, bz) + 0.0
    z = tl.maximum(dot3(-dx, -dy, -dz, fx, fy, fz), 0.0)
    bands = k * 1.0
    top = 2.0 * bands - 1.0
    angle = _atan2(y.to(tl.float64), x.to(tl.float64)).to(tl.float32)
    iz = tl.minimum(tl.maximum(tl.floor((z + 1.0) * bands), 0.0), top)
    ip = tl.minimum(tl.maximum(tl.floor(tl.div_rn((angle + _PI32) * bands, _PI32)), 0.0), top)
    front = ((iz - bands) * (2.0 * bands) + ip).to(tl.int64)
    node = _descend(face, ha, hb, offset_ptr, child0_ptr, compact_ptr, depth, is_face)
    light = live & (index >= num_faces)
    which = tl.minimum(tl.maximum(index - num_faces, 0), tl.maximum(num_lights - 1, 0))
    found = node > 0
    if SMOOTH:   # the 4 corners, in the order (0, 0), (0, 1), (1, 0), (1, 1)
        level = tl.load(level_ptr + node - 1, mask=found, other=0)
        near = is_face & found
        w0, n0 = _corner(face, ha, hb, level, offset_ptr, child0_ptr, compact_ptr, depth, near,
                         0, 0)
        w1, n1 = _corner(face, ha, hb, level, offset_ptr, child0_ptr, compact_ptr, depth, near,
                         0, 1)
        w2, n2 = _corner(face, ha, hb, level, offset_ptr, child0_ptr, compact_ptr, depth, near,
                         1, 0)
        w3, n3 = _corner(face, ha, hb, level, offset_ptr, child0_ptr, compact_ptr, depth, near,
                         1, 1)
    for c in tl.static_range(3):
        channel = c * s_channel
        if SMOOTH:   # one running total, as the eager code sums
            value = w0 * _lookup(n0, front, compact_ptr, exitant_ptr, s_patch, s_bin, channel)
            value = value + w1 * _lookup(n1, front, compact_ptr, exitant_ptr, s_patch, s_bin,
                                         channel)
            value = value + w2 * _lookup(n2, front, compact_ptr, exitant_ptr, s_patch, s_bin,
                                         channel)
            value = value + w3 * _lookup(n3, front, compact_ptr, exitant_ptr, s_patch, s_bin,
                                         channel)
            value = tl.where(found, value, 0.0)
        else:
            value = _lookup(node, front, compact_ptr, exitant_ptr, s_patch, s_bin, channel)
        shown = tl.load(light_radiance_ptr + which * 3 + c, mask=light, other=0.0)
        tl.store(out_ptr + i * 3 + c, tl.where(light, shown, value), mask=live)
