"""Bin encoding and Implicit Visibility reduction in torch (ALGORITHM.md section 4): bin search,
recode links (form factor of the clipped sender polygon), write minimum, mark longer links,
compact links."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch

from backends.torch.formfactor import Vec, form_factor
from backends.torch.linkgen import Links, Tree, dot
from backends.torch.scene import INDEX, TorchScene, gather
from framework.core.outputs import ANTIRADIANCE, RADIANCE

NO_LINK = torch.iinfo(torch.int64).max
CPU_BLOCK = 1 << 14      # links per form-factor block on the CPU


@dataclass(frozen=True)
class Bins:
    """Bin search output per final link, NL links.

    Attributes:
        sender_bin, receiver_bin: (NL,) int64 fb_s, fb_r.
        kind: (NL,) int8 RADIANCE or ANTIRADIANCE.
        sender_face, receiver_face: (NL,) int64, kept for recode.
        offset: (NL, 3) float32 ``d = c_s - c_r``, kept for recode.
    """

    sender_bin: torch.Tensor
    receiver_bin: torch.Tensor
    kind: torch.Tensor
    sender_face: torch.Tensor
    receiver_face: torch.Tensor
    offset: torch.Tensor


@dataclass(frozen=True)
class Recoded:
    """Recoded links on the scene's device, NL links.

    Attributes:
        src, dst: (NL,) int64 sender and receiver bins.
        kind: (NL,) int8 RADIANCE or ANTIRADIANCE.
        weight, dist: (NL,) float32.
        dist2: (NL,) float32 squared distance, the exact ordering key of the IV reduction.
        sender: (NL,) int64 compact index of the sender (the IV tie rule).
    """

    src: torch.Tensor
    dst: torch.Tensor
    kind: torch.Tensor
    weight: torch.Tensor
    dist: torch.Tensor
    dist2: torch.Tensor
    sender: torch.Tensor

    def take(self, index: torch.Tensor) -> Recoded:
        """The links at ``index`` ((M,) int64)."""
        return Recoded(*(gather(getattr(self, name), index) for name in
                         ("src", "dst", "kind", "weight", "dist", "dist2", "sender")))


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


def _offset(scene: TorchScene, links: Links) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Faces of sender and receiver ((NL,) int64 each) and ``d = c_s - c_r`` ((NL, 3) float32)."""
    nodes = scene.nodes
    s, r = links.sender, links.receiver
    d = gather(nodes.centre, s) - gather(nodes.centre, r)
    return gather(nodes.face, s), gather(nodes.face, r), d


def bin_search(scene: TorchScene, links: Links) -> Bins:
    """Per final link the receiver's front bin of ``w^``, the sender's front bin of ``-w^``
    (RADIANCE) or ``+w^`` (ANTIRADIANCE), and the kind."""
    faces, k = scene.faces, scene.geometry.bins.k
    fs, fr, d = _offset(scene, links)
    w_hat = d / torch.linalg.vector_norm(d, dim=1, keepdim=True)
    frame_r = (gather(faces.tangent, fr), gather(faces.bitangent, fr), gather(faces.normal, fr))
    fb_r = front_bin(w_hat, *frame_r, k)
    n_s = gather(faces.normal, fs)
    if scene.method == "iv":
        radiance = torch.ones(fs.shape, dtype=torch.bool, device=scene.device)
    else:
        radiance = dot(n_s, -d) > 0.0
    kind = torch.where(radiance, RADIANCE, ANTIRADIANCE).to(torch.int8)
    towards = torch.where(radiance.unsqueeze(1), -w_hat, w_hat)
    fb_s = front_bin(towards, gather(faces.tangent, fs), gather(faces.bitangent, fs), n_s, k)
    return Bins(sender_bin=fb_s, receiver_bin=fb_r, kind=kind, sender_face=fs, receiver_face=fr,
                offset=d)


