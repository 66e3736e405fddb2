"""Patch geometry several stages share: the row-wise dot product, the front bin of a direction
in a face's frame (ALGORITHM.md 3; bin search and render), and the point-to-polygon form factor
of recode links (ALGORITHM.md 4): Lambert's formula over the sender quad clipped to the
receiver's front half-space, vectorised over links.

Form-factor vectors are tuples of their three components, each a contiguous tensor (structure
of arrays), in the receiver's frame (t_r, b_r, n_r): the clipping height and ``n . (a x b)`` are
then plain z components.
"""

from __future__ import annotations

import math

import torch

from backends.torch.scene import INDEX, constant

Vec = tuple[torch.Tensor, torch.Tensor, torch.Tensor]

# Corners (i, j), (i+1, j), (i+1, j+1), (i, j+1) as multiples of the half-size vectors
# (du, dv) = (h u_s, h v_s) about the centre, and the quad's edges corner k -> k + 1.
CORNER_U = (-1.0, 1.0, 1.0, -1.0)
CORNER_V = (-1.0, -1.0, 1.0, 1.0)
EDGE_U = (2.0, 0.0, -2.0, 0.0)
EDGE_V = (0.0, 2.0, 0.0, -2.0)
# Lambert's sum cancels for a sender sliver just above the receiver's horizon (an edge in the
# horizon against an edge just above it: terms ~0.4 for a sum ~1e-6). With float32 terms the
# weight of such links is off by up to 5 % (1e-6 absolute at n = 64, more at n = 256); the
# clipped vertices stay float32, only the edge terms and their sum use this dtype.
LAMBERT_SUM_DTYPE = torch.float64


def dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise dot product over the last axis of two (..., 3) float32 tensors."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def front_bin(direction: torch.Tensor, tangent: torch.Tensor, bitangent: torch.Tensor,
              normal: torch.Tensor, k: int) -> torch.Tensor:
    """Front bin fb in [0, n/2) of unit directions in the frames (t, b, n).

    Args:
        direction, tangent, bitangent, normal: (N, 3) float32.
        k: bands of z per hemisphere.
    Returns:
        (N,) int64; z is clamped to >= 0 first (ALGORITHM.md 3).
    """
    # + 0.0 turns an exact -0 into +0, as the reference's sums do, so atan2 of an exact axis
    # direction picks the same sector.
    x = dot(direction, tangent) + 0.0
    y = dot(direction, bitangent) + 0.0
    z = dot(direction, normal).clamp(min=0.0)
    iz = torch.floor((z + 1.0) * k).clamp(0, 2 * k - 1).to(INDEX)
    ip = torch.floor((torch.atan2(y, x) + math.pi) * k / math.pi).clamp(0, 2 * k - 1).to(INDEX)
    return (iz - k) * (2 * k) + ip


def _combine(cu: tuple[float, ...], cv: tuple[float, ...], du: Vec, dv: Vec) -> Vec:
    """``cu_k du + cv_k dv`` for k = 0..3: (N, 4) per component."""
    a = constant(cu, du[0].dtype, du[0].device)
    b = constant(cv, du[0].dtype, du[0].device)
    return tuple(u.unsqueeze(1) * a + v.unsqueeze(1) * b for u, v in zip(du, dv))


def _where(mask: torch.Tensor, a: Vec, b: Vec) -> Vec:
    return tuple(torch.where(mask, x, y) for x, y in zip(a, b))


def edge_term(a: Vec, b: Vec) -> torch.Tensor:
    """Lambert's term ``gamma n . normalize(a x b)`` of the edge a -> b seen from the origin,
    n = z (in LAMBERT_SUM_DTYPE, where a x b of two long, nearly parallel vectors is precise).

    Args:
        a, b: components of any one shape, one dtype.
    Returns:
        That shape; 0 for a degenerate edge.
    """
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    length = torch.sqrt(cx * cx + cy * cy + cz * cz)
    term = torch.atan2(length, a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) * cz / length
    return torch.where(length > 0.0, term, 0.0)


def _wide(v: Vec) -> Vec:
    return tuple(x.to(LAMBERT_SUM_DTYPE) for x in v)


def form_factor(d: Vec, du: Vec, dv: Vec) -> torch.Tensor:
    """F of the sender quad ``d + a du + b dv`` (a, b in [-1, 1]) clipped to z >= 0.

    The clipped polygon of a convex quad has the 4 edges (start_k, end_k) of the quad's edges
    that keep a corner inside (cut where they leave or enter), plus one closing edge from the
    exit cut to the entry cut: the Sutherland-Hodgman polygon without its compaction. Vertices
    stay relative to the sender centre until the edge terms, which take every vertex once to
    LAMBERT_SUM_DTYPE, so the polygon closes exactly there.

    Args:
        d: sender centre relative to the receiver centre, (N,) float32 per component.
        du, dv: half the sender's side vectors, (N,) float32 per component.
    Returns:
        (N,) float32 ``|sum gamma n . normalize(R_i x R_i+1)| / (2 pi)``; 0 where no corner lies
        in front.
    """
    corner = _combine(CORNER_U, CORNER_V, du, dv)
    # The next corner from rolled coefficients, bit for bit the same values as ``corner``, so
    # that the clipped polygon closes exactly.
    following = _combine(CORNER_U[1:] + CORNER_U[:1], CORNER_V[1:] + CORNER_V[:1], du, dv)
    edge = _combine(EDGE_U, EDGE_V, du, dv)
    h = d[2].unsqueeze(1) + corner[2]
    h_next = d[2].unsqueeze(1) + following[2]
    inside, inside_next = h >= 0.0, h_next >= 0.0
    t = torch.where(inside != inside_next, h / (h - h_next), 0.0)
    cut = tuple(c + t * e for c, e in zip(corner, edge))
    start = _where(inside, corner, cut)
    end = _where(inside_next, following, cut)
    leaving, entering = inside & ~inside_next, ~inside & inside_next
    exit_cut = tuple(torch.where(leaving, c, 0.0).sum(dim=1) for c in cut)
    entry_cut = tuple(torch.where(entering, c, 0.0).sum(dim=1) for c in cut)
    d_wide = _wide(d)
    a = tuple(x.unsqueeze(1) + s for x, s in zip(d_wide, _wide(start)))
    b = tuple(x.unsqueeze(1) + e for x, e in zip(d_wide, _wide(end)))
    total = torch.where(inside | inside_next, edge_term(a, b), 0.0).sum(dim=1)
    a = tuple(x + s for x, s in zip(d_wide, _wide(exit_cut)))
    b = tuple(x + e for x, e in zip(d_wide, _wide(entry_cut)))
    total = total + torch.where(leaving.any(dim=1), edge_term(a, b), 0.0)
    return (total.abs() / (2.0 * math.pi)).to(d[0].dtype)
