"""Bin encoding in torch (ALGORITHM.md section 4): bin search, recode links (form factor of the
clipped sender polygon, ``patch.form_factor``), and the host copy of recoded links.

On CUDA, where ``kernels.enabled``, bin search and recode are one Triton kernel
(``kernels.recode.bin_search_recode_kernel``): ``bin_search`` defers its work to
``recode_links`` (``DeferredBins``), so the front bins never go through memory and the stage
timings put the whole of it in recode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from backends.torch import kernels, patch_faces
from backends.torch.kernels.recode import bin_search_recode_kernel
from backends.torch.patch import Vec, dot, form_factor, front_bin, split_form_factor
from backends.torch.scene import (FLOAT, GEOMETRY, INDEX, Links, Recoded, TorchScene, Tree, gather,
                                  host_array)
from framework.toolkit import ANTIRADIANCE, RADIANCE, RecodedLinks

CPU_BLOCK = 1 << 13      # links per form-factor block on the CPU: its temporaries stay in L2
RECODED_DTYPES = (INDEX, INDEX, torch.int8, FLOAT, FLOAT, FLOAT, INDEX)   # of Recoded.COLUMNS


@dataclass(frozen=True)
class Bins:
    """Bin search output per final link, NL links (the eager code).

    Attributes:
        sender_bin, receiver_bin: (NL,) int64 fb_s, fb_r.
        kind: (NL,) int8 RADIANCE or ANTIRADIANCE.
        sender_face, receiver_face: (NL,) int64, kept for recode.
        dist2: (NL,) GEOMETRY ``|d|^2`` of ``d = c_s - c_r``, kept for recode (distances).
        local_offset: ``d`` in the receiver's frame (t_r, b_r, n_r), (NL,) float32 per
            component, kept for recode's form factor.
    """

    sender_bin: torch.Tensor
    receiver_bin: torch.Tensor
    kind: torch.Tensor
    sender_face: torch.Tensor
    receiver_face: torch.Tensor
    dist2: torch.Tensor
    local_offset: Vec


@dataclass(frozen=True)
class DeferredBins:
    """Bin search left to ``recode_links``, which runs it with recode in one Triton kernel
    (CUDA, ``kernels.enabled``).

    Attributes:
        count: 0-dim int64 on the device, the real links of a planned launch (the kernel
            reads none past it and gives those slots the record of no link), or None: every
            link is real.
    """

    count: torch.Tensor | None = None


def _offset(scene: TorchScene, links: Links) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Faces of sender and receiver ((NL,) int64 each) and ``d = c_s - c_r`` ((NL, 3)
    GEOMETRY)."""
    nodes = scene.nodes
    s, r = links.sender, links.receiver
    d = gather(nodes.centre64, s) - gather(nodes.centre64, r)
    return gather(nodes.face, s), gather(nodes.face, r), d


def _towards_receiver(scene: TorchScene, fr: torch.Tensor, d: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor, tuple, torch.Tensor]:
    """``|d|^2`` ((NL,) GEOMETRY), ``w^ = d / |d|`` ((NL, 3) GEOMETRY), the receiver's frame
    ((NL, 3) float32 each, the form factor's) and the receiver's front bin of ``w^`` ((NL,)
    int64), for receiver faces ``fr`` ((NL,) int64) and offsets ``d`` ((NL, 3) GEOMETRY). The
    bin is searched in GEOMETRY from the float64 frame, as the reference does: a float32 search
    put 119 of the building floor's 5.4 M IV links in a neighbouring bin."""
    faces = scene.faces
    dist2 = dot(d, d)
    w_hat = d / dist2.sqrt().unsqueeze(1)
    frame_r = (gather(faces.tangent, fr), gather(faces.bitangent, fr), gather(faces.normal, fr))
    frame64 = (gather(faces.tangent64, fr), gather(faces.bitangent64, fr),
               gather(faces.normal64, fr))
    return dist2, w_hat, frame_r, front_bin(w_hat, *frame64, scene.geometry.bins.k)


def receiver_bins(scene: TorchScene, links: Links) -> tuple[torch.Tensor, torch.Tensor]:
    """The part of ``bin_search`` an IV reduction needs, in tensor ops: each link's receiver
    front bin ((NL,) int64) and ``|d|`` rounded to float32 ((NL,) float32), the values
    ``bin_search`` and ``recode_links`` give it."""
    _, fr, d = _offset(scene, links)
    dist2, _, _, fb_r = _towards_receiver(scene, fr, d)
    return fb_r, dist2.sqrt().to(FLOAT)


def bin_search(scene: TorchScene, links: Links,
               count: torch.Tensor | None = None) -> Bins | DeferredBins:
    """Per final link the receiver's front bin of ``w^``, the sender's front bin of ``-w^``
    (RADIANCE) or ``+w^`` (ANTIRADIANCE), and the kind: ``d``, ``|d|`` and the kind in
    GEOMETRY, the bins searched in GEOMETRY from the float64 frames (``_towards_receiver``).

    Args:
        links: NL final links.
        count: 0-dim int64 on the device, the real links (a planned launch), or None. The
            eager code computes every slot (a plan's padding holds real links).
    Returns:
        Bins, or DeferredBins where ``kernels.enabled`` (``recode_links`` does the work).
    """
    if kernels.enabled(scene.device):
        return DeferredBins(count)
    faces, k = scene.faces, scene.geometry.bins.k
    fs, fr, d = _offset(scene, links)
    dist2, w_hat, frame_r, fb_r = _towards_receiver(scene, fr, d)
    if scene.method == "iv":
        radiance = torch.ones(fs.shape, dtype=torch.bool, device=scene.device)
    else:
        radiance = dot(gather(faces.normal64, fs), d) < 0.0   # n_s . (-d) > 0
    kind = torch.where(radiance, RADIANCE, ANTIRADIANCE).to(torch.int8)
    towards = torch.where(radiance, -1.0, 1.0).to(GEOMETRY)   # -w^ or +w^
    fb_s = front_bin(w_hat, gather(faces.tangent64, fs), gather(faces.bitangent64, fs),
                     gather(faces.normal64, fs), k, towards)
    offset = d.to(FLOAT)
    return Bins(sender_bin=fb_s, receiver_bin=fb_r, kind=kind, sender_face=fs, receiver_face=fr,
                dist2=dist2, local_offset=tuple(dot(offset, axis) for axis in frame_r))


