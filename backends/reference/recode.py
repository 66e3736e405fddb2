"""Recoding of final links on NumPy (ALGORITHM.md section 4): bin search, form factors.

Both stages work on ``SLICE`` links at a time: each link's result depends on that link alone,
and the float64 working set of a link (its two patches' corners, frames and the form factor's
terms) is about 1.7 kB, 7 GB for the 4 million final links of 3,000 faces at once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from backends.reference.patch import Patches, dot, form_factor, front_bin, patches
from backends.reference.scene import Links, Recoded, ReferenceScene, Tree
from framework.toolkit import ANTIRADIANCE, RADIANCE, RecodedLinks


def _link_patches(scene: ReferenceScene, links: Links) -> tuple[Patches, Patches, np.ndarray]:
    s = patches(scene.geometry.faces, scene.geometry.tree, links.sender)
    r = patches(scene.geometry.faces, scene.geometry.tree, links.receiver)
    d = s.centre - r.centre
    return s, r, d


#: Links recoded at a time (about 450 MB of float64 working set).
SLICE = 1 << 18


def _slices(links: Links) -> Iterator[tuple[slice, Links]]:
    """``links`` in consecutive slices of at most SLICE (one empty slice for no link)."""
    for start in range(0, max(len(links), 1), SLICE):
        part = slice(start, start + SLICE)
        yield part, Links(links.sender[part], links.receiver[part])


def bin_search(scene: ReferenceScene, links: Links) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per final link (fb_s, fb_r int64, kind int8) (ALGORITHM.md 4, Recode links)."""
    parts = [_bin_search(scene, piece) for _, piece in _slices(links)]
    return tuple(np.concatenate(column) for column in zip(*parts))


def _bin_search(scene: ReferenceScene, links: Links) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s, r, d = _link_patches(scene, links)
    w_hat = d / np.linalg.norm(d, axis=1, keepdims=True)
    k = scene.geometry.bins.k
    fb_r = front_bin(w_hat, r.tangent, r.bitangent, r.normal, k)
    radiance = dot(s.normal, -d) > 0.0
    if scene.geometry.config.method == "iv":
        radiance = np.ones_like(radiance)
    kind = np.where(radiance, RADIANCE, ANTIRADIANCE).astype(np.int8)
    sender_direction = np.where(radiance[:, None], -w_hat, w_hat)
    fb_s = front_bin(sender_direction, s.tangent, s.bitangent, s.normal, k)
    return fb_s, fb_r, kind


def recode_links(scene: ReferenceScene, tree: Tree, links: Links,
                 bins: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Recoded:
    """Bins of the compact tree, form factor weight and distance of every final link."""
    parts = [_recode(scene, tree, piece, tuple(column[part] for column in bins))
             for part, piece in _slices(links)]
    return Recoded(**{field.name: np.concatenate([getattr(p, field.name) for p in parts])
                      for field in dataclasses.fields(Recoded)})


def _recode(scene: ReferenceScene, tree: Tree, links: Links,
            bins: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Recoded:
    fb_s, fb_r, kind = bins
    s, r, d = _link_patches(scene, links)
    half = scene.geometry.config.front_bins
    s_idx = tree.compact[links.sender]
    r_idx = tree.compact[links.receiver]
    ratio = np.pi * form_factor(s.corners, r.centre, r.normal) / scene.geometry.bins.cosine_weight[fb_r]
    weight = ratio if scene.geometry.config.method == "ar" else np.maximum(1.0, ratio)
    return Recoded(src=s_idx * half + fb_s, dst=r_idx * half + fb_r, kind=kind, weight=weight,
                   dist=np.linalg.norm(d, axis=1), sender=s_idx)


def recoded_to_host(recoded: Recoded) -> RecodedLinks:
    """Copies of src, dst (int64), kind (int8), weight and dist (float64), (NL,) each."""
    return RecodedLinks(recoded.src.copy(), recoded.dst.copy(), recoded.kind.copy(),
                        recoded.weight.copy(), recoded.dist.copy())
