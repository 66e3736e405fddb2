"""Bin encoding in torch (ALGORITHM.md section 4): bin search, recode links (form factor of the
clipped sender polygon, ``patch.form_factor``), and the host copy of recoded links."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import torch

from backends.torch.patch import Vec, dot, form_factor, front_bin
from backends.torch.scene import Links, Recoded, TorchScene, Tree, gather, host_array
from framework.core.outputs import ANTIRADIANCE, RADIANCE, RecodedLinks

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
    ``factor_of`` is ``patch.form_factor`` or a compiled twin (the fast path)."""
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


def recoded_to_host(recoded: Recoded) -> RecodedLinks:
    """src, dst (int64), kind (int8), weight and dist (float64) as (NL,) host arrays."""
    return RecodedLinks(host_array(recoded.src, np.int64), host_array(recoded.dst, np.int64),
                        host_array(recoded.kind, np.int8), host_array(recoded.weight, np.float64),
                        host_array(recoded.dist, np.float64))
