"""Per-face arrays, the perfect tree and the bin tables that every backend uploads.

These are computed once on the host (float64 NumPy) from a Scene and a LinkConfig; a backend
converts them to its own arrays. Patch-level formulas (corners, oracle, bins of a direction) are
the backends' own work; the reference backend defines them.

The oracle's plane tolerance is taken per link from the bounding box of its two root faces
(``FaceArrays.pair_eps``), so geometry far from a link cannot change it; a scene whose scales
differ by more than ``SCALE_RATIO_LIMIT`` raises a ``ScaleWarning`` when its geometry is built.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from framework.core.config import SPLIT_RELATIVE_TOLERANCE, LinkConfig
from framework.core.errors import ScaleWarning
from framework.core.scene import Scene

EPS_RELATIVE_TO_DIAGONAL = 1e-5
#: Ratio of sizes (largest face or the whole scene over the smallest face) beyond which a scene
#: is warned about: float32 coordinates resolve a face of 1e-4 of the scene to about 1e-3 of
#: its size.
SCALE_RATIO_LIMIT = 1e4
# Warnings already shown, by message (``warnings.warn_explicit``'s registry): a sweep builds the
# geometry of one scene many times.
_SHOWN_WARNINGS: dict = {}


@dataclass(frozen=True)
class FaceArrays:
    """The faces of a scene as arrays, all float64 on the host, F faces.

    Attributes:
        origin, u, v: (F, 3) parallelogram ``origin + a u + b v``.
        normal, tangent, bitangent: (F, 3) local frame ``n = normalize(u x v)``,
            ``t = normalize(u)``, ``b = n x t``.
        area: (F,) ``|u x v|`` in m^2.
        albedo, emission: (F, 3) linear RGB.
        box_min, box_max: (F, 3) the axis-aligned bounding box of each face's four corners (m);
            the oracle's tolerance of a link is ``pair_eps`` of its two root faces.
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
    box_min: np.ndarray
    box_max: np.ndarray

    @property
    def count(self) -> int:
        return int(self.area.shape[0])

    @property
    def size(self) -> np.ndarray:
        """(F,) float64 diagonal of each face's bounding box (m)."""
        return np.linalg.norm(self.box_max - self.box_min, axis=-1)

    def pair_eps(self, sender_face: np.ndarray, receiver_face: np.ndarray) -> np.ndarray:
        """The oracle's plane tolerance of links between the given faces (ALGORITHM.md 4):
        ``1e-5 |diagonal of the bounding box of the two faces|``.

        Args:
            sender_face, receiver_face: face indices (int, any equal shapes S).
        Returns:
            float64 array of shape S (m).
        """
        low = np.minimum(self.box_min[sender_face], self.box_min[receiver_face])
        high = np.maximum(self.box_max[sender_face], self.box_max[receiver_face])
        return EPS_RELATIVE_TO_DIAGONAL * np.linalg.norm(high - low, axis=-1)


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


#: Direct light samples each area light on a grid of this many sample centres per side.
SAMPLES_PER_SIDE = 4


def light_samples(lights: LightArrays) -> tuple[np.ndarray, ...]:
    """The ``SAMPLES_PER_SIDE`` x ``SAMPLES_PER_SIDE`` sample centres of every light,
    light-major (direct light's samples, ALGORITHM.md).

    Returns:
        (point (S, 3), normal (S, 3), radiance (S, 3), area dA (S,)), float64, S = 16 NLt.
    """
    centre = (np.arange(SAMPLES_PER_SIDE) + 0.5) / SAMPLES_PER_SIDE
    a, b = (g.reshape(-1) for g in np.meshgrid(centre, centre, indexing="ij"))
    point = (lights.origin[:, None] + a[None, :, None] * lights.u[:, None]
             + b[None, :, None] * lights.v[:, None]).reshape(-1, 3)
    per_light = SAMPLES_PER_SIDE ** 2
    return (point, np.repeat(lights.normal, per_light, axis=0),
            np.repeat(lights.radiance, per_light, axis=0),
            np.repeat(lights.area / per_light, per_light))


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
    corners = np.stack([origin, origin + u, origin + v, origin + u + v])     # (4, F, 3)
    return FaceArrays(origin=origin, u=u, v=v, normal=normal, tangent=tangent,
                      bitangent=np.cross(normal, tangent), area=np.linalg.norm(cross, axis=1),
                      albedo=np.array([f.albedo for f in scene.faces], dtype=np.float64),
                      emission=np.array([f.emission for f in scene.faces], dtype=np.float64),
                      box_min=corners.min(axis=0), box_max=corners.max(axis=0))


