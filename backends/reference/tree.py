"""The compact patch tree on NumPy (ALGORITHM.md section 4): mark used patches, topology,
push-down of links."""

from __future__ import annotations

import numpy as np

from backends.reference.scene import Links, ReferenceScene, Tree
from framework.toolkit import CompactTree, level_of


def mark_used_patches(scene: ReferenceScene, links: Links) -> np.ndarray:
    """TREE marks (bool, (T,)): linked patches and every face's root, closed over ancestors and
    siblings."""
    offset = scene.geometry.tree.offset
    marks = np.zeros(scene.geometry.tree.size, dtype=bool)
    marks[links.sender] = True
    marks[links.receiver] = True
    marks[offset[:-1]] = True
    while True:
        node = np.flatnonzero(marks)
        face = np.searchsorted(offset, node, side="right") - 1
        t = node - offset[face]
        inner = t > 0
        parent_t = (t[inner] - 1) // 4
        base = offset[face[inner]]
        closure = np.concatenate([base + parent_t] + [base + 4 * parent_t + 1 + q for q in range(4)])
        before = node.shape[0]
        marks[closure] = True
        if int(marks.sum()) == before:
            return marks


def compute_topology(scene: ReferenceScene, marks: np.ndarray) -> Tree:
    """Compact indices by an exclusive scan over the marks in TREE order, and per patch its key,
    level, parent and first child."""
    offset, levels = scene.geometry.tree.offset, scene.geometry.tree.levels
    compact = np.cumsum(marks) - marks
    compact = np.where(marks, compact, -1).astype(np.int64)
    key = np.flatnonzero(marks).astype(np.int64)
    face = np.searchsorted(offset, key, side="right") - 1
    t = key - offset[face]
    level = level_of(t)
    parent = np.where(t > 0, compact[offset[face] + np.maximum(t - 1, 0) // 4], -1)
    has_children = level < levels[face]
    child0 = np.where(has_children, offset[face] + 4 * t + 1, 0)
    first_child = np.where(has_children, compact[child0], -1)
    return Tree(compact=compact, key=key, level=level, parent=parent, first_child=first_child)


def push_down(scene: ReferenceScene, tree: Tree, links: Links) -> Links:
    """Links whose receiver has children in the compact tree become 4 links to them."""
    first = tree.first_child[tree.compact[links.receiver]]
    inner = first >= 0
    pushed_r = (tree.key[first[inner][:, None] + np.arange(4)[None, :]]).reshape(-1)
    pushed_s = np.repeat(links.sender[inner], 4)
    return Links(np.concatenate([links.sender[~inner], pushed_s]),
                 np.concatenate([links.receiver[~inner], pushed_r]))


def num_patches(tree: Tree) -> int:
    """NP of the compact tree."""
    return int(tree.key.shape[0])


def tree_to_host(tree: Tree) -> CompactTree:
    """Copies of key, level, parent and first child per compact patch, (NP,) int64 each."""
    return CompactTree(tree.key.copy(), tree.level.copy(), tree.parent.copy(),
                       tree.first_child.copy())
