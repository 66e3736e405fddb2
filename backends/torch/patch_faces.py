"""Patch geometry of a link's two faces, made per link from the faces' (F, 3) rows: the
oracle's plane tolerance and corner spreads, and recode's sender half sides in the receiver's
frame. Nothing is kept per face pair (ALGORITHM.md 4 takes the tolerance per pair of faces;
Warp and OpenCL make it per link too), so memory follows the links, not F^2.

The eager code works on components (``patch.Vec``: one contiguous (M,) tensor a component) in
blocks of links on the CPU: there a gather costs per row whatever its width (about 30 us per
8192 rows of 1 to 16 float32 on one thread, against 8 us for a 1-D table) and an operation on
a strided column several times what it costs on a contiguous one, so every face column a block
reads comes from one ``index_select`` of a component-major table made per call (O(F)). Each
value is the float32 operation of its Triton twin in ``kernels.refine`` and ``kernels.recode``
(named where it is defined), in the same order, so the two give the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from backends.torch.patch import Vec, dot3
from backends.torch.scene import FaceTable, TorchScene, gather
from framework.toolkit import EPS_RELATIVE_TO_DIAGONAL

CPU_BLOCK = 1 << 15   # links per block on the CPU: 1.4 times faster than 8192 on the room


def blocks(count: int, device: torch.device, size: int | None = None) -> list[slice]:
    """The blocks of ``count`` links the eager code takes at a time: ``size`` (default
    CPU_BLOCK) links on the CPU (their temporaries stay in cache), else one."""
    step = (size or CPU_BLOCK) if device.type == "cpu" else max(count, 1)
    return [slice(lo, lo + step) for lo in range(0, count, step)]


def columns(*tables: torch.Tensor) -> torch.Tensor:
    """(C, F): the (F, 3) and (F,) face ``tables`` one component a row, in order, so that one
    ``index_select`` on dim 1 gathers every component of a block's faces as contiguous rows."""
    return torch.cat([t.reshape(t.shape[0], -1) for t in tables], dim=1).T.contiguous()


def pair_eps(box_min_s: Vec, box_max_s: Vec, box_min_r: Vec, box_max_r: Vec) -> torch.Tensor:
    """The oracle's plane tolerance per link, (M,) float32: EPS_RELATIVE_TO_DIAGONAL times the
    diagonal of the bounding box of both faces (ALGORITHM.md 4, ``FaceArrays.pair_eps``),
    ``sqrt((x^2 + y^2) + z^2)``. Its Triton twin: ``kernels.refine.pair_eps``."""
    diagonal = tuple(torch.maximum(hs, hr) - torch.minimum(ls, lr)
                     for ls, hs, lr, hr in zip(box_min_s, box_max_s, box_min_r, box_max_r))
    return EPS_RELATIVE_TO_DIAGONAL * dot3(diagonal, diagonal).sqrt()


def corner_spread(normal: Vec, u: Vec, v: Vec) -> torch.Tensor:
    """``|n . u| + |n . v|`` per link, (M,) float32: the highest corner of a patch of half size
    h and centre c on the face (u, v) lies ``h (|n . u| + |n . v|)`` above ``n . c`` (exact for
    the parallelogram's corners). Its Triton twin: ``kernels.refine.corner_spread``."""
    return dot3(normal, u).abs() + dot3(normal, v).abs()


ORACLE_TABLES = ("normal", "u", "v", "box_min", "box_max", "plane")


@dataclass(frozen=True)
class LinkEnd:
    """One end of M links, (M,) float32 per component.

    Attributes:
        normal, u, v, box_min, box_max: its face's rows.
        plane: its face's plane offset.
        centre: its patch's centre.
        half: its patch's half size in face parameters.
    """

    normal: Vec
    u: Vec
    v: Vec
    box_min: Vec
    box_max: Vec
    plane: torch.Tensor
    centre: Vec
    half: torch.Tensor

    @classmethod
    def of(cls, scene: TorchScene, face_columns: torch.Tensor, node: torch.Tensor) -> LinkEnd:
        """The ends at the TREE nodes ``node`` ((M,) int64); ``face_columns``:
        ``oracle_columns(scene.faces)``."""
        nodes = scene.nodes
        face = torch.index_select(face_columns, 1, gather(nodes.face, node))
        rows = [tuple(face[k:k + 3]) for k in range(0, 15, 3)]
        return cls(*rows, face[15], tuple(gather(nodes.centre, node).unbind(1)),
                   gather(nodes.half, node))


def oracle_columns(faces: FaceTable) -> torch.Tensor:
    """(16, F) float32: the face tables ``LinkEnd`` reads (ORACLE_TABLES), one component a
    row."""
    return columns(*(getattr(faces, name) for name in ORACLE_TABLES))


def culled(method: str, s: LinkEnd, r: LinkEnd) -> torch.Tensor:
    """Oracle steps 1-2, (M,) bool: links s -> r whose sender's highest corner is on or below
    the receiver's plane, or whose receiver is in (AR, ``|h|``) or behind (IV) the sender's,
    against each link's tolerance. ``kernels.refine.oracle_kernel`` makes the same tests."""
    eps = pair_eps(s.box_min, s.box_max, r.box_min, r.box_max)
    h_s_max = dot3(r.normal, s.centre) - r.plane + s.half * corner_spread(r.normal, s.u, s.v)
    h_r_mid = dot3(s.normal, r.centre) - s.plane
    h_r_spread = r.half * corner_spread(s.normal, r.u, r.v)
    cull = h_s_max <= eps
    if method == "ar":
        return cull | (h_r_mid.abs() + h_r_spread <= eps)
    return cull | (h_r_mid + h_r_spread <= eps)


def sides_columns(faces: FaceTable) -> tuple[torch.Tensor, torch.Tensor]:
    """(6, F) the faces' sides u, v and (9, F) their frames t, b, n, float32, one component a
    row (``half_sides``)."""
    return columns(faces.u, faces.v), columns(faces.tangent, faces.bitangent, faces.normal)


def half_sides(scene: TorchScene, tables: tuple[torch.Tensor, torch.Tensor],
               sender: torch.Tensor, fs: torch.Tensor, fr: torch.Tensor) -> tuple[Vec, Vec]:
    """The sender's half side vectors ``h u_s``, ``h v_s`` in the receiver's frame (t_r, b_r,
    n_r), (M,) float32 per component, one dot product a component times h (a power of two:
    exact); sender, fs, fr (M,) int64, ``tables`` from ``sides_columns``. Its Triton twin:
    ``kernels.recode._sender_sides``."""
    sides, frames = (torch.index_select(t, 1, face) for t, face in zip(tables, (fs, fr)))
    half = gather(scene.nodes.half, sender)
    axes = [tuple(frames[k:k + 3]) for k in range(0, 9, 3)]
    return tuple(tuple(dot3(tuple(sides[k:k + 3]), axis) * half for axis in axes)
                 for k in (0, 3))
