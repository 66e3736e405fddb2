"""Recoded weights judged by the conditioning of their form factor.

A float32 backend computes a link's form factor from float32 corners and centres. Where the
form factor is ill-conditioned (patches close together, a sender clipped by the receiver's
plane) the rounding of those inputs alone moves it by more than the gate's relative tolerance,
whatever the backend does. Such a weight is not an error: ``float32_spread`` measures, for each
link asked about, how far the reference's float64 form factor moves when the corners and the
receiver's centre move by ``POSITION_ULPS`` units of float32 rounding of their magnitude
(``PERTURBATIONS`` fixed random moves), and when the receiver's centre alone moves along each
axis by that and by ``AXIS_SCALES`` of it, in weight units; a weight outside the tolerance by
at most that spread is accepted (docs/spec-choices.md, "Near-ties").

The axis moves find where F jumps at the exact geometry: a receiver centre that lies in the
sender's plane and on its edge (a desk's modesty panel under the top's centre line) has F = 0,
and F = 0.5 a rounding away from the plane, where the edge's height is kept exactly (the
coordinates round to the same float32) and only the offset across the plane remains. Random
moves of every coordinate reach that limit only when one happens to be near zero.
"""

from __future__ import annotations

import numpy as np

from backends.reference.patch import form_factor, patches
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree
from framework.harness.gate.near_ties import ROUNDING_UNIT

#: Units of float32 rounding of a position's magnitude that a float32 backend's corners and
#: centres may be off by: each is ``origin + a u + b v``, three roundings of terms at most the
#: magnitude, and a backend may form it in another order (a few units; twice that, rounded up).
POSITION_ULPS = 8
PERTURBATIONS = 16
#: Fractions of the position move by which the receiver's centre moves along each axis, both
#: ways: a form factor that jumps is probed close to its limit.
AXIS_SCALES = (1.0, 1 / 16, 1 / 256)
SEED = 2009


def float32_spread(geometry: SceneGeometry, tree: CompactTree, src: np.ndarray,
                   dst: np.ndarray) -> np.ndarray:
    """How far each link's weight moves under float32 rounding of its patches' positions (the
    random moves, then the receiver centre's axis moves).

    Args:
        geometry: the scene's geometry; tree: the compact tree the links were recoded on.
        src, dst: (K,) int64 linked bins (``patch * n/2 + front bin``) of K recoded links.
    Returns:
        (K,) float64, the largest change of the weight over the perturbations (AR: pi F /
        C_fb; IV's weights are at least 1, and so is the change's floor there).
    """
    half = geometry.config.front_bins
    sender = patches(geometry.faces, geometry.tree, tree.key[src // half])
    receiver = patches(geometry.faces, geometry.tree, tree.key[dst // half])
    base = form_factor(sender.corners, receiver.centre, receiver.normal)
    magnitude = np.maximum(np.abs(sender.corners).max(axis=(1, 2)),
                           np.abs(receiver.centre).max(axis=1))
    delta = POSITION_ULPS * ROUNDING_UNIT * magnitude
    rng = np.random.default_rng(SEED)
    spread = np.zeros(src.shape[0])
    for _ in range(PERTURBATIONS):
        corners = sender.corners + rng.uniform(-1, 1, sender.corners.shape) * delta[:, None, None]
        centre = receiver.centre + rng.uniform(-1, 1, receiver.centre.shape) * delta[:, None]
        moved = form_factor(corners, centre, receiver.normal)
        spread = np.maximum(spread, np.abs(moved - base))
    for scale in AXIS_SCALES:
        for axis in range(3):
            for sign in (-1.0, 1.0):
                centre = receiver.centre.copy()
                centre[:, axis] += sign * scale * delta
                moved = form_factor(sender.corners, centre, receiver.normal)
                spread = np.maximum(spread, np.abs(moved - base))
    return np.pi * spread / geometry.bins.cosine_weight[dst % half]
