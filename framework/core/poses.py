"""The poses of a moving scene's groups at one time, as a backend that poses on its device
reads them (``Capabilities.device_posing``, ``Backend.upload_posed``); made by
``framework.dynamic.animation.Animation.poses`` from the rigid poses of
``framework.dynamic.rigid``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class RigidPose(Protocol):
    """What a table row is made of (``framework.dynamic.rigid.Pose``)."""

    rotation: np.ndarray
    pivot: np.ndarray
    translation: np.ndarray


#: float64 per group in ``PoseTable.rows``: R row-major (9), pivot (3), translation (3).
POSE_STRIDE = 15


@dataclass(frozen=True)
class PoseTable:
    """Every moving group's pose at one time and the faces and lights each moves: what a
    backend that poses on its device (``Capabilities.device_posing``) reads instead of a posed
    scene. A face or light of group g maps as ``rigid.Pose.apply`` with group g's pose; one of
    group -1 stays at rest.

    Attributes:
        rotation: (G, 3, 3) float64 R of each group.
        pivot, translation: (G, 3) float64 (m).
        face_group: (F,) int32 group of each face of the rest scene, -1 at rest.
        light_group: (L,) int32 group of each light, -1 at rest.
    """

    rotation: np.ndarray
    pivot: np.ndarray
    translation: np.ndarray
    face_group: np.ndarray
    light_group: np.ndarray

    def layout(self) -> tuple:
        """What a device's copy of the rest scene depends on besides the scene: the number of
        groups and every face's and light's group."""
        return (self.rotation.shape[0], self.face_group.tobytes(), self.light_group.tobytes())

    def rows(self, out: np.ndarray) -> None:
        """Writes the G groups' poses into ``out`` ((>= G * POSE_STRIDE,) float64, host), the
        layout a device's posing kernels read: per group R row-major, pivot, translation."""
        groups = self.rotation.shape[0]
        table = out[:groups * POSE_STRIDE].reshape(groups, POSE_STRIDE)
        table[:, :9] = self.rotation.reshape(groups, 9)
        table[:, 9:12] = self.pivot
        table[:, 12:] = self.translation

    def check_members(self, faces: int, lights: int) -> None:
        """Raises ValueError where the table's members are not one per face and light of a
        scene of ``faces`` faces and ``lights`` lights, or name a group it does not have."""
        groups = self.rotation.shape[0]
        if self.face_group.shape != (faces,) or self.light_group.shape != (lights,):
            raise ValueError(f"pose table for {self.face_group.shape[0]} faces and "
                             f"{self.light_group.shape[0]} lights; the rest scene has {faces} "
                             f"and {lights}")
        members = np.concatenate([self.face_group, self.light_group])
        if members.size and int(members.max()) >= groups:
            raise ValueError(f"pose table names group {int(members.max())} of {groups}")

    @classmethod
    def of(cls, poses: list[RigidPose], face_group: np.ndarray, light_group: np.ndarray) -> PoseTable:
        """The table of one pose per group (G >= 0) and the groups' members."""
        def rows(name: str, shape: tuple[int, ...]) -> np.ndarray:
            return np.array([getattr(p, name) for p in poses], dtype=np.float64).reshape(shape)
        count = len(poses)
        return cls(rows("rotation", (count, 3, 3)), rows("pivot", (count, 3)),
                   rows("translation", (count, 3)), np.asarray(face_group, dtype=np.int32),
                   np.asarray(light_group, dtype=np.int32))
