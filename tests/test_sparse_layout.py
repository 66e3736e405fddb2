"""The sparse light storage's host layout (``framework.flow.sparse_layout``, vectorised over
the bins and the tree's levels) is its definition walked bin by bin and link by link in plain
Python (docs/spec-choices.md, "Sparse light storage"): the same arrays, dtypes and order, on
the box and on a random scene."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.outputs import ANTIRADIANCE, CompactTree, RecodedLinks
from framework.core.randomscene import random_scene
from framework.core.registry import create_backend
from framework.flow.sparse_layout import LOSER, NONE, SparseLayout, sparse_layout
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box

CASES = [("box", LinkConfig(16, 1 / 16, "ar")), ("box", LinkConfig(16, 1 / 16, "iv")),
         ("3", LinkConfig(16, 1 / 64, "ar")), ("3", LinkConfig(16, 1 / 64, "iv")),
         ("3", LinkConfig(36, 1 / 32, "iv", push_down=1))]


def _chain(tree: CompactTree, patch: int) -> list[int]:
    """``patch``'s strict ancestors, its parent first."""
    chain = []
    while tree.parent[patch] >= 0:
        patch = int(tree.parent[patch])
        chain.append(patch)
    return chain


def _pairs(tree: CompactTree, keys: list[int], into: dict[int, int], half: int, first: int,
           factor) -> list[tuple[int, int, float]]:
    """(slot in ``keys``, slot in ``into``, factor(k)) for each key whose ancestor k levels up
    (k = 0: itself) holds its bin in ``into``, by k, then by slot."""
    found = []
    for k in range(first, int(tree.level.max()) + 1):
        for slot, key in enumerate(keys):
            chain = [key // half] + _chain(tree, key // half)
            if k < len(chain) and chain[k] * half + key % half in into:
                found.append((slot, into[chain[k] * half + key % half], factor(k)))
    return found


def _per_bin_ar(tree: CompactTree, links: RecodedLinks, half: int) -> dict[str, list]:
    received = sorted(set(links.dst.tolist()))
    senders = sorted(set(links.src[links.kind == ANTIRADIANCE].tolist()))
    slot_r, slot_s = ({key: slot for slot, key in enumerate(keys)}
                      for keys in (received, senders))
    up = [(r, s, f) for s, r, f in _pairs(tree, senders, slot_r, half, 1, lambda k: 1.0)]
    down = _pairs(tree, received, slot_s, half, 0, lambda k: 0.25 ** k)
    return {"received": received, "senders": senders,
            "link_received": [slot_r[d] for d in links.dst.tolist()],
            "link_sender": [slot_s[s] if kind == ANTIRADIANCE else -1
                            for s, kind in zip(links.src.tolist(), links.kind.tolist())],
            "relay_received": [t[0] for t in up + down], "relay_sender": [t[1] for t in up + down],
            "relay_factor": [t[2] for t in up + down]}


def _per_link_iv(tree: CompactTree, links: RecodedLinks, half: int) -> list[int]:
    """Each link's ``replaced``: the last winner in its bin on the chain root..parent (a link
    wins where no winner is above it or it is no longer than that winner), LOSER where it
    loses there itself."""
    at = {key: index for index, key in enumerate(links.dst.tolist())}
    dist, replaced = links.dist.tolist(), []
    for index, key in enumerate(links.dst.tolist()):
        holder = NONE
        for patch in reversed(_chain(tree, key // half)):
            other = at.get(patch * half + key % half)
            if other is not None and (holder == NONE or dist[other] <= dist[holder]):
                holder = other
        replaced.append(holder if holder == NONE or dist[index] <= dist[holder] else LOSER)
    return replaced


def _assert_same(got: SparseLayout, want: dict[str, list]) -> None:
    for name, values in want.items():
        array = getattr(got, name)
        dtype = np.float64 if name == "relay_factor" else np.int64
        assert array.dtype == dtype and array.tolist() == values, name


@pytest.mark.parametrize("scene_key, config", CASES)
def test_the_layout_is_its_per_bin_definition(scene_key, config):
    scene = cornell_box() if scene_key == "box" else random_scene(int(scene_key), 10)
    _, host = link_creation(create_backend("reference", "cpu"), scene, config)
    tree, links, half = host.tree, host.recoded, config.front_bins
    layout = sparse_layout(tree, links, half, config.method)
    empty = {"received": [], "senders": [], "link_received": [], "link_sender": [],
             "relay_received": [], "relay_sender": [], "relay_factor": []}
    if config.method == "iv":
        _assert_same(layout, {**empty, "replaced": _per_link_iv(tree, links, half)})
        assert (layout.replaced >= 0).any() and (scene_key != "box" or LOSER in layout.replaced)
        return
    _assert_same(layout, {**_per_bin_ar(tree, links, half), "replaced": []})
    assert layout.relay_factor.size and (layout.relay_factor < 1).any()


def test_a_tree_of_roots_only_has_no_relay_beyond_its_patches():
    """Depth 0: a sender bin's relay is its own received bin (factor 1), IV never replaces."""
    tree = CompactTree(np.arange(2), np.zeros(2, np.int64), np.full(2, -1), np.full(2, -1))
    links = RecodedLinks(np.array([1, 2]), np.array([1, 2]), np.array([1, 0], np.int8),
                         np.ones(2), np.ones(2))
    layout = sparse_layout(tree, links, 2, "ar")
    assert layout.relay_received.tolist() == [0] and layout.relay_sender.tolist() == [0]
    assert layout.relay_factor.tolist() == [1.0]
    assert sparse_layout(tree, links, 2, "iv").replaced.tolist() == [NONE, NONE]


def test_the_layout_of_no_links_is_empty():
    tree = CompactTree(np.arange(1), np.zeros(1, np.int64), np.full(1, -1), np.full(1, -1))
    none = RecodedLinks(*(np.zeros(0, dtype) for dtype in
                          (np.int64, np.int64, np.int8, np.float64, np.float64)))
    for method in ("ar", "iv"):
        layout = sparse_layout(tree, none, 4, method)
        for field in dataclasses.fields(layout)[1:]:
            assert getattr(layout, field.name).size == 0, (method, field.name)
