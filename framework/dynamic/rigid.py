"""Rigid transforms of faces and lights: a rotation about a pivot, then a translation.

A pose maps a rest point ``x`` to ``pivot + translation + R (x - pivot)``; edge vectors ``u`` and
``v`` only rotate. Parallelograms therefore keep their area and shape, and faces that share
corners at rest share them in every pose (a closed block stays closed).

``R x`` is taken in one fixed order of float64 operations (``rotate``), without a fused
multiply-add, so that a backend posing on its device (``Capabilities.device_posing``, from a
``framework.core.poses.PoseTable``) computes the same bits as the host.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from framework.core.scene import Face, Light, Vec3

Item = TypeVar("Item", Face, Light)


def rotation_matrix(rotation_vector: Vec3 | np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation by ``|r|`` radians about ``r / |r|`` (right-handed).

    Args:
        rotation_vector: (3,) axis times angle in radians.
    Returns:
        (3, 3) float64 orthonormal matrix with determinant 1 (identity for a zero vector).
    """
    r = np.asarray(rotation_vector, dtype=np.float64)
    angle = float(np.linalg.norm(r))
    if angle < 1e-15:
        return np.eye(3)
    x, y, z = r / angle
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * (cross @ cross)


def rotate(rotation: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x`` for (3, 3) ``rotation`` and (3,) ``x``, float64, as ``(R[:, 0] x0 + R[:, 1] x1)
    + R[:, 2] x2`` in separate multiplies and adds (a matrix product may fuse or reorder them;
    a device's posing kernels follow this order)."""
    return rotation[:, 0] * x[0] + rotation[:, 1] * x[1] + rotation[:, 2] * x[2]


def rotation_vector(axis: Vec3, angle_deg: float) -> np.ndarray:
    """Axis (any non-zero length) and angle in degrees as a (3,) float64 rotation vector."""
    a = np.asarray(axis, dtype=np.float64)
    return a / np.linalg.norm(a) * math.radians(angle_deg)


@dataclass(frozen=True)
class Pose:
    """A rigid pose: ``x -> pivot + translation + R (x - pivot)``.

    Attributes:
        rotation: (3, 3) float64 rotation matrix R.
        pivot: (3,) float64 fixed point of the rotation, in rest coordinates (m).
        translation: (3,) float64 displacement of the pivot (m).
    """

    rotation: np.ndarray
    pivot: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3), np.zeros(3))

    def point(self, x: Vec3) -> Vec3:
        """The image of a rest point."""
        p = np.asarray(x, dtype=np.float64) - self.pivot
        return _vec(self.pivot + self.translation + rotate(self.rotation, p))

    def vector(self, d: Vec3) -> Vec3:
        """The image of a rest edge vector (rotation only)."""
        return _vec(rotate(self.rotation, np.asarray(d, dtype=np.float64)))

    def apply(self, item: Item) -> Item:
        """A copy of a Face or Light in this pose (albedo, emission, radiance unchanged)."""
        return dataclasses.replace(item, origin=self.point(item.origin), u=self.vector(item.u),
                                   v=self.vector(item.v))


def _vec(x: np.ndarray) -> Vec3:
    return (float(x[0]), float(x[1]), float(x[2]))


def corners(item: Face | Light) -> np.ndarray:
    """The 4 corners of a parallelogram, (4, 3) float64, in the spec's order
    ``o, o + u, o + u + v, o + v``."""
    o, u, v = (np.asarray(x, dtype=np.float64) for x in (item.origin, item.u, item.v))
    return np.stack([o, o + u, o + u + v, o + v])


def bounding_box_centre(items: Iterable[Face | Light]) -> np.ndarray:
    """Centre of the axis-aligned bounding box of the items' corners, (3,) float64."""
    points = np.concatenate([corners(item) for item in items])
    return (points.min(axis=0) + points.max(axis=0)) / 2.0

