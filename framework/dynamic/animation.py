"""Animated scenes (ALGORITHM.md section 8): rigid motion of named groups of faces and lights.

A group's motion is a *track*: keyframes (time -> translation and rotation about the group's
pivot, interpolated linearly) or a simple path (``orbit``, ``linear``, ``spin``). ``frame(t)``
gives an immutable Scene per time; every frame is then processed from scratch (links, tree, direct
light, bounces, render), which is what makes the scene fully dynamic. The file format is parsed
by ``framework.harness.sweep.animation_file``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from framework.core.poses import PoseTable
from framework.core.scene import Scene
from framework.dynamic.rigid import Pose, rotation_matrix


class Track(Protocol):
    """A rigid motion over time."""

    def pose(self, t: float, pivot: np.ndarray) -> Pose:
        """The pose at time ``t`` (s) of a group whose rest pivot is ``pivot`` ((3,) float64)."""


@dataclass(frozen=True)
class KeyframeTrack:
    """Keyframes interpolated linearly; before the first and after the last they hold.

    Rotations are interpolated as rotation vectors (axis times angle), so keyframes about one
    axis turn at a constant rate, through any number of turns (0 -> 360 degrees is a full turn).

    Attributes:
        times: (K,) float64 strictly increasing keyframe times (s), K >= 1.
        translations: (K, 3) float64 displacement of the pivot (m).
        rotations: (K, 3) float64 rotation vectors (radians) about the pivot.
    """

    times: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray

    def _blend(self, t: float) -> tuple[int, float]:
        """Segment index k and weight w in [0, 1] so the value is (1 - w) x_k + w x_{k+1}."""
        if t <= self.times[0] or self.times.shape[0] == 1:
            return 0, 0.0
        if t >= self.times[-1]:
            return self.times.shape[0] - 2, 1.0
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return k, float((t - self.times[k]) / (self.times[k + 1] - self.times[k]))

    def pose(self, t: float, pivot: np.ndarray) -> Pose:
        k, w = self._blend(t)
        last = min(k + 1, self.times.shape[0] - 1)
        translation = (1.0 - w) * self.translations[k] + w * self.translations[last]
        rotation = (1.0 - w) * self.rotations[k] + w * self.rotations[last]
        return Pose(rotation_matrix(rotation), pivot, translation)


def _plane_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors e1, e2 spanning the plane normal to the unit ``axis``, with e1 x e2 = axis;
    e1 is the x axis projected onto the plane (the y axis when ``axis`` is nearly x)."""
    seed = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = seed - (seed @ axis) * axis
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


@dataclass(frozen=True)
class OrbitPath:
    """The pivot goes round a circle without turning the group (a light keeps facing down).

    The circle has ``centre`` and ``radius`` in the plane normal to ``axis``; the angle, measured
    from e1 of ``_plane_basis`` and counter-clockwise about ``axis``, is
    ``phase + 360 deg * t / period``. At every time, including t = 0, the pivot is on the circle.

    Attributes:
        centre, axis: (3,) float64 (axis unit length).
        radius, period, phase_deg: floats (m, s, degrees).
    """

    centre: np.ndarray
    axis: np.ndarray
    radius: float
    period: float
    phase_deg: float = 0.0

    @functools.cached_property
    def basis(self) -> tuple[np.ndarray, np.ndarray]:
        """``_plane_basis(axis)``: e1, e2 ((3,) float64 each), worked out once (the axis is
        fixed; the frozen path keeps it in its ``__dict__``)."""
        return _plane_basis(self.axis)

    def pose(self, t: float, pivot: np.ndarray) -> Pose:
        angle = math.radians(self.phase_deg) + 2.0 * math.pi * t / self.period
        e1, e2 = self.basis
        position = self.centre + self.radius * (math.cos(angle) * e1 + math.sin(angle) * e2)
        return Pose(np.eye(3), pivot, position - pivot)


