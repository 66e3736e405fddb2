"""The reference light half (ALGORITHM.md sections 5-7) against physics and hand computations.

Bounds marked "measured" were measured on the reference (float64, deterministic) and are stated
in docs/light.md; they leave a small margin over the measured value.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from backends.reference import ReferenceBackend, light
from backends.reference import tree as reference_tree
from backends.reference.light import direct_light
from backends.reference.scene import ReferenceScene, Tree
from framework.cli.app import app
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.image import OutputExistsError, camera_rays, first_hits, outline_mask, tone_map
from framework.core.outputs import RADIANCE
from framework.core.scene import Face, Light, Scene
from framework.core.stages import Capabilities, RenderOptions, StageGroup
from framework.core.timing import StageTimer
from framework.core.treeindex import decode
from framework.flow.transport import bounce, transport
from framework.harness.measure.runs import link_creation
from tests.conftest import CORNELL_BOX, cornell_box

GREY = (0.5, 0.5, 0.5)
FURNACE_RHO, FURNACE_LE = 0.5, 1.0
# Measured area-weighted mean |L - Le/(1-rho)| / (Le/(1-rho)) after 8 bounces, 64 bins, 1/16:
# AR 0.0470, IV 0.0263 (the rest of the error is the discretisation's, see docs/light.md).
FURNACE_L1_BOUND = {"ar": 0.050, "iv": 0.030}
runner = CliRunner()


def _box_walls(albedo=GREY, emission=(0.0, 0.0, 0.0)) -> tuple[Face, ...]:
    return tuple(dataclasses.replace(f, albedo=albedo, emission=emission)
                 for f in cornell_box().faces[:6])


def _full_tree(geometry: SceneGeometry) -> Tree:
    """Every patch of every face down to L_f, independent of link creation."""
    return reference_tree.compute_topology(ReferenceScene(geometry), np.ones(geometry.tree.size, dtype=bool))


def _leaf_geometry(geometry: SceneGeometry, key: np.ndarray):
    """(face, centre (N, 3), area (N,)) of patches by TREE key, computed here from the spec."""
    face, level, i, j = decode(geometry.tree, key)
    size = 1.0 / (1 << level).astype(np.float64)
    f = geometry.faces
    a, b = ((i + 0.5) * size)[:, None], ((j + 0.5) * size)[:, None]
    centre = f.origin[face] + a * f.u[face] + b * f.v[face]
    return face, centre, f.area[face] * size * size


def _bounces(backend, creation, counts):
    """Light fields after each number of bounces in ``counts`` (increasing)."""
    timer = StageTimer(backend.clock(), enabled=False)
    scene, tree, recoded = creation.scene, creation.tree, creation.recoded
    direct = backend.direct_light(scene, tree)
    state = backend.init_light(scene, tree, direct)
    fields, done = {}, 0
    for k in counts:
        for _ in range(k - done):
            state = bounce(backend, scene, tree, recoded, state, direct, timer)
        done = k
        fields[k] = backend.light_to_host(state, direct)
    return fields


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_furnace_converges_to_le_over_one_minus_rho(method):
    rho, le = FURNACE_RHO, FURNACE_LE
    scene = Scene(faces=_box_walls((rho,) * 3, (le,) * 3), source="furnace")
    config = LinkConfig(64, 1 / 16, method)
    backend = ReferenceBackend()
    creation, host = link_creation(backend, scene, config)
    geometry = SceneGeometry.build(scene, config)
    leaves = host.tree.leaves
    _, _, area = _leaf_geometry(geometry, host.tree.key[leaves])
    limit = le / (1.0 - rho)
    errors, means = [], []
    for _k, field in _bounces(backend, creation, (1, 2, 4, 8)).items():
        value = field.exitant[leaves, :, 0]
        assert np.ptp(value, axis=1).max() < 1e-12, "Lout of a leaf differs between bins"
        relative = (value[:, 0] - limit) / limit
        errors.append(float(np.sum(np.abs(relative) * area) / area.sum()))
        means.append(float(np.sum(relative * area) / area.sum()))
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < FURNACE_L1_BOUND[method], errors
    # After one bounce an energy-conserving solver holds Le (1 + rho): relative error -rho^2.
    assert means[0] == pytest.approx(-rho ** 2, abs=0.01), means


def _corner_form_factor(width: float, depth: float, height: float) -> float:
    """Point to a parallel rectangle width x depth whose corner lies straight above the point
    at ``height`` (closed form of the unoccluded point-to-polygon form factor)."""
    a, b = width / height, depth / height
    sa, sb = math.sqrt(1 + a * a), math.sqrt(1 + b * b)
    return (a / sa * math.atan(b / sa) + b / sb * math.atan(a / sb)) / (2 * math.pi)


def test_direct_light_of_one_patch_matches_the_analytic_form_factor():
    floor = Face("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), GREY)
    radiance = (3.0, 2.0, 1.0)
    # Light corner straight above the floor centre (0.5, 0, 0.5); emits downward (u x v = -y).
    lamp = Light("lamp", (0.5, 0.8, 0.5), (0.3, 0.0, 0.0), (0.0, 0.0, 0.2), radiance)
    scene = Scene(faces=(floor,), lights=(lamp,))
    geometry = SceneGeometry.build(scene, LinkConfig(64, 10.0))
    tree = _full_tree(geometry)
    assert tree.key.tolist() == [0]
    got = direct_light(ReferenceScene(geometry), tree)[0]
    want = np.array(radiance) * math.pi * _corner_form_factor(0.3, 0.2, 0.8)
    np.testing.assert_allclose(got, want, rtol=2e-3)


def test_blocker_darkens_exactly_the_patches_whose_samples_it_hides():
    floor = Face("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), GREY)
    # Horizontal blocker at y = 0.5 over x in [0.3, 0.6], z in [0.35, 0.55], facing down.
    blocker = Face("blocker", (0.3, 0.5, 0.35), (0.3, 0.0, 0.0), (0.0, 0.0, 0.2), GREY)
    lamp = Light("lamp", (0.4, 1.0, 0.4), (0.2, 0.0, 0.0), (0.0, 0.0, 0.2), (5.0, 5.0, 5.0))
    config = LinkConfig(64, 1 / 64)
    geometry = SceneGeometry.build(Scene(faces=(floor, blocker), lights=(lamp,)), config)
    tree = _full_tree(geometry)
    leaves = np.flatnonzero((tree.first_child < 0) & (tree.key < geometry.tree.offset[1]))
    got = direct_light(ReferenceScene(geometry), tree)[leaves, 0]
    _, x, _ = _leaf_geometry(geometry, tree.key[leaves])
    grid = (np.arange(4) + 0.5) / 4
    ga, gb = np.meshgrid(grid, grid, indexing="ij")
    y = np.stack([0.4 + 0.2 * ga.ravel(), np.ones(16), 0.4 + 0.2 * gb.ravel()], axis=1)
    d = y[None] - x[:, None]
    dist2 = np.sum(d * d, axis=-1)
    term = 5.0 * (d[..., 1] ** 2 / dist2) / dist2 * (0.04 / 16)     # cos_r = cos_l = d_y / |d|
    t = 0.5 / d[..., 1]
    px, pz = x[:, None, 0] + t * d[..., 0], x[:, None, 2] + t * d[..., 2]
    hidden = (px >= 0.3) & (px <= 0.6) & (pz >= 0.35) & (pz <= 0.55)
    count = hidden.sum(axis=1)
    assert (count == 0).any() and (count == 16).any() and ((count > 0) & (count < 16)).any()
    np.testing.assert_allclose(got, np.sum(term * ~hidden, axis=1), rtol=1e-12, atol=1e-15)
    assert np.all(got[count == 16] == 0.0)


def _block_scene(albedo=GREY) -> Scene:
    x0, x1, z0, z1, h = 0.3, 0.7, 0.3, 0.7, 0.3
    block = (Face("top", (x0, h, z0), (0, 0, z1 - z0), (x1 - x0, 0, 0), albedo),
             Face("side0", (x0, 0, z0), (0, h, 0), (x1 - x0, 0, 0), albedo),
             Face("side1", (x0, 0, z1), (x1 - x0, 0, 0), (0, h, 0), albedo),
             Face("side2", (x0, 0, z0), (0, 0, z1 - z0), (0, h, 0), albedo),
             Face("side3", (x1, 0, z0), (0, h, 0), (0, 0, z1 - z0), albedo))
    return Scene(faces=_box_walls(albedo) + block, lights=cornell_box().lights, source="block")


def test_antiradiance_removes_light_leaking_under_a_block():
    scene, config = _block_scene(), LinkConfig(64, 1 / 64, "ar")
    backend = ReferenceBackend()
    creation, host = link_creation(backend, scene, config)
    leaves = host.tree.leaves
    face, centre, _ = _leaf_geometry(SceneGeometry.build(scene, config), host.tree.key[leaves])
    x, z = centre[:, 0], centre[:, 2]
    floor = face == 0
    under = floor & (x > 0.3) & (x < 0.7) & (z > 0.3) & (z < 0.7)
    beside = floor & ((x < 0.2) | (x > 0.8) | (z < 0.2) | (z > 0.8))
    assert under.sum() >= 16 and beside.sum() >= 16
    fields = _bounces(backend, creation, (1, 6))
    assert np.all(fields[1].direct[leaves][under] == 0.0)
    grey = {k: f.exitant[leaves, 0].mean(axis=-1) for k, f in fields.items()}
    ratio = {k: g[under].mean() / g[beside].mean() for k, g in grey.items()}
    # Measured: 0.239 after 1 bounce (no antiradiance history yet), -0.002 after 6.
    assert ratio[1] > 0.2 and abs(ratio[6]) < 0.02, ratio


def _random_state(geometry: SceneGeometry, tree: Tree, seed: int) -> light.LightState:
    rng = np.random.default_rng(seed)
    shape = (tree.key.shape[0], geometry.config.front_bins, 3)
    dmin = rng.uniform(0.1, 2.0, shape[:2]) if geometry.config.method == "iv" else None
    prev = rng.uniform(-1, 1, shape) if geometry.config.method == "ar" else None
    return light.LightState(incident=rng.uniform(0, 1, shape), exitant=rng.uniform(0, 1, shape),
                            incident_prev=prev, dmin=dmin)


def test_iv_gathers_exactly_one_link_per_receiver_bin():
    config = LinkConfig(64, 1 / 16, "iv")
    creation, _ = link_creation(ReferenceBackend(), cornell_box(), config)
    geometry, recoded = creation.scene.geometry, creation.recoded
    assert np.unique(recoded.dst).size == recoded.dst.size
    state = _random_state(geometry, creation.tree, 7)
    out = light.gather(ReferenceScene(geometry), recoded, state)
    incident, dmin = out.incident.reshape(-1, 3), out.dmin.reshape(-1)
    sent = state.exitant.reshape(-1, 3)[recoded.src]
    np.testing.assert_array_equal(incident[recoded.dst], recoded.weight[:, None] * sent)
    np.testing.assert_array_equal(dmin[recoded.dst], recoded.dist)
    unlinked = np.ones(dmin.size, dtype=bool)
    unlinked[recoded.dst] = False
    assert unlinked.any() and np.all(incident[unlinked] == 0) and np.all(np.isinf(dmin[unlinked]))


def test_ar_gather_adds_radiance_and_subtracts_antiradiance():
    config = LinkConfig(64, 1 / 64, "ar")
    creation, _ = link_creation(ReferenceBackend(), _block_scene(), config)
    geometry, recoded = creation.scene.geometry, creation.recoded
    assert (recoded.kind != RADIANCE).any() and (recoded.kind == RADIANCE).any()
    state = _random_state(geometry, creation.tree, 3)
    want = np.zeros((state.incident.size // 3, 3))
    radiance = (recoded.kind == RADIANCE)[:, None]
    source = np.where(radiance, state.exitant.reshape(-1, 3)[recoded.src],
                      -state.incident_prev.reshape(-1, 3)[recoded.src])
    np.add.at(want, recoded.dst, recoded.weight[:, None] * source)
    got = light.gather(ReferenceScene(geometry), recoded, state).incident.reshape(-1, 3)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _ancestors(tree: Tree, patch: int) -> list[int]:
    chain = [patch]
    while tree.parent[chain[-1]] >= 0:
        chain.append(int(tree.parent[chain[-1]]))
    return chain


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_push_then_pull_follow_the_tree(method):
    config = LinkConfig(64, 1 / 16, method)
    creation, _ = link_creation(ReferenceBackend(), cornell_box(), config)
    geometry, tree = creation.scene.geometry, creation.tree
    state = _random_state(geometry, tree, 11)
    pushed = light.push(ReferenceScene(geometry), tree, state)
    leaves = np.flatnonzero(tree.first_child < 0)
    for leaf in leaves[:: max(1, leaves.size // 40)]:
        chain = _ancestors(tree, int(leaf))
        if method == "ar":
            want = state.incident[chain].sum(axis=0)
        else:   # the shortest link along the chain wins, per bin
            nearest = np.argmin(state.dmin[chain], axis=0)
            want = state.incident[chain][nearest, np.arange(nearest.size)]
            np.testing.assert_array_equal(pushed.dmin[leaf], state.dmin[chain].min(axis=0))
        np.testing.assert_allclose(pushed.incident[leaf], want, rtol=1e-12)
    pulled = light.pull(ReferenceScene(geometry), tree, pushed)
    inner = np.flatnonzero(tree.first_child >= 0)
    kids = tree.first_child[inner][:, None] + np.arange(4)
    np.testing.assert_allclose(pulled.exitant[inner], pulled.exitant[kids].mean(axis=1), rtol=1e-12)
    np.testing.assert_array_equal(pulled.exitant[leaves], pushed.exitant[leaves])
    if method == "ar":
        np.testing.assert_allclose(pulled.incident[inner], pulled.incident[kids].mean(axis=1))
        assert pulled.incident_prev is pulled.incident


def test_transport_keeps_cumulative_bounce_times():
    backend = ReferenceBackend()
    creation, _ = link_creation(backend, cornell_box(), LinkConfig(64, 1 / 16, "iv"))
    timer = StageTimer(backend.clock())
    result = transport(backend, creation.scene, creation.tree, creation.recoded, 3, timer)
    assert list(result.iteration_ms()) == ["IT1", "IT2", "IT3"]
    assert all(a <= b for a, b in zip(result.cumulative_ms, result.cumulative_ms[1:]))
    assert timer.calls["gather"] == timer.calls["pull"] == 3 and timer.calls["direct_light"] == 1
    with pytest.raises(ValueError, match="bounces"):
        transport(backend, creation.scene, creation.tree, creation.recoded, -1, timer)


def _small_camera(size: int = 40):
    return dataclasses.replace(cornell_box().camera, width=size, height=size)


def test_camera_rays_span_the_vertical_field_of_view():
    camera = dataclasses.replace(_small_camera(), width=5, height=3, vertical_fov_deg=60.0)
    origin, rays = camera_rays(camera)
    forward = np.subtract(camera.look_at, camera.position) / np.linalg.norm(
        np.subtract(camera.look_at, camera.position))
    np.testing.assert_allclose(origin, camera.position)
    np.testing.assert_allclose(rays[1, 2], forward, atol=1e-12)
    # Row 0 is the top; its centre is 2/3 of the half-height up: tan(angle) = 2/3 tan(30 deg).
    assert rays[0, 2, 1] > 0 > rays[2, 2, 1]
    angle = math.atan2(rays[0, 2, 1], float(np.dot(rays[0, 2], forward)))
    assert angle == pytest.approx(math.atan(2 / 3 * math.tan(math.radians(30.0))))


def test_render_shows_the_deepest_patch_and_the_light():
    backend, config, camera = ReferenceBackend(), LinkConfig(64, 1 / 16, "ar"), _small_camera()
    creation, host = link_creation(backend, cornell_box(), config)
    lit = transport(backend, creation.scene, creation.tree, creation.recoded, 1,
                    StageTimer(backend.clock(), enabled=False))
    image = backend.render(creation.scene, creation.tree, lit.light, camera, RenderOptions())
    geometry = creation.scene.geometry
    hits = first_hits(geometry, camera)
    assert image.shape == (40, 40, 3) and image.dtype == np.float32
    assert (hits.light == 0).sum() > 0
    assert np.all(image[hits.light == 0] == np.float32(geometry.lights.radiance[0]))
    leaves = host.tree.leaves
    face, level, i, j = decode(geometry.tree, host.tree.key[leaves])
    rows, cols = np.nonzero(hits.face >= 0)
    for r, c in list(zip(rows, cols))[::37]:
        a, b, f = hits.a[r, c], hits.b[r, c], hits.face[r, c]
        cells = 2.0 ** level
        inside = (face == f) & (np.minimum(np.floor(a * cells), cells - 1) == i) & (
            np.minimum(np.floor(b * cells), cells - 1) == j)
        assert inside.sum() == 1
        np.testing.assert_allclose(image[r, c], lit.light.exitant[leaves[inside][0], 0], rtol=1e-6)


def test_smoothing_keeps_a_constant_field_and_stays_within_the_leaf_values():
    backend, camera = ReferenceBackend(), _small_camera(32)
    creation, _ = link_creation(backend, cornell_box(), LinkConfig(64, 1 / 64, "iv"))
    geometry, tree = creation.scene.geometry, creation.tree
    state = _random_state(geometry, tree, 5)
    faces = np.flatnonzero(first_hits(geometry, camera).face.reshape(-1) >= 0)
    smooth = RenderOptions(smooth=True)
    constant = dataclasses.replace(state, exitant=np.full_like(state.exitant, 0.25))
    image = backend.render(creation.scene, tree, constant, camera, smooth).reshape(-1, 3)
    np.testing.assert_allclose(image[faces], 0.25, rtol=1e-6)
    image = backend.render(creation.scene, tree, state, camera, smooth).reshape(-1, 3)[faces]
    assert image.min() >= state.exitant.min() - 1e-6 and image.max() <= state.exitant.max() + 1e-6
    flat = backend.render(creation.scene, tree, state, camera, RenderOptions()).reshape(-1, 3)
    assert not np.allclose(image, flat[faces])


def test_outlines_separate_patches():
    patch = np.array([[0, 0, 1], [0, 0, 1], [2, 2, -1]])
    want = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
    np.testing.assert_array_equal(outline_mask(patch), want)
    assert tone_map(np.array([[[2.0, 0.25, -1.0]]]))[0, 0].tolist() == [255, 136, 0]


def test_cli_render_and_solve_write_once(tmp_path):
    png, raw, npz = tmp_path / "box.png", tmp_path / "box.npy", tmp_path / "box.npz"
    common = [str(CORNELL_BOX), "--bins", "64", "--amin", "1/16", "--bounces", "2"]
    result = runner.invoke(app, ["render", *common, "--out", str(png), "--raw", str(raw),
                                 "--patches", "--smooth", "--size", "24x16", "--fov", "50"])
    assert result.exit_code == 0, result.output
    assert np.load(raw).shape == (16, 24, 3) and png.stat().st_size > 0
    again = runner.invoke(app, ["render", *common, "--out", str(png)])
    assert again.exit_code != 0 and isinstance(again.exception, OutputExistsError)
    result = runner.invoke(app, ["solve", *common, "--method", "iv", "--out", str(npz)])
    assert result.exit_code == 0, result.output
    data = np.load(npz)
    assert int(data["num_leaves"]) == data["key"].size <= int(data["num_patches"])
    assert data["exitant"].shape == data["direct"].shape == data["centre"].shape
    assert str(data["method"]) == "iv" and int(data["bounces"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.npy", "box.npz", "box.png"]
    bad = runner.invoke(app, ["solve", *common, "--amin", "zero", "--out", str(tmp_path / "x.npz")])
    assert bad.exit_code != 0 and "--amin" in str(bad.exception)


class _FusedBounceReference(ReferenceBackend):
    """The reference with a fused bounce (the four stages in one call), to test the fast path."""

    capabilities = Capabilities(float64=True, atomics=False,
                                fused=frozenset({StageGroup.BOUNCE}))

    def init_light(self, scene, tree, direct):
        self._direct = direct           # the fused call gets no E_direct argument
        return super().init_light(scene, tree, direct)

    def fused(self, group):
        def one_bounce(scene, tree, recoded, state):
            state = self.push(scene, tree, self.gather(scene, recoded, state))
            return self.pull(scene, tree, self.local(scene, tree, state, self._direct))
        return one_bounce if group == StageGroup.BOUNCE else None


def test_fast_mode_uses_a_fused_bounce_with_the_same_light():
    backend = _FusedBounceReference()
    creation, _ = link_creation(backend, cornell_box(), LinkConfig(64, 1 / 16, "ar"))
    args = (backend, creation.scene, creation.tree, creation.recoded, 2)
    fast_timer, staged_timer = StageTimer(backend.clock()), StageTimer(backend.clock())
    fast = transport(*args, fast_timer, mode="fast")
    staged = transport(*args, staged_timer, mode="staged")
    assert fast_timer.calls.get("bounce") == 2 and "gather" not in fast_timer.calls
    assert staged_timer.calls.get("gather") == 2 and "bounce" not in staged_timer.calls
    np.testing.assert_array_equal(fast.light.exitant, staged.light.exitant)


def test_a_scene_without_links_keeps_its_roots_and_renders_black_where_unlit():
    """Two faces back to back: every link is culled; the compact tree holds the two roots
    (docs/spec-choices.md). The light faces away from both, so nothing is lit and the image is
    black."""
    from framework.core.config import LinkConfig
    from framework.core.registry import create_backend
    from framework.core.scene import Camera, Face, Light, Scene
    from framework.core.stages import RenderOptions
    from framework.harness.measure.runs import light_run
    faces = (Face("a", (0, 0, 0), (1, 0, 0), (0, 1, 0), (0.5, 0.5, 0.5)),
             Face("b", (0, 0, 0), (0, 1, 0), (1, 0, 0), (0.5, 0.5, 0.5)))
    scene = Scene(faces=faces, lights=(Light("l", (0, 0, 2), (0.1, 0, 0), (0, 0.1, 0),
                                             (1.0, 1.0, 1.0)),))
    backend = create_backend("reference", "cpu")
    run = light_run(backend, scene, LinkConfig(16, 1 / 4, "ar"), bounces=1)
    assert (run.creation.counts.num_patches, run.creation.counts.num_links) == (2, 0)
    assert not run.field.direct.any()
    camera = Camera(position=(0.5, 0.5, 3.0), look_at=(0.5, 0.5, 0.0), width=8, height=8)
    image = backend.render(run.creation.scene, run.creation.tree, run.light.light, camera,
                           RenderOptions())
    assert image.shape == (8, 8, 3) and np.all(image == 0.0)
