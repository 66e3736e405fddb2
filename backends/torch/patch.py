"""Patch geometry several stages share: the dot product (of rows, ``dot``, or of components,
``dot3``), the front bin of a direction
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
    """Row-wise dot product over the last axis of two (..., 3) tensors or NumPy arrays of
    one dtype (broadcast).

    One contiguous product, then the sum of its three strided columns in the order
    ``(x + y) + z``: on the CPU 2.5 times faster than three strided products, same values.
    The host's float64 tables use it too: NumPy's ``einsum`` sums three terms in an order
    that depends on the machine's vector units (``(x + z) + y`` on an AVX2 CPU), which a
    device posing the same tables could not follow."""
    product = a * b
    return product[..., 0] + product[..., 1] + product[..., 2]


def dot3(a: Vec, b: Vec) -> torch.Tensor:
    """``dot`` of two vectors given by their components (``Vec``, any one shape): the three
    products, then ``(x + y) + z``, the same values."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def front_bin(direction: torch.Tensor, tangent: torch.Tensor, bitangent: torch.Tensor,
              normal: torch.Tensor, k: int, sign: torch.Tensor | None = None) -> torch.Tensor:
    """Front bin fb in [0, n/2) of unit directions in the frames (t, b, n).

    Args:
        direction, tangent, bitangent, normal: (N, 3), one float dtype.
        k: bands of z per hemisphere.
        sign: (N,) +1 or -1 of that dtype, the bin of ``sign * direction`` (the same values as
            negating the direction first, without an (N, 3) pass); None for +1.
    Returns:
        (N,) int64; z is clamped to >= 0 first (ALGORITHM.md 3).
    """
    x, y, z = (dot(direction, axis) for axis in (tangent, bitangent, normal))
    if sign is not None:
        x, y, z = x * sign, y * sign, z * sign
    # + 0.0 turns an exact -0 into +0, as the reference's sums do, so atan2 of an exact axis
    # direction picks the same sector.
    x, y, z = x + 0.0, y + 0.0, z.clamp(min=0.0)
    iz = torch.floor((z + 1.0) * k).clamp(0, 2 * k - 1).to(INDEX)
    ip = torch.floor((torch.atan2(y, x) + math.pi) * k / math.pi).clamp(0, 2 * k - 1).to(INDEX)
    return (iz - k) * (2 * k) + ip


def _combine(cu: tuple[float, ...], cv: tuple[float, ...], du: Vec, dv: Vec) -> Vec:
    """``cu_k du + cv_k dv`` for k = 0..3: (4, N) per component (corner-major, so that every
    elementwise pass runs over N contiguous values)."""
    a = constant(cu, du[0].dtype, du[0].device).unsqueeze(1)
    b = constant(cv, du[0].dtype, du[0].device).unsqueeze(1)
    return tuple(a * u + b * v for u, v in zip(du, dv))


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


def _vertices(d: Vec, polygon: Vec, closing: Vec) -> Vec:
    """``d + v`` in LAMBERT_SUM_DTYPE for the (4, N) ``polygon`` vertices and the (N,)
    ``closing`` one, as (5, N) per component: every float32 vertex is widened once."""
    return tuple(x.to(LAMBERT_SUM_DTYPE) + torch.cat([p, c.unsqueeze(0)]).to(LAMBERT_SUM_DTYPE)
                 for x, p, c in zip(d, polygon, closing))


def form_factor(d: Vec, du: Vec, dv: Vec) -> torch.Tensor:
    """F of the sender quad ``d + a du + b dv`` (a, b in [-1, 1]) clipped to z >= 0.

    The clipped polygon of a convex quad has the 4 edges (start_k, end_k) of the quad's edges
    that keep a corner inside (cut where they leave or enter), plus one closing edge from the
    exit cut to the entry cut: the Sutherland-Hodgman polygon without its compaction. Vertices
    stay relative to the sender centre until the edge terms, which take every vertex once to
    LAMBERT_SUM_DTYPE, so the polygon closes exactly there. The 5 edges are rows of (5, N)
    tensors, so each pass of the edge terms covers all of them.

    Args:
        d: sender centre relative to the receiver centre, (N,) float32 per component.
        du, dv: half the sender's side vectors, (N,) float32 per component.
    Returns:
        (N,) float32 ``|sum gamma n . normalize(R_i x R_i+1)| / (2 pi)``; 0 where no corner lies
        in front.
    """
    corner = _combine(CORNER_U, CORNER_V, du, dv)
    # The next corner is the rolled corner: bit for bit the same values, so that the clipped
    # polygon closes exactly.
    following = tuple(torch.roll(c, -1, 0) for c in corner)
    edge = _combine(EDGE_U, EDGE_V, du, dv)
    h = d[2] + corner[2]
    h_next = torch.roll(h, -1, 0)
    inside = h >= 0.0
    inside_next = torch.roll(inside, -1, 0)
    t = torch.where(inside != inside_next, h / (h - h_next), 0.0)
    cut = tuple(c + t * e for c, e in zip(corner, edge))
    leaving, entering = inside & ~inside_next, ~inside & inside_next
    exit_cut = tuple(torch.where(leaving, c, 0.0).sum(dim=0) for c in cut)
    entry_cut = tuple(torch.where(entering, c, 0.0).sum(dim=0) for c in cut)
    a = _vertices(d, _where(inside, corner, cut), exit_cut)
    b = _vertices(d, _where(inside_next, following, cut), entry_cut)
    kept = torch.cat([inside | inside_next, leaving.any(dim=0, keepdim=True)])
    total = torch.where(kept, edge_term(a, b), 0.0).sum(dim=0)
    return (total.abs() / (2.0 * math.pi)).to(d[0].dtype)


def _unclipped_form_factor(d: Vec, corner: Vec) -> torch.Tensor:
    """``form_factor`` of quads whose 4 corners (``corner``: (4, N) per component, relative to
    ``d``) all lie in front: its 4 quad edges alone, the same operations on the same values."""
    start = tuple(x.to(LAMBERT_SUM_DTYPE) + c.to(LAMBERT_SUM_DTYPE) for x, c in zip(d, corner))
    end = tuple(torch.roll(c, -1, 0) for c in start)
    total = edge_term(start, end).sum(dim=0)
    return (total.abs() / (2.0 * math.pi)).to(d[0].dtype)


def split_form_factor(d: Vec, du: Vec, dv: Vec) -> torch.Tensor:
    """``form_factor`` for the CPU: every quad by its 4 edges, then the quads with a corner
    behind the receiver (about 1 % on the box) again through the clipping form, picked by
    ``nonzero`` (a host read on CUDA, none on the CPU). Same arguments, same values."""
    corner = _combine(CORNER_U, CORNER_V, du, dv)
    factor = _unclipped_form_factor(d, corner)
    clipped = torch.nonzero(((d[2] + corner[2]) < 0.0).any(dim=0)).squeeze(1)
    if clipped.shape[0]:
        pick = tuple(tuple(torch.index_select(x, 0, clipped) for x in v) for v in (d, du, dv))
        factor.index_copy_(0, clipped, form_factor(*pick))
    return factor
