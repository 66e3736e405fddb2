"""Light on NumPy, float64: direct light (ALGORITHM.md section 6), then transport (section 5):
init, gather, push, local, pull.

Every stage returns a new ``LightState`` and leaves its input untouched, so a test can hold the
state before and after a stage. E_direct at the centre of every compact leaf comes from each area
light sampled on a 4 x 4 grid of sample centres, with two-sided visibility of the segment to each
sample against all faces.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from backends.reference.patch import dot, patches
from backends.reference.scene import Recoded, ReferenceScene, Tree
from framework.toolkit import RADIANCE, LightField, light_samples, ray_parallelogram

SHADOW_OFFSET = 1e-5      # m, along the receiver normal, so a segment never hits its own face
LEAF_CHUNK = 2048         # leaves per block: bounds memory at 16 samples x F faces per leaf


@dataclass(frozen=True)
class LightState:
    """Light per compact patch and front bin (host, float64), NP patches, nb = n/2 front bins.

    Attributes:
        incident: (NP, nb, 3) Lin, RGB incident radiance.
        exitant: (NP, nb, 3) Lout, RGB exitant radiance.
        incident_prev: (NP, nb, 3) AR: Lin of the previous bounce (the antiradiance source);
            None for IV.
        dmin: (NP, nb) IV: distance of the link that wrote each bin (+inf where none); None
            for AR.
    """

    incident: np.ndarray
    exitant: np.ndarray
    incident_prev: np.ndarray | None
    dmin: np.ndarray | None


# ----- direct light (section 6) --------------------------------------------------------------
def segments_blocked(start: np.ndarray, end: np.ndarray, scene: ReferenceScene) -> np.ndarray:
    """Whether each segment ``start -> end`` ((N, 3) float64 each) crosses a face, from either
    side (the segment's open interior, t in (0, 1)). Returns (N,) bool."""
    faces = scene.geometry.faces
    t, a, b = ray_parallelogram(start, end - start, faces.origin, faces.u, faces.v)
    crossing = (t > 0.0) & (t < 1.0) & (a >= 0.0) & (a <= 1.0) & (b >= 0.0) & (b <= 1.0)
    return crossing.any(axis=1)


def _irradiance(scene: ReferenceScene, centre: np.ndarray, normal: np.ndarray,
                samples: tuple[np.ndarray, ...]) -> np.ndarray:
    """E_direct at C receiver points (centre, normal: (C, 3)) from S light samples; (C, 3)."""
    point, light_normal, radiance, area = samples
    offset = point[None] - centre[:, None]                        # (C, S, 3)
    dist2 = dot(offset, offset)
    w = offset / np.sqrt(dist2)[..., None]
    cos_r = np.maximum(0.0, dot(w, normal[:, None]))
    cos_l = np.maximum(0.0, -dot(w, light_normal[None]))
    geometric = cos_r * cos_l / dist2 * area[None]
    lit = geometric > 0.0
    start = np.broadcast_to((centre + SHADOW_OFFSET * normal)[:, None], offset.shape)
    visible = np.zeros(lit.shape, dtype=bool)
    # Only segments that carry light need the visibility test.
    visible[lit] = ~segments_blocked(start[lit], np.broadcast_to(point[None], offset.shape)[lit],
                                     scene)
    return np.einsum("cs,sk->ck", geometric * visible, radiance)


def direct_light(scene: ReferenceScene, tree: Tree) -> np.ndarray:
    """E_direct per compact patch (ALGORITHM.md 6).

    Returns:
        (NP, 3) float64 irradiance in W/m^2 per unit radiance; zero at inner patches and when the
        scene has no lights.
    """
    num = tree.key.shape[0]
    direct = np.zeros((num, 3))
    leaves = np.flatnonzero(tree.first_child < 0)
    if scene.geometry.lights.count == 0 or leaves.size == 0:
        return direct
    samples = light_samples(scene.geometry.lights)
    leaf = patches(scene.geometry.faces, scene.geometry.tree, tree.key[leaves])
    for lo in range(0, leaves.size, LEAF_CHUNK):
        part = slice(lo, lo + LEAF_CHUNK)
        direct[leaves[part]] = _irradiance(scene, leaf.centre[part], leaf.normal[part], samples)
    return direct


# ----- transport (section 5) ------------------------------------------------------------------
def patch_faces(scene: ReferenceScene, tree: Tree) -> np.ndarray:
    """Face of every compact patch, (NP,) int64, from its global TREE key."""
    return np.searchsorted(scene.geometry.tree.offset, tree.key, side="right").astype(np.int64) - 1


def inner_by_level(tree: Tree) -> list[np.ndarray]:
    """Compact indices of the patches with children, one (M_l,) int64 array per level l."""
    inner = np.flatnonzero(tree.first_child >= 0)
    depth = int(tree.level.max(initial=0))
    return [inner[tree.level[inner] == level] for level in range(depth)]


def child_patches(tree: Tree, parents: np.ndarray) -> np.ndarray:
    """(M, 4) int64 compact indices of the 4 children of each parent (siblings contiguous)."""
    return tree.first_child[parents][:, None] + np.arange(4)[None, :]


def pull_mean(tree: Tree, values: np.ndarray) -> np.ndarray:
    """Copy of ``values`` ((NP, ...) float64) where every inner patch holds the mean of its 4
    children, computed from the deepest level up so a parent averages already pulled values."""
    out = values.copy()
    for parents in reversed(inner_by_level(tree)):
        out[parents] = out[child_patches(tree, parents)].mean(axis=1)
    return out


def diffuse(scene: ReferenceScene, face: np.ndarray, irradiance: np.ndarray) -> np.ndarray:
    """Diffuse exitant radiance ``Le + rho E / pi``, (M, 3) float64, of M patches on faces
    ``face`` ((M,) int64) with irradiance E ((M, 3) float64)."""
    return scene.geometry.faces.emission[face] + scene.geometry.faces.albedo[face] * irradiance / np.pi


def init_light(scene: ReferenceScene, tree: Tree, direct: np.ndarray) -> LightState:
    """Start of a frame: Lout at leaves from emission and direct light, pulled to the parents.

    Args:
        direct: (NP, 3) float64 E_direct (zero at inner patches).
    Returns:
        Lin = Lin_prev = 0 (AR), dmin = +inf (IV); Lout (NP, n/2, 3) equal in every bin.
    """
    half = scene.geometry.config.front_bins
    num = tree.key.shape[0]
    # Inner patches get their Lout from the pull; E_direct is zero there anyway.
    leaf_value = diffuse(scene, patch_faces(scene, tree), direct)
    exitant = np.repeat(leaf_value[:, None, :], half, axis=1)
    exitant = pull_mean(tree, exitant)
    zeros = np.zeros((num, half, 3))
    if scene.geometry.config.method == "ar":
        return LightState(incident=zeros, exitant=exitant, incident_prev=zeros.copy(), dmin=None)
    return LightState(incident=zeros, exitant=exitant, incident_prev=None,
                      dmin=np.full((num, half), np.inf))


def gather(scene: ReferenceScene, recoded: Recoded, state: LightState) -> LightState:
    """Moves light over every link into its receiver bin (section 5, step 1).

    AR: ``Lin[dst] = sum w Lout[src]`` over RADIANCE links ``- sum w Lin_prev[src]`` over
    ANTIRADIANCE links (a scatter-add, the atomics of the GPU backends). IV: one link per bin,
    ``Lin[dst] = w Lout[src]`` and ``dmin[dst] = dist``; bins without a link hold 0 and +inf.
    """
    shape = state.incident.shape
    exitant = state.exitant.reshape(-1, 3)
    if scene.geometry.config.method == "iv":
        incident = np.zeros((shape[0] * shape[1], 3))
        dmin = np.full(shape[0] * shape[1], np.inf)
        incident[recoded.dst] = recoded.weight[:, None] * exitant[recoded.src]
        dmin[recoded.dst] = recoded.dist
        return replace(state, incident=incident.reshape(shape), dmin=dmin.reshape(shape[:2]))
    radiance = (recoded.kind == RADIANCE)[:, None]
    previous = state.incident_prev.reshape(-1, 3)
    source = np.where(radiance, exitant[recoded.src], -previous[recoded.src])
    value = recoded.weight[:, None] * source
    num_bins = shape[0] * shape[1]
    incident = np.stack([np.bincount(recoded.dst, weights=value[:, c], minlength=num_bins)
                         for c in range(3)], axis=1)
    return replace(state, incident=incident.reshape(shape))


def push_added(tree: Tree, incident: np.ndarray) -> np.ndarray:
    """AR's push: a copy of ``incident`` ((NP, ...) float64) where every patch holds the sum of
    its own and its ancestors' values, level by level from the roots down."""
    incident = incident.copy()
    for parents in inner_by_level(tree):
        incident[child_patches(tree, parents)] += incident[parents][:, None]
    return incident


def push_nearest(tree: Tree, incident: np.ndarray, dmin: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """IV's push with the consistency rule: copies of ``incident`` ((NP, n/2, 3)) and ``dmin``
    ((NP, n/2)) where a child bin takes the parent's Lin and dmin where the parent's link is
    shorter, from the roots down."""
    incident, dmin = incident.copy(), dmin.copy()
    for parents in inner_by_level(tree):
        kids = child_patches(tree, parents)
        shorter = dmin[parents][:, None] < dmin[kids]
        incident[kids] = np.where(shorter[..., None], incident[parents][:, None], incident[kids])
        dmin[kids] = np.where(shorter, dmin[parents][:, None], dmin[kids])
    return incident, dmin


def push(scene: ReferenceScene, tree: Tree, state: LightState) -> LightState:
    """Incident light from parents to children, level by level from the roots down.

    AR adds the parent's Lin to each child's. IV applies the minimum-distance consistency rule:
    a child bin takes the parent's Lin and dmin where the parent's link is shorter.
    """
    if scene.geometry.config.method == "ar":
        return replace(state, incident=push_added(tree, state.incident))
    incident, dmin = push_nearest(tree, state.incident, state.dmin)
    return replace(state, incident=incident, dmin=dmin)


def local(scene: ReferenceScene, tree: Tree, state: LightState, direct: np.ndarray) -> LightState:
    """At the leaves: ``E = sum_b C_b Lin[leaf, b]``, ``Lout = Le + rho (E_direct + E) / pi`` in
    every bin (diffuse). Inner patches keep their Lout until ``pull``.

    Args:
        direct: (NP, 3) float64 E_direct.
    """
    leaves = np.flatnonzero(tree.first_child < 0)
    cosine = scene.geometry.bins.cosine_weight
    irradiance = np.einsum("pbc,b->pc", state.incident[leaves], cosine) + direct[leaves]
    exitant = state.exitant.copy()
    exitant[leaves] = diffuse(scene, patch_faces(scene, tree)[leaves], irradiance)[:, None]
    return replace(state, exitant=exitant)


def pull(scene: ReferenceScene, tree: Tree, state: LightState) -> LightState:
    """Leaves up: Lout of a parent is the mean of its children's; AR also pulls Lin (so a coarse
    sender's antiradiance sees all the light its area received) and keeps it as Lin_prev."""
    exitant = pull_mean(tree, state.exitant)
    if scene.geometry.config.method == "iv":
        return replace(state, exitant=exitant)
    incident = pull_mean(tree, state.incident)
    return replace(state, exitant=exitant, incident=incident, incident_prev=incident)


def light_to_host(state: LightState, direct: np.ndarray) -> LightField:
    """Copies of Lin, Lout (NP, n/2, 3) and E_direct (NP, 3), float64."""
    return LightField(incident=state.incident.copy(), exitant=state.exitant.copy(),
                      direct=np.array(direct, dtype=np.float64, copy=True))