def _form_factors(scene: TorchScene, links: Links, bins: Bins) -> torch.Tensor:
    """F of every final link, (NL,) float32. On the CPU in blocks of CPU_BLOCK links, so that
    the form factor's (4, block) temporaries stay in cache (1.7x faster than one pass), each
    by ``split_form_factor`` (1.7x faster again, the same values); elsewhere in one pass of
    ``form_factor``, which reads nothing to the host."""
    count = bins.dist2.shape[0]
    factor = torch.empty(count, dtype=FLOAT, device=scene.device)
    factor_of = split_form_factor if scene.device.type == "cpu" else form_factor
    tables = patch_faces.sides_columns(scene.faces)
    for part in patch_faces.blocks(count, scene.device, CPU_BLOCK):
        du, dv = patch_faces.half_sides(scene, tables, links.sender[part],
                                       bins.sender_face[part], bins.receiver_face[part])
        factor[part] = factor_of(tuple(x[part] for x in bins.local_offset), du, dv)
    return factor


def recode_links(scene: TorchScene, tree: Tree, links: Links,
                 bins: Bins | DeferredBins) -> Recoded:
    """Bins of the compact tree, form-factor weight (``patch.form_factor``) and distance of
    every final link; with DeferredBins, bin search and recode by one Triton kernel."""
    if isinstance(bins, DeferredBins):
        return _recoded_by_kernel(scene, tree, links, bins.count)
    half_bins = scene.front_bins
    s_idx, r_idx = gather(tree.compact, links.sender), gather(tree.compact, links.receiver)
    factor = _form_factors(scene, links, bins)
    ratio = math.pi * factor / gather(scene.cosine_weight, bins.receiver_bin)
    weight = ratio if scene.method == "ar" else ratio.clamp(min=1.0)
    return Recoded(src=s_idx * half_bins + bins.sender_bin,
                   dst=r_idx * half_bins + bins.receiver_bin, kind=bins.kind, weight=weight,
                   dist=bins.dist2.sqrt().to(FLOAT), dist2=bins.dist2.to(FLOAT), sender=s_idx)


def recode_indexed(scene: TorchScene, tree: Tree, links: Links, index: torch.Tensor,
                   count: torch.Tensor) -> Recoded:
    """Bin search and recode of the links ``index`` ((M,) int64 into ``links``) of which the
    first ``count`` (0-dim int64) are real: (M,) per column. Where ``kernels.enabled`` one
    Triton kernel that reads each link through the index (slots past ``count`` get the record
    of no link, as ``DeferredBins``), else the eager stages on the gathered links."""
    if kernels.enabled(scene.device):
        return _recoded_by_kernel(scene, tree, links, count, index)
    chosen = Links.of(gather(links.sender, index), gather(links.receiver, index))
    return recode_links(scene, tree, chosen, bin_search(scene, chosen, count))


def _recoded_by_kernel(scene: TorchScene, tree: Tree, links: Links, count: torch.Tensor | None,
                       index: torch.Tensor | None = None) -> Recoded:
    """``recode_links`` of ``bin_search`` by ``kernels.recode.bin_search_recode_kernel``, one
    launch over the NL links (CUDA; the interpreter on the CPU), or over the links ``index``
    ((M,) int64) where given; ``count`` as DeferredBins'."""
    nodes, faces, device = scene.nodes, scene.faces, scene.device
    sender, receiver = links.sender, links.receiver
    n = sender.shape[0] if index is None else index.shape[0]
    out = Recoded(**{name: torch.empty(n, dtype=dtype, device=device)
                     for name, dtype in zip(Recoded.COLUMNS, RECODED_DTYPES)})
    kernels.launch(bin_search_recode_kernel, n, sender, receiver,
                   sender if count is None else count, sender if index is None else index, n,
                   nodes.face, nodes.centre64, nodes.half, tree.compact, faces.normal64,
                   faces.tangent64, faces.bitangent64, faces.tangent, faces.bitangent,
                   faces.normal, faces.u, faces.v, scene.cosine_weight, scene.geometry.bins.k,
                   scene.front_bins, out.src, out.dst, out.kind, out.weight, out.dist, out.dist2,
                   out.sender, IV=scene.method == "iv", HAS_COUNT=count is not None,
                   INDEXED=index is not None)
    return out


def recoded_to_host(recoded: Recoded) -> RecodedLinks:
    """src, dst (int64), kind (int8), weight and dist (float64) as (NL,) host arrays."""
    return RecodedLinks(host_array(recoded.src, np.int64), host_array(recoded.dst, np.int64),
                        host_array(recoded.kind, np.int8), host_array(recoded.weight, np.float64),
                        host_array(recoded.dist, np.float64))
