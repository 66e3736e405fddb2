"""The oracle's decisions re-evaluated in float64, with their margins and float32 rounding bounds.

A float32 backend may decide a link differently from the float64 reference only where one of
the oracle's comparisons lies within float32 rounding of its threshold. Each comparison's
margin is the distance of its deciding quantity from the threshold; its bound is
``NEAR_TIE_ULPS`` units of float32 rounding (``ROUNDING_UNIT``, 2^-24) of the magnitudes that
enter it (docs/spec-choices.md, "Near-ties"):

- the plane tests (``height <= eps``): ``K u (M + eps)``, M the largest coordinate magnitude of
  the boxes of the link's two faces (the corners and the plane's origin are within M of 0);
- the solid-angle tests (``A |n . d^| / |d|^2 > omega``): ``K u (A / |d|^2) (1 + 4 M / |d|)``,
  the relative rounding of the area, the cosine and the distance, the last two growing as the
  centres' rounding (a few u M) over their distance.

A decision is a near-tie where flipping only comparisons within their bounds changes it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from backends.reference.patch import patches
from backends.reference.refine import (
    CULL,
    FINAL,
    SPLIT_BOTH,
    SPLIT_RECEIVER,
    SPLIT_SENDER,
    decide,
    oracle_terms,
)
from backends.reference.scene import Links, ReferenceScene

ROUNDING_UNIT = 2.0 ** -24       # float32's unit roundoff
NEAR_TIE_ULPS = 64               # K: units of rounding of the magnitudes entering a comparison
DECISION_NAMES = {CULL: "CULL", FINAL: "FINAL", SPLIT_SENDER: "REFINE sender",
                  SPLIT_RECEIVER: "REFINE receiver", SPLIT_BOTH: "REFINE both"}


@dataclass(frozen=True)
class Comparison:
    """One of the oracle's comparisons at one link, in float64.

    Attributes:
        name: ``sender height``, ``receiver height``, ``sender solid angle``, ``receiver solid
            angle``.
        value, threshold: the deciding quantity and what it is compared with.
        bound: float32 rounding bound of ``value - threshold``.
        holds: whether the comparison's outcome is true in float64 (a height culls, a solid
            angle splits).
    """

    name: str
    value: float
    threshold: float
    bound: float
    holds: bool

    @property
    def margin(self) -> float:
        """|value - threshold| (inf for an infinite solid angle)."""
        return abs(self.value - self.threshold)

    @property
    def near_tie(self) -> bool:
        return self.margin <= self.bound

    def __str__(self) -> str:
        return (f"{self.name} {self.value:.6g} vs {self.threshold:.6g} (margin {self.margin:.3g}, "
                f"float32 bound {self.bound:.3g})")


@dataclass(frozen=True)
class Evaluation:
    """The reference's oracle at one link (sender, receiver global TREE indices).

    Attributes:
        decision: the float64 decision code (``backends.reference.refine``).
        comparisons: the four comparisons; a solid angle of an unsplittable side is left out
            (it cannot change the decision).
        alternatives: decision code -> the comparisons flipped to reach it, for every other
            decision reachable by flipping near-tie comparisons only.
    """

    sender: int
    receiver: int
    decision: int
    comparisons: tuple[Comparison, ...]
    alternatives: dict[int, tuple[Comparison, ...]]

    def describe(self) -> str:
        return (f"reference {DECISION_NAMES[self.decision]}: "
                + "; ".join(str(c) for c in self.comparisons))


def coordinate_scale(scene: ReferenceScene, sender_face: int, receiver_face: int) -> float:
    """M: the largest coordinate magnitude of the two faces' bounding boxes (m)."""
    faces = scene.geometry.faces
    boxes = [faces.box_min[sender_face], faces.box_max[sender_face],
             faces.box_min[receiver_face], faces.box_max[receiver_face]]
    return float(np.max(np.abs(np.stack(boxes))))


def _solid_bound(area: float, centre_dist: float, scale: float) -> float:
    """Rounding bound of a solid angle: K u (A / |d|^2) (1 + 4 M / |d|); 0 for coincident
    centres (an infinite solid angle is no tie)."""
    if centre_dist == 0.0:
        return 0.0
    return (NEAR_TIE_ULPS * ROUNDING_UNIT * area / centre_dist ** 2
            * (1.0 + 4.0 * scale / centre_dist))


def _comparisons(scene: ReferenceScene, sender: int, receiver: int) -> tuple[list, list]:
    """(comparisons, [splittable_s, splittable_r]) of one link."""
    t = oracle_terms(scene, Links(np.array([sender]), np.array([receiver])))
    geometry = scene.geometry
    s, r = (patches(geometry.faces, geometry.tree, np.array([k])) for k in (sender, receiver))
    scale = coordinate_scale(scene, int(s.face[0]), int(r.face[0]))
    eps = float(t.eps[0])
    plane = NEAR_TIE_ULPS * ROUNDING_UNIT * (scale + eps)
    dist = float(np.linalg.norm(s.centre[0] - r.centre[0]))
    found = [Comparison("sender height", float(t.height_s[0]), eps, plane,
                        bool(t.height_s[0] <= eps)),
             Comparison("receiver height", float(t.height_r[0]), eps, plane,
                        bool(t.height_r[0] <= eps))]
    splittable = [bool(t.splittable_s[0]), bool(t.splittable_r[0])]
    for side, solid, patch in (("sender", t.solid_s[0], s), ("receiver", t.solid_r[0], r)):
        found.append(Comparison(f"{side} solid angle", float(solid), t.omega,
                                _solid_bound(float(patch.area[0]), dist, scale),
                                bool(solid > t.omega)))
    return found, splittable


def _decision_of(outcomes: list[bool], splittable: list[bool]) -> int:
    cull = np.array([outcomes[0] or outcomes[1]])
    return int(decide(cull, np.array([outcomes[2] and splittable[0]]),
                      np.array([outcomes[3] and splittable[1]]))[0])


def evaluate(scene: ReferenceScene, sender: int, receiver: int) -> Evaluation:
    """The reference's float64 oracle at link ``sender -> receiver``, its comparisons' margins
    and the decisions that flipping near-tie comparisons would give."""
    found, splittable = _comparisons(scene, sender, receiver)
    outcomes = [c.holds for c in found]
    decision = _decision_of(outcomes, splittable)
    ties = [index for index, c in enumerate(found) if c.near_tie]
    alternatives: dict[int, tuple[Comparison, ...]] = {}
    for size in range(1, len(ties) + 1):
        for flipped in itertools.combinations(ties, size):
            changed = [holds != (index in flipped) for index, holds in enumerate(outcomes)]
            other = _decision_of(changed, splittable)
            if other != decision and other not in alternatives:
                alternatives[other] = tuple(found[index] for index in flipped)
    shown = tuple(c for index, c in enumerate(found) if index < 2 or splittable[index - 2])
    return Evaluation(sender, receiver, decision, shown, alternatives)
