"""The classic depth-first, recursive link refinement, in scalar Python (float64).

Written independently of the vectorised reference, from ALGORITHM.md section 4, so that the
breadth-first pipeline can be checked against it on small cases.
"""

from __future__ import annotations

import math

from framework.core.geometry import SceneGeometry


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _point(face: int, geometry: SceneGeometry, a: float, b: float):
    o, u, v = geometry.faces.origin[face], geometry.faces.u[face], geometry.faces.v[face]
    return tuple(float(o[k] + a * u[k] + b * v[k]) for k in range(3))


def _patch(geometry: SceneGeometry, face: int, level: int, i: int, j: int) -> dict:
    size = 0.5 ** level
    corners = [_point(face, geometry, (i + da) * size, (j + db) * size)
               for da, db in ((0, 0), (1, 0), (1, 1), (0, 1))]
    return {"face": face, "level": level, "i": i, "j": j, "corners": corners,
            "centre": _point(face, geometry, (i + 0.5) * size, (j + 0.5) * size),
            "area": float(geometry.faces.area[face]) * size * size,
            "normal": tuple(float(x) for x in geometry.faces.normal[face]),
            "origin": tuple(float(x) for x in geometry.faces.origin[face]),
            "splittable": level < int(geometry.tree.levels[face])}


def _children(geometry: SceneGeometry, p: dict) -> list[dict]:
    return [_patch(geometry, p["face"], p["level"] + 1, 2 * p["i"] + q % 2, 2 * p["j"] + q // 2)
            for q in range(4)]


def _decide(geometry: SceneGeometry, s: dict, r: dict) -> tuple[bool, bool, bool]:
    """(cull, split sender, split receiver) for one link."""
    eps = float(geometry.faces.pair_eps(s["face"], r["face"]))
    h_s = [_dot(r["normal"], _sub(c, r["origin"])) for c in s["corners"]]
    h_r = [_dot(s["normal"], _sub(c, s["origin"])) for c in r["corners"]]
    if max(h_s) <= eps:
        return True, False, False
    if geometry.config.method == "ar" and max(abs(h) for h in h_r) <= eps:
        return True, False, False
    if geometry.config.method == "iv" and max(h_r) <= eps:
        return True, False, False
    d = _sub(s["centre"], r["centre"])
    dist2 = _dot(d, d)
    dist = math.sqrt(dist2)
    w_s = s["area"] * abs(_dot(s["normal"], d)) / dist / dist2
    w_r = r["area"] * abs(_dot(r["normal"], d)) / dist / dist2
    omega = geometry.bins.omega_bin
    return False, w_s > omega and s["splittable"], w_r > omega and r["splittable"]


def refine(geometry: SceneGeometry, s: dict, r: dict, out: list) -> None:
    """Appends the final links below (s, r) to ``out`` as ((f, l, i, j), (f, l, i, j))."""
    cull, split_s, split_r = _decide(geometry, s, r)
    if cull:
        return
    if not split_s and not split_r:
        out.append(((s["face"], s["level"], s["i"], s["j"]), (r["face"], r["level"], r["i"], r["j"])))
        return
    senders = _children(geometry, s) if split_s else [s]
    receivers = _children(geometry, r) if split_r else [r]
    for child_s in senders:
        for child_r in receivers:
            refine(geometry, child_s, child_r, out)


def recursive_links(geometry: SceneGeometry) -> list:
    """All final links of the scene, depth-first from every ordered pair of distinct faces."""
    out: list = []
    count = geometry.faces.count
    for fs in range(count):
        for fr in range(count):
            if fs != fr:
                refine(geometry, _patch(geometry, fs, 0, 0, 0), _patch(geometry, fr, 0, 0, 0), out)
    return out
