"""ALGORITHM.md's formulas on hand-computed cases (reference backend)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.reference import refine
from backends.reference.patch import form_factor, front_bin
from backends.reference.scene import Links, ReferenceScene
from framework.core.config import LinkConfig
from framework.core.geometry import BinTables, PerfectTree, SceneGeometry, max_levels
from framework.core.scene import Face, Scene
from framework.core.treeindex import decode, demorton, encode, local_index, morton

X, Y, Z = np.eye(3)


@pytest.mark.parametrize("k", [1, 2, 4, 8])
def test_cosine_weights_sum_to_pi(k):
    tables = BinTables.build(LinkConfig(4 * k * k, 0.1))
    assert tables.front_bins == 2 * k * k
    assert tables.cosine_weight.sum() == pytest.approx(math.pi, rel=1e-12)


def _uniform_hemisphere(count, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])
    return d


def test_front_bins_have_equal_solid_angle_and_their_cosine_weight():
    k, count = 4, 400_000
    d = _uniform_hemisphere(count)
    frame = [np.broadcast_to(a, d.shape) for a in (X, Y, Z)]
    fb = front_bin(d, *frame, k)
    hits = np.bincount(fb, minlength=2 * k * k)
    assert np.allclose(hits / count, 1 / (2 * k * k), rtol=0.05)
    cosine = np.bincount(fb, weights=d[:, 2], minlength=2 * k * k) / count * 2 * math.pi
    tables = BinTables.build(LinkConfig(4 * k * k, 0.1))
    assert np.allclose(cosine, tables.cosine_weight, rtol=0.05)


def test_front_bin_layout_and_clamping():
    k = 4
    frame = [a[None, :] for a in (X, Y, Z)]
    up = front_bin(np.array([[0.0, 0.0, 1.0]]), *frame, k)
    assert up[0] // (2 * k) == k - 1  # top band
    below = front_bin(np.array([[1.0, 0.0, -0.3]]) / np.hypot(1, 0.3), *frame, k)
    assert below[0] // (2 * k) == 0  # z clamped to 0: the lowest front band
    # +y: atan2(1, 0) + pi = 3 pi / 2, sector floor(1.5 k)
    assert front_bin(np.array([[0.0, 1.0, 0.0]]), *frame, k)[0] % (2 * k) == int(1.5 * k)


def test_max_levels_follow_the_split_rule():
    area = np.array([1.0, 0.25, 1.0 / 16 * (1 - 1e-7), 0.01])
    assert max_levels(area, 1 / 16).tolist() == [3, 2, 1, 0]


def test_perfect_tree_indices():
    assert morton(np.array([3]), np.array([5]))[0] == 0b100111
    i, j = demorton(np.array([0b100111]))
    assert (i[0], j[0]) == (3, 5)
    level1 = local_index(np.ones(4, np.int64), np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1]))
    assert level1.tolist() == [1, 2, 3, 4]
    t = local_index(np.array([2]), np.array([3]), np.array([2]))[0]
    assert t == 5 + morton(np.array([3]), np.array([2]))[0]
    children = local_index(np.full(4, 3), 2 * 3 + np.array([0, 1, 0, 1]),
                           2 * 2 + np.array([0, 0, 1, 1]))
    assert children.tolist() == [4 * t + 1 + q for q in range(4)]
    assert all((c - 1) // 4 == t for c in children)
    tree = PerfectTree.build(np.array([1.0, 0.3]), 1 / 16)
    assert tree.offset.tolist() == [0, 85, 85 + 21]
    index = encode(tree, np.array([1, 0]), np.array([2, 3]), np.array([3, 7]), np.array([1, 5]))
    assert [a.tolist() for a in decode(tree, index)] == [[1, 0], [2, 3], [3, 7], [1, 5]]


def _corner_factor(x, y):
    """Point to rectangle with a corner above the point, sides x, y at unit height."""
    a, b = math.sqrt(1 + x * x), math.sqrt(1 + y * y)
    return (x / a * math.atan(y / a) + y / b * math.atan(x / b)) / (2 * math.pi)


def test_form_factor_of_parallel_unit_squares_matches_the_analytic_value():
    sender = np.array([[[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.5, 0.5, 1.0], [-0.5, 0.5, 1.0]]])
    got = form_factor(sender, np.zeros((1, 3)), Z[None, :])[0]
    assert got == pytest.approx(4 * _corner_factor(0.5, 0.5), rel=1e-12)
    assert got == pytest.approx(0.2394, abs=1e-4)


def test_form_factor_clips_the_sender_to_the_front_half_space():
    # A square straddling the receiver's plane counts only its upper half.
    straddling = np.array([[[1.0, -0.5, -0.5], [1.0, 0.5, -0.5], [1.0, 0.5, 0.5], [1.0, -0.5, 0.5]]])
    upper = np.array([[[1.0, -0.5, 0.0], [1.0, 0.5, 0.0], [1.0, 0.5, 0.5], [1.0, -0.5, 0.5]]])
    below = straddling - np.array([0.0, 0.0, 1.0])
    point, normal = np.zeros((1, 3)), Z[None, :]
    assert form_factor(straddling, point, normal)[0] == pytest.approx(
        form_factor(upper, point, normal)[0], rel=1e-12)
    assert form_factor(upper, point, normal)[0] > 0.01
    assert form_factor(below, point, normal)[0] == 0.0


def _pair_scene(sender: Face, receiver: Face) -> Scene:
    return Scene(faces=(sender, receiver))


def _decision(scene: Scene, method: str) -> int:
    geometry = SceneGeometry.build(scene, LinkConfig(64, 10.0, method))
    sender, receiver = geometry.tree.offset[:1], geometry.tree.offset[1:2]
    return int(refine.oracle(ReferenceScene(geometry), Links(sender, receiver)).decision[0])


FLOOR = Face("floor", (0, 0, 0), (0, 0, 1), (1, 0, 0), (0.5, 0.5, 0.5))          # normal +y
CEILING = Face("ceiling", (0, 1, 0), (1, 0, 0), (0, 0, 1), (0.5, 0.5, 0.5))      # normal -y
ABOVE_UP = Face("up", (0, 1, 0), (0, 0, 1), (1, 0, 0), (0.5, 0.5, 0.5))          # normal +y
NEIGHBOUR = Face("neighbour", (1, 0, 0), (0, 0, 1), (1, 0, 0), (0.5, 0.5, 0.5))  # coplanar


@pytest.mark.parametrize("sender, receiver, method, expected", [
    (CEILING, FLOOR, "ar", refine.FINAL),   # facing each other
    (CEILING, FLOOR, "iv", refine.FINAL),
    (FLOOR, NEIGHBOUR, "ar", refine.CULL),  # coplanar: sender on the receiver's plane
    (ABOVE_UP, FLOOR, "ar", refine.FINAL),  # receiver behind the sender: kept for antiradiance
    (ABOVE_UP, FLOOR, "iv", refine.CULL),   # ... but IV culls it
    (FLOOR, ABOVE_UP, "ar", refine.CULL),   # sender behind the receiver's plane
    (FLOOR, CEILING, "iv", refine.FINAL),
])
def test_oracle_culling(sender, receiver, method, expected):
    assert _decision(_pair_scene(sender, receiver), method) == expected
