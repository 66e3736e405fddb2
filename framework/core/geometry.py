"""Per-face arrays, the perfect tree and the bin tables that every backend uploads.

These are computed once on the host (float64 NumPy) from a Scene and a LinkConfig; a backend
converts them to its own arrays. Patch-level formulas (corners, oracle, bins of a direction) are
the backends' own work; the reference backend defines them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from framework.core.config import SPLIT_RELATIVE_TOLERANCE, LinkConfig
from framework.core.scene import Scene

EPS_RELATIVE_TO_DIAGONAL = 1e-5


@dataclass(frozen=True)
class FaceArrays:
    """The faces of a scene as arrays, all float64 on the host, F faces.

    Attributes:
        origin, u, v: (F, 3) parallelogram ``origin + a u + b v``.
        normal, tangent, bitangent: (F, 3) local frame ``n = normalize(u x v)``,
            ``t = normalize(u)``, ``b = n x t``.
        area: (F,) ``|u x v|`` in m^2.
        albedo, emission: (F, 3) linear RGB.
        eps: oracle tolerance, 1e-5 times the diagonal of the faces' bounding box (m).
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    bitangent: np.ndarray
    area: np.ndarray
    albedo: np.ndarray
    emission: np.ndarray
    eps: float

    @property
    def count(self) -> int:
        return int(self.area.shape[0])


@dataclass(frozen=True)
class LightArrays:
    """Area lights as arrays (float64, host), ``NLt`` lights: origin, u, v, normal (NLt, 3),
    area (NLt,), radiance (NLt, 3)."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    radiance: np.ndarray

    @property
    def count(self) -> int:
        return int(self.area.shape[0])


def _normalize(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def face_arrays(scene: Scene) -> FaceArrays:
    """Builds FaceArrays (float64, host) from a validated scene."""
    origin = np.array([f.origin for f in scene.faces], dtype=np.float64)
    u = np.array([f.u for f in scene.faces], dtype=np.float64)
    v = np.array([f.v for f in scene.faces], dtype=np.float64)
    cross = np.cross(u, v)
    normal = _normalize(cross)
    tangent = _normalize(u)
    corners = np.concatenate([origin, origin + u, origin + v, origin + u + v])
    diagonal = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
    return FaceArrays(origin=origin, u=u, v=v, normal=normal, tangent=tangent,
                      bitangent=np.cross(normal, tangent), area=np.linalg.norm(cross, axis=1),
                      albedo=np.array([f.albedo for f in scene.faces], dtype=np.float64),
                      emission=np.array([f.emission for f in scene.faces], dtype=np.float64),
                      eps=EPS_RELATIVE_TO_DIAGONAL * diagonal)


def light_arrays(scene: Scene) -> LightArrays:
    """Builds LightArrays (float64, host); zero lights give (0, 3) arrays."""
    def stack(name: str) -> np.ndarray:
        return np.array([getattr(l, name) for l in scene.lights], dtype=np.float64).reshape(-1, 3)
    u, v = stack("u"), stack("v")
    cross = np.cross(u, v)
    area = np.linalg.norm(cross, axis=1)
    normal = cross / np.where(area > 0, area, 1.0)[:, None]
    return LightArrays(origin=stack("origin"), u=u, v=v, normal=normal, area=area,
                       radiance=stack("radiance"))


def max_levels(area: np.ndarray, a_min: float) -> np.ndarray:
    """L_f = min{l : A_f / 4^l < A_min} per face (int64, (F,)); a patch of level l < L_f may be
    split. The comparison carries the spec's relative tolerance of 1e-6 in favour of splitting."""
    threshold = a_min * (1.0 - SPLIT_RELATIVE_TOLERANCE)
    levels = np.zeros(area.shape, dtype=np.int64)
    patch_area = area.copy()
    while np.any(patch_area >= threshold):
        grow = patch_area >= threshold
        levels += grow
        patch_area = np.where(grow, patch_area / 4.0, patch_area)
    return levels


def level_start(level: np.ndarray | int) -> np.ndarray | int:
    """First perfect-tree index of ``level`` within a face: (4^l - 1) / 3."""
    return ((1 << (2 * np.asarray(level, dtype=np.int64))) - 1) // 3


def tree_size(levels: np.ndarray) -> np.ndarray:
    """Nodes of a perfect quadtree with levels 0..L: (4^(L+1) - 1) / 3 (int64)."""
    return level_start(np.asarray(levels, dtype=np.int64) + 1)


@dataclass(frozen=True)
class PerfectTree:
    """The global TREE layout: face f occupies ``[offset[f], offset[f+1])``.

    Attributes:
        levels: (F,) int64 deepest level L_f of each face.
        offset: (F + 1,) int64 first global TREE index of each face; offset[-1] is the size.
    """

    levels: np.ndarray
    offset: np.ndarray

    @classmethod
    def build(cls, area: np.ndarray, a_min: float) -> "PerfectTree":
        levels = max_levels(area, a_min)
        offset = np.concatenate([[0], np.cumsum(tree_size(levels))]).astype(np.int64)
        return cls(levels=levels, offset=offset)

    @property
    def size(self) -> int:
        """Number of nodes of the global TREE."""
        return int(self.offset[-1])

    @property
    def depth(self) -> int:
        """Deepest level over all faces."""
        return int(self.levels.max(initial=0))


@dataclass(frozen=True)
class BinTables:
    """Directional bins of a LinkConfig: n = 4 k^2 over the whole sphere, n/2 front bins.

    Attributes:
        k: bands of z per hemisphere.
        cosine_weight: (n/2,) float64 C_fb, the cosine-weighted solid angle of each front bin;
            they sum to pi.
        omega_bin: 4 pi / n.
    """

    k: int
    cosine_weight: np.ndarray
    omega_bin: float

    @classmethod
    def build(cls, config: LinkConfig) -> "BinTables":
        k = config.k
        band = np.arange(k, dtype=np.float64)
        z0 = band / k
        per_band = (np.pi / k) * ((z0 + 1.0 / k) ** 2 - z0 ** 2) / 2.0
        return cls(k=k, cosine_weight=np.repeat(per_band, 2 * k), omega_bin=config.omega_bin)

    @property
    def front_bins(self) -> int:
        return int(self.cosine_weight.shape[0])


@dataclass(frozen=True)
class SceneGeometry:
    """Everything a backend uploads for one scene and one LinkConfig (float64/int64, host)."""

    scene: Scene
    config: LinkConfig
    faces: FaceArrays
    lights: LightArrays
    tree: PerfectTree
    bins: BinTables

    @classmethod
    def build(cls, scene: Scene, config: LinkConfig) -> "SceneGeometry":
        faces = face_arrays(scene)
        return cls(scene=scene, config=config, faces=faces, lights=light_arrays(scene),
                   tree=PerfectTree.build(faces.area, config.a_min), bins=BinTables.build(config))

    @cached_property
    def initial_links(self) -> tuple[np.ndarray, np.ndarray]:
        """All ordered pairs of distinct faces as root patches: (sender, receiver) global TREE
        indices, int64 (F (F - 1),) each, sender-major."""
        count = self.faces.count
        sender, receiver = np.meshgrid(np.arange(count), np.arange(count), indexing="ij")
        keep = sender != receiver
        roots = self.tree.offset[:-1]
        return roots[sender[keep]], roots[receiver[keep]]