def _in_receiver_frame(scene: TorchScene, sender: torch.Tensor, fs: torch.Tensor,
                       fr: torch.Tensor, d: torch.Tensor) -> tuple[Vec, Vec, Vec]:
    """``d`` ((M, 3) float32) and the sender's half side vectors ``h u_s``, ``h v_s`` in the
    receiver's frame (t_r, b_r, n_r), (M,) float32 per component; sender, fs, fr (M,) int64."""
    faces = scene.faces
    axes = (gather(faces.tangent, fr), gather(faces.bitangent, fr), gather(faces.normal, fr))
    pair = fs * scene.num_faces + fr
    half = gather(scene.nodes.half, sender).unsqueeze(1)
    du, dv = gather(faces.u_in_receiver, pair) * half, gather(faces.v_in_receiver, pair) * half
    return (tuple(dot(d, axis) for axis in axes), tuple(du.unbind(1)), tuple(dv.unbind(1)))


@contextlib.contextmanager
def _calling_thread_only(device: torch.device) -> Iterator[None]:
    """On the CPU, runs the enclosed torch ops on the calling thread (restoring the intra-op
    thread count after): for one block's small tensors, waking the pool costs more than it
    saves, and on a host whose cores are busy each wake-up can wait milliseconds."""
    if device.type != "cpu":
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _form_factors(scene: TorchScene, links: Links, bins: Bins,
                  factor_of: Callable[..., torch.Tensor]) -> torch.Tensor:
    """F of every final link, (NL,) float32; on the CPU in blocks of CPU_BLOCK links on one
    thread, so that the form factor's (block, 4) temporaries stay in cache (1.7x faster than
    one pass)."""
    count = bins.offset.shape[0]
    block = CPU_BLOCK if scene.device.type == "cpu" else max(count, 1)
    factor = torch.empty(count, dtype=bins.offset.dtype, device=scene.device)
    with _calling_thread_only(scene.device):
        for lo in range(0, count, block):
            part = slice(lo, lo + block)
            frame = _in_receiver_frame(scene, links.sender[part], bins.sender_face[part],
                                       bins.receiver_face[part], bins.offset[part])
            factor[part] = factor_of(*frame)
    return factor


def recode_links(scene: TorchScene, tree: Tree, links: Links, bins: Bins,
                 factor_of: Callable[..., torch.Tensor] = form_factor) -> Recoded:
    """Bins of the compact tree, form-factor weight and distance of every final link;
    ``factor_of`` is ``formfactor.form_factor`` or a compiled twin (the fast path)."""
    d = bins.offset
    half_bins = scene.front_bins
    s_idx, r_idx = gather(tree.compact, links.sender), gather(tree.compact, links.receiver)
    factor = _form_factors(scene, links, bins, factor_of)
    ratio = math.pi * factor / gather(scene.cosine_weight, bins.receiver_bin)
    weight = ratio if scene.method == "ar" else ratio.clamp(min=1.0)
    dist2 = dot(d, d)
    return Recoded(src=s_idx * half_bins + bins.sender_bin,
                   dst=r_idx * half_bins + bins.receiver_bin, kind=bins.kind, weight=weight,
                   dist=dist2.sqrt(), dist2=dist2, sender=s_idx)


def _order_key(recoded: Recoded) -> torch.Tensor:
    """(NL,) int64 ``dist2 bits << 32 | sender``: ordered like (dist, sender), since the bits of a
    non-negative float32 order like its value."""
    bits = recoded.dist2.contiguous().view(torch.int32).to(INDEX)
    return (bits << 32) | recoded.sender


def write_minimum(scene: TorchScene, tree: Tree, recoded: Recoded) -> torch.Tensor:
    """Per receiver bin the smallest order key (atomic minimum by scatter_reduce amin).

    Returns:
        (NP * n/2,) int64, NO_LINK where no link arrives.
    """
    minimum = torch.full((tree.num_patches * scene.front_bins,), NO_LINK, dtype=INDEX,
                         device=scene.device)
    return minimum.scatter_reduce_(0, recoded.dst, _order_key(recoded), reduce="amin")


def mark_longer_links(recoded: Recoded, minimum: torch.Tensor) -> torch.Tensor:
    """(NL,) bool: True for the one link kept per receiver bin."""
    return _order_key(recoded) == gather(minimum, recoded.dst)


def compact_links(recoded: Recoded, keep: torch.Tensor) -> Recoded:
    """The kept links (boolean compaction; one host read of their number)."""
    return recoded.take(torch.nonzero(keep).squeeze(1))