def scale_warning(scene: Scene, faces: FaceArrays) -> str | None:
    """Why ``scene``'s scales differ too much, naming the two faces, or None.

    Checks the largest face over the smallest, then the whole scene's extent over the smallest
    face (its bounding box diagonal), against SCALE_RATIO_LIMIT.
    """
    size = faces.size
    small, large = int(np.argmin(size)), int(np.argmax(size))
    extent = float(np.linalg.norm(faces.box_max.max(axis=0) - faces.box_min.min(axis=0)))

    def name(index: int) -> str:
        return f"faces[{index}]({scene.faces[index].name})"
    if size[large] > SCALE_RATIO_LIMIT * size[small]:
        other, ratio = f"{name(large)} is {size[large]:.3g} m", size[large] / size[small]
        partner = large
    elif extent > SCALE_RATIO_LIMIT * size[small]:
        centre = 0.5 * (faces.box_min + faces.box_max)
        partner = int(np.argmax(np.linalg.norm(centre - centre[small], axis=-1)))
        other, ratio = f"the scene spans {extent:.3g} m to {name(partner)}", extent / size[small]
    else:
        return None
    low = np.minimum(faces.box_min[small], faces.box_min[partner])
    high = np.maximum(faces.box_max[small], faces.box_max[partner])
    eps = EPS_RELATIVE_TO_DIAGONAL * float(np.linalg.norm(high - low))
    return (f"{name(small)} is {size[small]:.3g} m across but {other} (ratio {ratio:.2g} > "
            f"{SCALE_RATIO_LIMIT:g}): the oracle's plane tolerance of their pair is {eps:.3g} m "
            f"on every backend (1e-5 of the pair's box), and float32 backends resolve the small "
            f"face poorly")


def warn_of_scale(scene: Scene, faces: FaceArrays) -> None:
    """Issues a ScaleWarning (once per message) where ``scale_warning`` finds one.

    Its location is the scene file (``warning.filename`` is ``scene.source``) at line 0, so the
    default display is one line, ``<scene file>:0: ScaleWarning: <message>``, with no source line
    after it.
    """
    message = scale_warning(scene, faces)
    if message is not None:
        warnings.warn_explicit(message, ScaleWarning, filename=scene.source, lineno=0,
                               module="framework.core.geometry", registry=_SHOWN_WARNINGS)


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
    """Everything a backend uploads for one scene and one LinkConfig (float64/int64, host).

    ``build`` warns (ScaleWarning) where the scene's sizes differ by more than SCALE_RATIO_LIMIT.
    """

    scene: Scene
    config: LinkConfig
    faces: FaceArrays
    lights: LightArrays
    tree: PerfectTree
    bins: BinTables

    @classmethod
    def build(cls, scene: Scene, config: LinkConfig) -> "SceneGeometry":
        faces = face_arrays(scene)
        warn_of_scale(scene, faces)
        return cls(scene=scene, config=config, faces=faces, lights=light_arrays(scene),
                   tree=PerfectTree.build(faces.area, config.a_min), bins=BinTables.build(config))

    @property
    def initial_links(self) -> tuple[np.ndarray, np.ndarray]:
        """All ordered pairs of distinct faces as root patches: (sender, receiver) global TREE
        indices, int64 (F (F - 1),) each, sender-major. Made at each call and kept nowhere: the
        flow streams the pairs in chunks (``framework.flow.roots``); this is for checks."""
        count = self.faces.count
        sender, receiver = np.meshgrid(np.arange(count), np.arange(count), indexing="ij")
        keep = sender != receiver
        roots = self.tree.offset[:-1]
        return roots[sender[keep]], roots[receiver[keep]]
