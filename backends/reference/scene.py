"""The reference's scene and array containers (host NumPy, float64 and int64).

The reference's device is the host, so its uploaded scene only keeps the ``SceneGeometry`` as it
is; every stage function takes that ``ReferenceScene`` as ``scene``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.reference.refine_cull import cull_terms
from backends.reference.patch import patches
from framework.toolkit import SceneGeometry, num_root_pairs, root_pairs


@dataclass(frozen=True)
class Links:
    """A queue or list of links: sender, receiver global TREE indices, (N,) int64."""

    sender: np.ndarray
    receiver: np.ndarray

    def __len__(self) -> int:
        return int(self.sender.shape[0])




@dataclass(frozen=True)
class Tree:
    """Compact tree: per TREE node its compact index (-1 if unused), and per compact patch key,
    level, parent, first child (all int64)."""

    compact: np.ndarray
    key: np.ndarray
    level: np.ndarray
    parent: np.ndarray
    first_child: np.ndarray


@dataclass(frozen=True)
class Recoded:
    """Recoded links (host, float64): src, dst int64, kind int8, weight, dist float64, and the
    sender's compact index (int64, for the IV tie rule)."""

    src: np.ndarray
    dst: np.ndarray
    kind: np.ndarray
    weight: np.ndarray
    dist: np.ndarray
    sender: np.ndarray

    def take(self, keep: np.ndarray) -> "Recoded":
        return Recoded(self.src[keep], self.dst[keep], self.kind[keep], self.weight[keep],
                       self.dist[keep], self.sender[keep])


@dataclass(frozen=True)
class ReferenceScene:
    """The uploaded scene: the host geometry (float64), nothing copied."""

    geometry: SceneGeometry


def upload(geometry: SceneGeometry) -> ReferenceScene:
    """The host geometry as it is."""
    return ReferenceScene(geometry)


def initial_links(scene: ReferenceScene) -> Links:
    """The root links of all ordered pairs of distinct faces that the root oracle does not
    cull (``root_links``), (N,) int64 each, N <= F (F - 1)."""
    count = scene.geometry.faces.count
    return root_links(scene, 0, num_root_pairs(count))


def root_links(scene: ReferenceScene, start: int, count: int) -> Links:
    """The root links of pairs ``start .. start + count - 1`` (``root_pairs``) that pass the
    oracle's two CULL tests (``refine_cull.cull_terms``, the oracle's own code), in pair order,
    (N,) int64 each, N <= count."""
    geometry = scene.geometry
    sender, receiver = root_pairs(geometry.tree.offset, start, count)
    s = patches(geometry.faces, geometry.tree, sender)
    r = patches(geometry.faces, geometry.tree, receiver)
    keep = ~cull_terms(geometry.faces, s, r, geometry.config.method).culled()
    return Links(sender[keep], receiver[keep])