@dataclass(frozen=True)
class LinearPath:
    """A straight move of the pivot by ``start`` at t = 0 to ``end`` at t = ``duration``, then
    held; with ``pingpong`` it returns to ``start`` at 2 ``duration`` and repeats.

    Attributes:
        start, end: (3,) float64 displacements (m).
        duration: float > 0 (s).
    """

    start: np.ndarray
    end: np.ndarray
    duration: float
    pingpong: bool = False

    def pose(self, t: float, pivot: np.ndarray) -> Pose:
        s = max(t, 0.0) / self.duration
        if self.pingpong:
            s = s % 2.0
            s = 2.0 - s if s > 1.0 else s
        w = min(s, 1.0)
        return Pose(np.eye(3), pivot, (1.0 - w) * self.start + w * self.end)


@dataclass(frozen=True)
class SpinPath:
    """A constant turn about ``axis`` through the pivot: ``phase + 360 deg * t / period``.

    Attributes:
        axis: (3,) float64 unit vector (the turn is counter-clockwise about it).
        period: float, seconds per turn (negative turns the other way).
    """

    axis: np.ndarray
    period: float
    phase_deg: float = 0.0

    def pose(self, t: float, pivot: np.ndarray) -> Pose:
        angle = math.radians(self.phase_deg) + 2.0 * math.pi * t / self.period
        return Pose(rotation_matrix(self.axis * angle), pivot, np.zeros(3))


@dataclass(frozen=True)
class Group:
    """Faces and lights moved together by one track.

    Attributes:
        name: the group's name in the file.
        faces, lights: indices into the rest scene's faces and lights.
        pivot: (3,) float64 rest pivot (m): the centre of the group's bounding box unless given.
        track: the motion.
    """

    name: str
    faces: tuple[int, ...]
    lights: tuple[int, ...]
    pivot: np.ndarray
    track: Track

    def pose(self, t: float) -> Pose:
        return self.track.pose(t, self.pivot)


@dataclass(frozen=True)
class Animation:
    """A rest scene and its moving groups (disjoint), over ``duration`` seconds."""

    scene: Scene
    groups: tuple[Group, ...]
    duration: float

    def frame(self, t: float) -> Scene:
        """The scene at time ``t`` (s): every group in its pose, everything else at rest."""
        faces, lights = list(self.scene.faces), list(self.scene.lights)
        for group in self.groups:
            pose = group.pose(t)
            for index in group.faces:
                faces[index] = pose.apply(faces[index])
            for index in group.lights:
                lights[index] = pose.apply(lights[index])
        return dataclasses.replace(self.scene, faces=tuple(faces), lights=tuple(lights))

    @functools.cached_property
    def members(self) -> tuple[np.ndarray, np.ndarray]:
        """The group of each face and of each light of the rest scene, (F,) and (L,) int32, -1
        at rest: the same at every time, so worked out once and shared, read-only, by every
        ``poses`` table."""
        faces = np.full(len(self.scene.faces), -1, dtype=np.int32)
        lights = np.full(len(self.scene.lights), -1, dtype=np.int32)
        for index, group in enumerate(self.groups):
            faces[list(group.faces)] = index
            lights[list(group.lights)] = index
        faces.setflags(write=False)
        lights.setflags(write=False)
        return faces, lights

    def poses(self, t: float) -> PoseTable:
        """Every group's pose at time ``t`` (s) and its members (``members``): ``frame(t)`` is
        the rest scene with each face and light of group g mapped by pose g."""
        return PoseTable.of([group.pose(t) for group in self.groups], *self.members)

    def times(self, frames: int) -> np.ndarray:
        """``frames`` times evenly over one loop, ``duration * i / frames`` ((frames,) float64),
        so a looping animation does not show its first frame twice.

        Raises:
            ValueError: ``frames`` < 1 (observed value in the message).
        """
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise ValueError(f"frames: got {frames!r}, expected an integer >= 1")
        return self.duration * np.arange(frames, dtype=np.float64) / frames
