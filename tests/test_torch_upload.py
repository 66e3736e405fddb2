"""Torch's upload: the tables of a TREE layout made once and shared, the posed tables in buffers
that freed scenes give back (``backends.torch.scene_upload``).

Skipped as a whole where torch is not installed.
"""

from __future__ import annotations

import dataclasses
import functools
import gc

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.torch import TorchBackend
from backends.torch import light_walk
from backends.torch import scene_upload as upload
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.core.timing import StageTimer
from framework.core.treeindex import decode
from framework.flow.pipeline import create_links
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT

CPU = torch.device("cpu")
CONFIG = LinkConfig(16, 1 / 64, "ar", push_down=1)


@functools.cache
def _scenario():
    return load_animated_scenario(ROOT / "scenarios/dynamic.yaml")


def _pose(t: float, config: LinkConfig = CONFIG) -> SceneGeometry:
    return SceneGeometry.build(_scenario().animation.frame(t), config)


def _tables(scene) -> dict[str, torch.Tensor]:
    """Every tensor a stage reads of ``scene``, by name."""
    out = {}
    for group in ("faces", "nodes", "lights"):
        table = getattr(scene, group)
        out.update({f"{group}.{f.name}": getattr(table, f.name)
                    for f in dataclasses.fields(table)})
    for name in ("cosine_weight", "omega_bin", "tree_offset"):
        out[name] = getattr(scene, name)
    out.update({f"level_nodes.{i}": t for i, t in enumerate(scene.level_nodes)})
    out.update({f"level_parents.{i}": t for i, t in enumerate(scene.level_parents)})
    return out


def _host_centres(geometry: SceneGeometry) -> np.ndarray:
    """(T, 3) float64 centre of every TREE node, ``origin + a u + b v`` on the host."""
    faces, tree = geometry.faces, geometry.tree
    face, level, i, j = decode(tree, np.arange(tree.size, dtype=np.int64))
    size = 1.0 / (1 << level).astype(np.float64)
    a, b = ((i + 0.5) * size)[:, None], ((j + 0.5) * size)[:, None]
    return faces.origin[face] + a * faces.u[face] + b * faces.v[face]


def test_a_moved_scene_of_the_same_layout_reuses_the_layout_and_the_freed_buffer():
    """The second pose of the dynamic scene, uploaded after the first scene was freed, shares
    its Layout and fills its posed buffer in place, with the tables of an upload of its own:
    the node centres those of the host's float64 formula, rounded once."""
    uploads = upload.Uploads()
    first = uploads.upload(_pose(0.0), CPU)
    layout, address = first.layout, first.posed.data_ptr()
    del first
    gc.collect()
    moved = _pose(0.9)
    scene = uploads.upload(moved, CPU)
    assert scene.layout is layout and scene.posed.data_ptr() == address
    alone = _tables(upload.upload(moved, CPU))
    for name, tensor in _tables(scene).items():
        assert tensor.dtype == alone[name].dtype and torch.equal(tensor, alone[name]), name
    centre = _host_centres(moved)
    assert np.array_equal(scene.nodes.centre64.numpy(), centre)
    assert np.array_equal(scene.nodes.centre.numpy(), centre.astype(np.float32))


def test_a_live_scenes_tables_are_not_overwritten_by_the_next_upload():
    """While a scene is alive, the next upload of its layout gets another buffer; the first
    scene's posed bytes stay as they were."""
    uploads = upload.Uploads()
    kept = uploads.upload(_pose(0.0), CPU)
    before = kept.posed.clone()
    other = uploads.upload(_pose(1.3), CPU)
    assert other.posed.data_ptr() != kept.posed.data_ptr()
    assert torch.equal(kept.posed, before)
    assert not torch.equal(other.posed, before)


