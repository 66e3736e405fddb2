"""The recode form factor as one Triton kernel: ``backends.torch.patch.form_factor`` per link,
the sender's half sides gathered in the kernel (``recode._half_sides``).

The same operations as the eager code, unrolled over the 4 corners: corners, heights and cuts
in float32, the clipped polygon's vertices widened once to float64, Lambert's edge terms and
their sum in float64, the result rounded to float32. The angle of an edge term is
``atan2(|a x b|, a . b)`` by Cephes' arctangent (range reduction and a rational function,
about one float64 rounding), since Triton's interpreter has no libdevice.
"""

from __future__ import annotations

import math

from backends.torch.kernels import triton

if triton is not None:
    import triton.language as tl

    _PI: tl.constexpr = tl.constexpr(math.pi)
    _HALF_PI: tl.constexpr = tl.constexpr(math.pi / 2)
    _QUARTER_PI: tl.constexpr = tl.constexpr(math.pi / 4)
    _TAN_3PI_8: tl.constexpr = tl.constexpr(2.41421356237309504880)
    _MOREBITS: tl.constexpr = tl.constexpr(6.123233995736765886130e-17)
    _P0: tl.constexpr = tl.constexpr(-8.750608600031904122785e-1)
    _P1: tl.constexpr = tl.constexpr(-1.615753718733365076637e1)
    _P2: tl.constexpr = tl.constexpr(-7.500855792314704667340e1)
    _P3: tl.constexpr = tl.constexpr(-1.228866684490136173410e2)
    _P4: tl.constexpr = tl.constexpr(-6.485021904942025371773e1)
    _Q0: tl.constexpr = tl.constexpr(2.485846490142306297962e1)
    _Q1: tl.constexpr = tl.constexpr(1.650270098316988542046e2)
    _Q2: tl.constexpr = tl.constexpr(4.328810604912902668951e2)
    _Q3: tl.constexpr = tl.constexpr(4.853903996359136964868e2)
    _Q4: tl.constexpr = tl.constexpr(1.945506571482613964425e2)

    @triton.jit
    def _atan(x):
        """arctan of float64 x >= 0 (+inf gives pi/2), Cephes' ``atan``."""
        big = x > _TAN_3PI_8
        mid = (x > 0.66) & (x <= _TAN_3PI_8)
        r = tl.where(big, -1.0 / x, tl.where(mid, (x - 1.0) / (x + 1.0), x))
        base = tl.where(big, _HALF_PI, tl.where(mid, _QUARTER_PI, 0.0))
        z = r * r
        p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
        q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
        z = r * (z * p / q) + r
        z = z + tl.where(big, _MOREBITS, tl.where(mid, 0.5 * _MOREBITS, 0.0))
        return base + z

    @triton.jit
    def _atan2(y, x):
        """atan2 of float64 y >= 0 and x: in [0, pi]."""
        angle = _atan(y / tl.abs(x))
        return tl.where(x < 0.0, _PI - angle, angle)

    @triton.jit
    def _edge_term(ax, ay, az, bx, by, bz):
        """Lambert's term ``gamma z . normalize(a x b)`` of the edge a -> b (float64), 0 for a
        degenerate edge (``patch.edge_term``)."""
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        length = tl.sqrt(cx * cx + cy * cy + cz * cz)
        term = _atan2(length, ax * bx + ay * by + az * bz) * cz / length
        return tl.where(length > 0.0, term, 0.0)


