"""Random scenes with fixed seeds, for conformance tests away from the canonical box."""

from __future__ import annotations

import numpy as np

from framework.core.scene import Face, Light, Scene


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first)
    return first, np.cross(axis, first)


def random_scene(seed: int, num_faces: int = 8, with_light: bool = True,
                 sides: tuple[float, float] = (0.15, 0.7), extent: float = 1.0) -> Scene:
    """``num_faces`` random parallelograms (sides ``sides`` m, random orientation and shear)
    centred inside a cube of ``extent`` m from the origin, optionally with one small area
    light above the unit cube."""
    rng = np.random.default_rng(seed)
    faces = []
    for index in range(num_faces):
        first, second = _frame(rng)
        u = first * rng.uniform(*sides)
        v = (second + rng.uniform(-0.3, 0.3) * first) * rng.uniform(*sides)
        origin = rng.uniform(0.0, extent, size=3) - 0.5 * (u + v)
        faces.append(Face(name=f"face{index}", origin=tuple(origin.tolist()), u=tuple(u.tolist()),
                          v=tuple(v.tolist()), albedo=tuple(rng.uniform(0.2, 0.9, 3).tolist())))
    lights = ()
    if with_light:
        lights = (Light(name="light", origin=(0.4, 1.2, 0.4), u=(0.2, 0.0, 0.0), v=(0.0, 0.0, 0.2),
                        radiance=(10.0, 10.0, 10.0)),)
    return Scene(faces=tuple(faces), lights=lights, source=f"random_scene(seed={seed})")
