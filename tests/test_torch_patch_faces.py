"""What the Torch backend makes per link from its two faces' rows (``patch_faces``: the
oracle's tolerance and corner spreads, recode's sender half sides) against a float64 NumPy
evaluation of the host's faces, within float32 rounding; the eager oracle's decisions whatever
its block size; and the posed tables, none of which has a row per face pair. The Triton twins
equal the eager values bit for bit (``tests/test_torch_triton.py``'s oracle decisions,
``tests/test_torch_triton_recode.py``'s records).

Skipped as a whole where torch is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.torch import patch_faces
from backends.torch import scene_upload as upload
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.randomscene import random_scene
from framework.core.treeindex import decode

CPU = torch.device("cpu")
ROUNDING = 1e-6   # a few float32 roundings of the rows and of a three-term dot product


def _links(geometry: SceneGeometry, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair of distinct root patches, then ``count`` random pairs of TREE nodes
    of distinct faces: sender and receiver TREE indices, (N,) int64 each."""
    tree, faces = geometry.tree, geometry.faces.count
    fs, fr = np.nonzero(~np.eye(faces, dtype=bool))
    rng = np.random.default_rng(seed)
    s, r = rng.integers(0, tree.size, size=(2, count))
    deep = decode(tree, s)[0] != decode(tree, r)[0]
    return (np.concatenate([tree.offset[fs], s[deep]]),
            np.concatenate([tree.offset[fr], r[deep]]))


def _row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=1)


@pytest.fixture(scope="module")
def case():
    geometry = SceneGeometry.build(random_scene(3, 40), LinkConfig(16, 1 / 64, "ar"))
    sender, receiver = _links(geometry, 4000, seed=5)
    fs, fr = decode(geometry.tree, sender)[0], decode(geometry.tree, receiver)[0]
    return geometry, upload.upload(geometry, CPU), sender, receiver, fs, fr


def _ends(scene, sender: np.ndarray, receiver: np.ndarray):
    """``patch_faces.LinkEnd`` of the links' senders and receivers."""
    columns = patch_faces.oracle_columns(scene.faces)
    return tuple(patch_faces.LinkEnd.of(scene, columns, torch.from_numpy(node))
                 for node in (sender, receiver))


def _host(vec) -> np.ndarray:
    """(M, 3) float64 of a float32 ``patch.Vec``."""
    return torch.stack(vec, dim=1).double().numpy()


def test_the_tolerance_and_corner_spread_per_link_are_the_float64_ones(case):
    geometry, scene, sender, receiver, fs, fr = case
    host = geometry.faces
    s, r = _ends(scene, sender, receiver)
    eps = patch_faces.pair_eps(s.box_min, s.box_max, r.box_min, r.box_max)
    assert eps.dtype == torch.float32 and eps.shape == fs.shape
    np.testing.assert_allclose(eps.double().numpy(), host.pair_eps(fs, fr), rtol=ROUNDING)
    spread = patch_faces.corner_spread(r.normal, s.u, s.v)
    want = (np.abs(_row_dot(host.normal[fr], host.u[fs]))
            + np.abs(_row_dot(host.normal[fr], host.v[fs])))
    scale = np.linalg.norm(host.u[fs], axis=1) + np.linalg.norm(host.v[fs], axis=1)
    assert spread.dtype == torch.float32
    np.testing.assert_array_less(np.abs(spread.double().numpy() - want), ROUNDING * scale)
    for name in ("normal", "u", "v", "box_min", "box_max"):
        np.testing.assert_array_equal(_host(getattr(s, name)),
                                      getattr(host, name)[fs].astype(np.float32))


def test_the_sender_sides_in_the_receivers_frame_are_the_float64_ones(case):
    geometry, scene, sender, _, fs, fr = case
    host = geometry.faces
    du, dv = patch_faces.half_sides(scene, patch_faces.sides_columns(scene.faces),
                                   torch.from_numpy(sender), torch.from_numpy(fs),
                                   torch.from_numpy(fr))
    half = 0.5 / (1 << decode(geometry.tree, sender)[1]).astype(np.float64)
    for got, side in ((du, host.u), (dv, host.v)):
        want = np.stack([half * _row_dot(side[fs], axis[fr])
                         for axis in (host.tangent, host.bitangent, host.normal)], axis=1)
        assert got[0].dtype == torch.float32 and _host(got).shape == want.shape
        bound = ROUNDING * half * np.linalg.norm(side[fs], axis=1)
        np.testing.assert_array_less(np.abs(_host(got) - want),
                                     np.broadcast_to(bound[:, None], want.shape))


def test_the_cpu_oracle_in_blocks_decides_as_in_one_pass(case, monkeypatch):
    """The eager oracle's decisions and cull flags do not depend on its block size (blocks of
    7 links, and one block) on the case's links and their reverses."""
    from backends.torch import refine
    from backends.torch.scene import Links

    _, scene, sender, receiver, *_ = case
    queue = Links.of(torch.from_numpy(np.concatenate([sender, receiver])),
                     torch.from_numpy(np.concatenate([receiver, sender])))
    results = []
    for block in (7, 1 << 30):
        monkeypatch.setattr(patch_faces, "CPU_BLOCK", block)
        results.append((refine.oracle(scene, queue).decision, refine.culled(scene, queue)))
    (decision, cull), (whole, whole_cull) = results
    assert torch.equal(decision, whole) and torch.equal(cull, whole_cull)
    assert torch.equal(cull, whole == refine.CULL)
    assert 0 < int(cull.sum()) < cull.shape[0]


def test_no_posed_table_has_a_row_per_face_pair(case):
    """The posed buffer holds per-face, per-node and per-light rows only (F = 40: no table of
    F^2 = 1600 rows), and the faces' tables have F rows."""
    geometry, scene, *_ = case
    faces = geometry.faces.count
    for name, shape, _ in scene.layout.posed.entries:
        assert shape[0] != faces * faces, name
        if name.startswith(("faces.", "frame.")):
            assert shape[0] == faces, name