def test_a_moved_scene_in_a_reused_buffer_gives_the_references_links():
    """Frames of the dynamic scene on one backend (its uploads reuse one buffer, its plan
    replays): each pose's fast links and tree are the reference's."""
    torch_backend, reference = TorchBackend("cpu"), create_backend("reference", "cpu")
    timer = StageTimer(torch_backend.clock(), enabled=False)
    addresses = set()
    for t in (0.0, 0.5, 1.2):
        geometry = _pose(t)
        fast = create_links(torch_backend, geometry, timer, "fast")
        addresses.add(fast.scene.posed.data_ptr())
        want = create_links(reference, geometry, StageTimer(reference.clock(), enabled=False),
                            "staged")
        assert (torch_backend.links_to_host(fast.links).as_set()
                == reference.links_to_host(want.links).as_set()), t
        assert np.array_equal(torch_backend.tree_to_host(fast.tree).key,
                              reference.tree_to_host(want.tree).key), t
        del fast
    assert len(addresses) == 1


def test_a_posed_table_of_another_shape_is_refused():
    """Packing the host tables of a scene into a layout of another size names the table."""
    packing = upload.Packing([("faces.origin", (2, 3), torch.float32)])
    with pytest.raises(ValueError, match=r"faces.origin has shape \(3, 3\)"):
        packing.pack({"faces.origin": np.zeros((3, 3))}, np.zeros(packing.nbytes, np.uint8))


def test_a_planned_tree_carries_its_walk_sizes():
    """A replayed link creation's tree has its walk's sizes from the status read, and the walk
    built from them is the one built from a read of the tree (``light.hierarchy``)."""
    from backends.torch import light

    backend = TorchBackend("cpu")
    timer = StageTimer(backend.clock(), enabled=False)
    for t in (0.0, 0.7):
        fast = create_links(backend, _pose(t), timer, "fast")
    assert fast.tree.walk_sizes is not None
    planned = light.hierarchy(fast.scene, fast.tree)
    read = light.hierarchy(fast.scene, dataclasses.replace(fast.tree, walk_sizes=None))
    assert len(planned.parents) == len(read.parents) > 0
    for a, b in zip(light_walk.tensors(planned), light_walk.tensors(read)):
        assert torch.equal(a, b)


DEVICES = [d.name for d in TorchBackend.devices()]


@pytest.mark.parametrize("method", ["ar", "iv"])
@pytest.mark.parametrize("device", DEVICES)
def test_the_walk_of_a_planned_tree_is_made_on_the_device_as_the_host_makes_it(device, method):
    """``light_walk.fill_planned`` writes, from the plan's buffers and counts on the device, the
    padded walk that ``hierarchy`` and ``padded`` make from the tree cut to NP: at the walk's
    own sizes and in a larger room, on frames of the moving box; on CUDA the pool's walks of
    later frames replay their graph and still equal the host's."""
    from backends.torch import light

    backend = TorchBackend(device)
    timer = StageTimer(backend.clock(), enabled=False)
    config = dataclasses.replace(CONFIG, method=method)
    create_links(backend, _pose(0.0, config), timer, "fast")   # observed: the plan is made
    for t in (0.0, 0.3, 0.7, 1.1) * 2:   # the second time round the room fits every frame
        fast = create_links(backend, _pose(t, config), timer, "fast")
        tree = fast.tree
        assert tree.planned is not None and tree.walk_sizes is not None
        fresh = light.hierarchy(fast.scene, tree)
        for grow in (0, 7):
            room = tuple(size + grow for size in light_walk.sizes(fresh))
            rows = tree.num_patches + 3 * grow
            made = light_walk.empty(light.Hierarchy, rows, room, fast.scene.device)
            light_walk.fill_planned(made, tree.planned, fast.scene.nodes.face)
            want = light_walk.padded(fresh, rows, room)
            for a, b in zip(light_walk.tensors(made), light_walk.tensors(want)):
                assert torch.equal(a, b), (t, grow)
        pooled = backend.light_states.walk(fast.scene, tree)
        for a, b in zip(light_walk.tensors(pooled), light_walk.tensors(fresh)):
            assert torch.equal(a[:b.shape[0]], b), t
    if backend.is_cuda:
        assert backend.light_states.walk_graphs.uses.replayed > 0