def form_factor_kernel(dx_ptr, dy_ptr, dz_ptr, sender_ptr, fs_ptr, fr_ptr, half_ptr, sides_ptr,
                       num_faces, out_ptr, n, BLOCK: tl.constexpr):
    """F of link i (``patch.form_factor``): d (float32 x3), sender node, sender and receiver
    faces (int64), the node half sizes (T,) and ``pair_sides`` (F F, 6) float32; out (n,)."""
    i = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    live = i < n
    dx = tl.load(dx_ptr + i, mask=live, other=0.0)
    dy = tl.load(dy_ptr + i, mask=live, other=0.0)
    dz = tl.load(dz_ptr + i, mask=live, other=1.0)
    s = tl.load(sender_ptr + i, mask=live, other=0)
    pair = (tl.load(fs_ptr + i, mask=live, other=0) * num_faces
            + tl.load(fr_ptr + i, mask=live, other=0)) * 6
    half = tl.load(half_ptr + s, mask=live, other=0.0)
    ux = tl.load(sides_ptr + pair, mask=live, other=0.0) * half
    uy = tl.load(sides_ptr + pair + 1, mask=live, other=0.0) * half
    uz = tl.load(sides_ptr + pair + 2, mask=live, other=0.0) * half
    vx = tl.load(sides_ptr + pair + 3, mask=live, other=0.0) * half
    vy = tl.load(sides_ptr + pair + 4, mask=live, other=0.0) * half
    vz = tl.load(sides_ptr + pair + 5, mask=live, other=0.0) * half
    total = tl.zeros([BLOCK], dtype=tl.float64)
    zero = tl.zeros([BLOCK], dtype=tl.float32)
    exit_x, exit_y, exit_z = zero, zero, zero
    entry_x, entry_y, entry_z = zero, zero, zero
    any_leaving = ~live & live   # all false
    for k in tl.static_range(4):
        # Corner k is cu du + cv dv, the next corner nu du + nv dv, the edge between them
        # eu du + ev dv (``patch.CORNER_U`` .. ``EDGE_V``).
        if k == 0:
            cu, cv, nu, nv, eu, ev = -1.0, -1.0, 1.0, -1.0, 2.0, 0.0
        elif k == 1:
            cu, cv, nu, nv, eu, ev = 1.0, -1.0, 1.0, 1.0, 0.0, 2.0
        elif k == 2:
            cu, cv, nu, nv, eu, ev = 1.0, 1.0, -1.0, 1.0, -2.0, 0.0
        else:
            cu, cv, nu, nv, eu, ev = -1.0, 1.0, -1.0, -1.0, 0.0, -2.0
        cx, cy, cz = cu * ux + cv * vx, cu * uy + cv * vy, cu * uz + cv * vz
        nx, ny, nz = nu * ux + nv * vx, nu * uy + nv * vy, nu * uz + nv * vz
        ex, ey, ez = eu * ux + ev * vx, eu * uy + ev * vy, eu * uz + ev * vz
        h, h_next = dz + cz, dz + nz
        inside, inside_next = h >= 0.0, h_next >= 0.0
        t = tl.where(inside != inside_next, tl.div_rn(h, h - h_next), 0.0)
        cut_x, cut_y, cut_z = cx + t * ex, cy + t * ey, cz + t * ez
        leaving = inside & (h_next < 0.0)
        entering = (h < 0.0) & inside_next
        exit_x += tl.where(leaving, cut_x, 0.0)
        exit_y += tl.where(leaving, cut_y, 0.0)
        exit_z += tl.where(leaving, cut_z, 0.0)
        entry_x += tl.where(entering, cut_x, 0.0)
        entry_y += tl.where(entering, cut_y, 0.0)
        entry_z += tl.where(entering, cut_z, 0.0)
        any_leaving = any_leaving | leaving
        ax = dx.to(tl.float64) + tl.where(inside, cx, cut_x).to(tl.float64)
        ay = dy.to(tl.float64) + tl.where(inside, cy, cut_y).to(tl.float64)
        az = dz.to(tl.float64) + tl.where(inside, cz, cut_z).to(tl.float64)
        bx = dx.to(tl.float64) + tl.where(inside_next, nx, cut_x).to(tl.float64)
        by = dy.to(tl.float64) + tl.where(inside_next, ny, cut_y).to(tl.float64)
        bz = dz.to(tl.float64) + tl.where(inside_next, nz, cut_z).to(tl.float64)
        term = _edge_term(ax, ay, az, bx, by, bz)
        total += tl.where(inside | inside_next, term, 0.0)
    closing = _edge_term(dx.to(tl.float64) + exit_x.to(tl.float64),
                         dy.to(tl.float64) + exit_y.to(tl.float64),
                         dz.to(tl.float64) + exit_z.to(tl.float64),
                         dx.to(tl.float64) + entry_x.to(tl.float64),
                         dy.to(tl.float64) + entry_y.to(tl.float64),
                         dz.to(tl.float64) + entry_z.to(tl.float64))
    total += tl.where(any_leaving, closing, 0.0)
    tl.store(out_ptr + i, (tl.abs(total) / (2.0 * _PI)).to(tl.float32), mask=live)
