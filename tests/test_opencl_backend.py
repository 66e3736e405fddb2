"""OpenCL backend specifics: device naming, the float atomic add, the two forms of the IV write
minimum, the form factor precision, program caching, the kernel files of each program, the
marker clock, buffer fills, the face record layout and the light's level lists (the scan:
tests/test_opencl_scan.py)."""

from __future__ import annotations

import re
from importlib import resources
from types import SimpleNamespace

import numpy as np
import pytest

cl = pytest.importorskip("pyopencl")

from backends.opencl import OpenCLBackend
from backends.opencl import device as cl_device
from backends.opencl.device import device_names, named_devices, platform_short_name
from backends.opencl.kernels.programs import PROGRAM_SOURCES
from framework.core.config import LinkConfig
from framework.core.errors import BackendUnavailableError
from framework.core.scene import Camera, Face, Scene
from framework.core.stages import RenderOptions
from framework.harness.measure.runs import light_run, link_creation
from tests.conftest import cornell_box
from tests.devices import needs_usable, usable, why_none

DEVICES = usable(OpenCLBackend)
needs_device = needs_usable(OpenCLBackend)


@pytest.fixture(scope="module")
def backend():
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    return OpenCLBackend(DEVICES[0])


@pytest.mark.parametrize("platform, short", [
    ("NVIDIA CUDA", "nvidia"), ("Portable Computing Language", "pocl"),
    ("Intel(R) OpenCL Graphics", "intel"), ("AMD Accelerated Parallel Processing", "amd"),
    ("rusticl", "rusticl")])
def test_platform_short_names(platform, short):
    assert platform_short_name(platform) == short


@needs_device
def test_device_names_and_kinds():
    for entry in named_devices():
        parts = entry.name.split(":")
        assert parts[0] == "opencl" and len(parts) in (2, 3)
        assert entry.info().kind in ("cpu", "gpu")


def _fake_platform(name, *device_names_):
    found = [SimpleNamespace(name=d, global_mem_size=80 << 30) for d in device_names_]
    return SimpleNamespace(name=name, version="OpenCL 3.0 CUDA 13.0", vendor="NVIDIA Corporation",
                           get_devices=lambda: found)


def test_a_driver_listed_twice_by_the_icd_loader_is_one_platform():
    twice = [_fake_platform("NVIDIA CUDA", "H100"), _fake_platform("NVIDIA CUDA", "H100")]
    assert len(cl_device._distinct(twice)) == 1
    two_cards = [_fake_platform("NVIDIA CUDA", "H100", "H100")]
    assert len(cl_device._distinct(two_cards)[0][1]) == 2


def test_unknown_device_lists_present_ones():
    with pytest.raises(BackendUnavailableError) as error:
        OpenCLBackend("opencl:nosuchplatform")
    message = str(error.value)
    assert "opencl:nosuchplatform" in message
    for name in DEVICES:
        assert name in message


@needs_device
def test_compare_and_swap_float_add_loses_no_update():
    backend = OpenCLBackend(DEVICES[0], use_float_atomic_add=False)
    runtime = backend.runtime
    rng = np.random.default_rng(7)
    count, slots = 200_000, 7
    index = rng.integers(0, slots, count).astype(np.int32)
    ones = np.ones(count, np.float32)
    out = runtime.full(slots, np.float32, 0.0)
    runtime.launch("light", "scatter_add", count, runtime.upload(index), runtime.upload(ones),
                   count, out)
    # Integers below 2^24 add exactly in float32: every lost update would show.
    np.testing.assert_array_equal(runtime.to_host(out), np.bincount(index, minlength=slots))
    values = rng.uniform(-1.0, 1.0, count).astype(np.float32)
    out = runtime.full(slots, np.float32, 0.0)
    runtime.launch("light", "scatter_add", count, runtime.upload(index), runtime.upload(values),
                   count, out)
    want = np.bincount(index, weights=values.astype(np.float64), minlength=slots)
    np.testing.assert_allclose(runtime.to_host(out), want, rtol=0, atol=1e-2)


def test_two_pass_write_minimum_equals_one_pass(backend):
    if not backend.runtime.int64_atomics:
        pytest.skip("device without 64-bit atomics: only the two-pass form exists")
    config = LinkConfig(64, 1 / 64, "iv")
    _, one = link_creation(backend, cornell_box(), config)
    _, two = link_creation(OpenCLBackend(DEVICES[0], use_int64_atomics=False), cornell_box(),
                           config)
    a, b = one.recoded.take(one.recoded.order()), two.recoded.take(two.recoded.order())
    for name in ("src", "dst", "kind", "weight", "dist"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_float32_form_factor_keeps_bins(backend):
    """The float32 form factor changes weights only (see form_factor_double)."""
    config = LinkConfig(64, 1 / 16, "ar")
    _, double = link_creation(backend, cornell_box(), config)
    _, single = link_creation(OpenCLBackend(DEVICES[0], form_factor_double=False),
                              cornell_box(), config)
    a, b = double.recoded.take(double.recoded.order()), single.recoded.take(single.recoded.order())
    for name in ("src", "dst", "kind"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_allclose(a.weight, b.weight, rtol=0.2, atol=1e-5)


def test_programs_are_built_once(backend):
    backend.build()
    again = OpenCLBackend(DEVICES[0]).build()
    assert again and all(seconds == 0.0 for seconds in again.values())


def test_every_kernel_file_is_in_a_program():
    folder = resources.files("backends.opencl.kernels")
    files = {entry.name for entry in folder.iterdir() if entry.name.endswith(".cl")}
    assert files == {name for sources in PROGRAM_SOURCES.values() for name in sources}


def test_every_launched_kernel_is_in_its_program(backend):
    """Each ``launch("<program>", "<kernel>", ...)`` of the backend's modules names a kernel
    that the program's files define (the one-pass write minimum only with int64 atomics)."""
    launch = re.compile(r'launch(?:_groups?|_per_patch)?\(\s*"(\w+)",\s*"(\w+)"')
    folder = resources.files("backends.opencl")
    sources = [entry.read_text() for entry in folder.iterdir() if entry.name.endswith(".py")]
    sources += [entry.read_text() for entry in (folder / "kernels").iterdir()
                if entry.name.endswith(".py")]
    launched = {pair for text in sources for pair in launch.findall(text)}
    assert len(launched) >= 28
    if not backend.runtime.int64_atomics:
        launched -= {("links", "write_minimum_key"), ("links", "mark_longer_key")}
    for program, kernel in sorted(launched):
        backend.runtime.programs.kernel(program, kernel)


@needs_device
def test_light_with_a_gpus_lanes_per_patch_matches_the_reference(monkeypatch):
    """Direct light and local with a GPU's lanes per patch (``PATCH_LANES['gpu']``: a patch's
    work-items split its loop and sum in local memory), forced on this device, against the
    reference on the light conformance cases."""
    from backends.opencl import device_runtime
    from tests.test_light_conformance import CASES, check_light

    lanes = device_runtime.PATCH_LANES["gpu"]
    monkeypatch.setitem(device_runtime.PATCH_LANES, "cpu", lanes)
    assert OpenCLBackend(DEVICES[0]).runtime.patch_lanes == lanes
    for key, config in CASES:
        result = check_light(("opencl", DEVICES[0]), key, config)
        assert result.ok, f"{key} {config}: {result}"


def test_marker_clock_times_device_work(backend):
    clock = backend.clock()
    assert clock.method == "opencl_marker"
    start = clock.mark()
    backend.runtime.full(1 << 20, np.float32, 1.0)
    assert clock.elapsed_ms(start, clock.mark()) >= 0.0


def test_forcing_a_missing_feature_raises(backend):
    if backend.runtime.features.float_atomic_add:
        pytest.skip("device offers cl_ext_float_atomics")
    with pytest.raises(ValueError, match="float atomic add"):
        OpenCLBackend(DEVICES[0], use_float_atomic_add=True)


@pytest.mark.parametrize("length", [1, 2, 3, 5, 4097])
def test_full_fills_any_length_of_vector_elements(backend, length):
    """One element is the fill pattern: a float4 fill of a length not a multiple of 4 (the
    light arrays of an odd k) is valid OpenCL, and a 12-byte element (no valid pattern size)
    is filled too."""
    runtime = backend.runtime
    value = np.array([1.0, -2.0, np.inf, 0.5], dtype=np.float32)
    filled = runtime.to_host(runtime.full(length, np.dtype((np.float32, 4)), value))
    np.testing.assert_array_equal(filled, np.tile(value, (length, 1)))
    filled = runtime.to_host(runtime.full(length, np.dtype((np.float32, 3)), value[:3]))
    np.testing.assert_array_equal(filled, np.tile(value[:3], (length, 1)))
    filled = runtime.to_host(runtime.full(length, np.float32, np.inf))
    assert filled.shape == (length,) and np.all(filled == np.inf)


def test_face_records_match_the_kernels_stride():
    """The host's face record (patch.FACE_ROWS float4 rows) is the kernels' FACE_STRIDE, and
    its bounding-box rows are where the kernels read them."""
    from backends.opencl.patch import FACE_ROWS, face_table
    from framework.core.geometry import SceneGeometry

    common = resources.files("backends.opencl.kernels").joinpath("common.cl").read_text()
    defined = dict(re.findall(r"#define (FACE_\w+) (\d+)", common))
    assert int(defined["FACE_STRIDE"]) == FACE_ROWS
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 16, "ar"))
    table = face_table(geometry)
    assert table.shape == (geometry.faces.count, FACE_ROWS, 4)
    np.testing.assert_array_equal(table[:, int(defined["FACE_BOX_MIN"]), :3],
                                  geometry.faces.box_min.astype(np.float32))
    np.testing.assert_array_equal(table[:, int(defined["FACE_BOX_MAX"]), :3],
                                  geometry.faces.box_max.astype(np.float32))


def test_device_names_number_several_devices():
    names = device_names([("NVIDIA CUDA", 2), ("Portable Computing Language", 1),
                          ("Intel(R) OpenCL", 1), ("Intel(R) OpenCL Graphics", 1)])
    assert names == [["opencl:nvidia:0", "opencl:nvidia:1"], ["opencl:pocl"],
                     ["opencl:intel:0"], ["opencl:intel:1"]]


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_scene_without_links_runs_through(backend, method):
    """Two faces back to back: every link is culled, the compact tree holds their two roots;
    with no light the image is black."""
    grey = (0.5, 0.5, 0.5)
    scene = Scene(faces=(Face("a", (0, 0, 0), (1, 0, 0), (0, 1, 0), grey),
                         Face("b", (0, 0, -0.1), (0, 1, 0), (1, 0, 0), grey)))
    run = light_run(backend, scene, LinkConfig(64, 1 / 16, method), 2)
    assert run.creation.counts.num_links == 0 and run.creation.counts.num_patches == 2
    assert run.field.exitant.shape == (2, 32, 3) and not run.field.exitant.any()
    image = backend.render(run.creation.scene, run.creation.tree, run.light.light,
                           Camera((0.5, 0.5, 3.0), (0.5, 0.5, 0.0), width=8, height=8),
                           RenderOptions(smooth=True))
    assert image.shape == (8, 8, 3) and not image.any()


# ----- float atomics, bin search precision, work-group probe, fast path ------------------------
@pytest.mark.parametrize("extensions, cl3, define, std", [
    ({"cl_nv_device_attribute_query", "cl_khr_fp64"}, True, "-DHAVE_NV_FLOAT_ATOMIC_ADD",
     "-cl-std=CL1.2"),
    ({"cl_ext_float_atomics", "cl_nv_device_attribute_query"}, True, "-DHAVE_FLOAT_ATOMIC_ADD",
     "-cl-std=CL3.0"),
    ({"cl_ext_float_atomics"}, False, None, "-cl-std=CL1.2"),
    ({"cl_khr_fp64"}, True, None, "-cl-std=CL1.2")])
def test_native_float_add_is_chosen_from_the_extensions(extensions, cl3, define, std):
    from backends.opencl.kernels.programs import DeviceFeatures, build_options

    features = DeviceFeatures.from_extensions(extensions, cl3, True)
    options = build_options(features, False, features.float_atomic_add, False)
    assert features.float_atomic_add == (define is not None)
    assert std in options
    native = {"-DHAVE_NV_FLOAT_ATOMIC_ADD", "-DHAVE_FLOAT_ATOMIC_ADD"} & set(options)
    assert native == ({define} if define else set())


def test_bin_search_double_is_a_build_option(backend):
    if not backend.runtime.features.fp64:
        pytest.skip("device without cl_khr_fp64")
    assert "-DBIN_SEARCH_DOUBLE" in backend.runtime.programs.options
    single = OpenCLBackend(DEVICES[0], bin_search_double=False)
    assert "-DBIN_SEARCH_DOUBLE" not in single.runtime.programs.options


def test_float32_bin_search_still_matches_the_reference_on_the_box():
    """The float32 bin search (devices without fp64) with its boundary tolerance."""
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    from framework.core.geometry import BinTables
    from framework.harness.gate.conformance import compare_link_creation
    from framework.harness.measure.runs import host_link_creation

    config = LinkConfig(64, 1 / 64, "ar")
    _, want = host_link_creation("reference", "cpu", cornell_box(), config)
    _, got = link_creation(OpenCLBackend(DEVICES[0], bin_search_double=False), cornell_box(),
                           config)
    result = compare_link_creation(got, want, BinTables.build(config).cosine_weight)
    assert result.ok, str(result)


def test_work_group_choice_keeps_the_default_within_the_margin():
    from backends.opencl.device_probe import MARGIN, candidates, pick

    assert pick({32: 1.0, 64: 1.0 + MARGIN / 2, 128: 2.0}, 64) == 64
    assert pick({32: 1.0, 64: 1.0 + 2 * MARGIN}, 64) == 32
    assert pick({32: 1.0, 128: 0.5}, 64) == 128
    assert candidates(1024) == (32, 64, 128, 256) and candidates(16) == (16,)


def test_work_group_size_is_measured_once_per_device(backend, monkeypatch):
    from backends.opencl import device_probe
    from framework.core.geometry import SceneGeometry

    geometry = SceneGeometry.build(cornell_box(), LinkConfig(64, 1 / 16, "ar"))
    scene = backend.upload(geometry)
    monkeypatch.setattr(device_probe, "_CHOSEN", {})
    times = device_probe.measure(backend.runtime, scene)
    assert set(times) == set(device_probe.candidates(backend.runtime.device.max_work_group_size))
    assert all(ms > 0 for ms in times.values())
    chosen = device_probe.choose_local_size(backend.runtime, scene)
    assert chosen in times and backend.runtime.local_size == chosen
    monkeypatch.setattr(device_probe, "measure", lambda *args: pytest.fail("measured again"))
    assert device_probe.choose_local_size(OpenCLBackend(DEVICES[0]).runtime, scene) == chosen


# ----- the light's level lists -----------------------------------------------------------------
@pytest.mark.parametrize("scene_name", ["box", "random"])
def test_level_lists_hold_each_levels_inner_patches(backend, scene_name):
    """As sets, each level's list is what the former flag scan per level listed (in ascending
    order): the compact patches of that level with children."""
    from backends.opencl import light
    from framework.core.randomscene import random_scene

    scene = cornell_box() if scene_name == "box" else random_scene(11, num_faces=12)
    creation, host = link_creation(backend, scene, LinkConfig(64, 1 / 256, "ar"))
    levels = light.inner_levels(backend.runtime, creation.scene, creation.tree)
    depth = creation.scene.geometry.tree.depth
    assert len(levels.counts) == len(levels.rooms) == depth and levels.rooms == levels.counts
    np.testing.assert_array_equal(backend.runtime.to_host(levels.counters, depth), levels.counts)
    inner = host.tree.first_child >= 0
    parents = backend.runtime.to_host(levels.parents)
    starts = np.cumsum((0, *levels.counts))
    for level, count in enumerate(levels.counts):
        want = np.flatnonzero(inner & (host.tree.level == level))
        assert count == want.size, level
        got = parents[starts[level]:starts[level] + count]
        np.testing.assert_array_equal(np.sort(got), want, err_msg=f"level {level}")
    assert starts[-1] == inner.sum()
    assert sum(count > 0 for count in levels.counts) >= 3


def test_the_level_lists_are_enqueued_before_the_direct_light(backend):
    """Init light's level lists (and the read of their counts) are enqueued once, before the
    direct light's kernel, so that the read does not wait for it; init light then takes them,
    and they equal the lists made in init light's own place."""
    from backends.opencl import light

    creation, _ = link_creation(backend, cornell_box(), LinkConfig(16, 1 / 64, "ar"))
    backend.runtime.launched = []
    try:
        direct = backend.direct_light(creation.scene, creation.tree)
        state = backend.init_light(creation.scene, creation.tree, direct)
        names = [name for name, _ in backend.runtime.launched]
    finally:
        backend.runtime.launched = None
    assert names.count("inner_level_counts") == 1
    assert names.index("inner_level_write") < names.index("direct_light")
    again = light.inner_levels(backend.runtime, creation.scene, creation.tree)
    assert state.levels.counts == again.counts


def test_scenes_of_one_layout_share_its_arrays_only(backend):
    """A moved scene with the same TREE layout reuses the layout arrays (node ids, offsets, ...)
    and gets face records of its own; another configuration uploads its own layout."""
    from framework.core.geometry import SceneGeometry
    from framework.harness.sweep.animation_file import load_animated_scenario
    from tests.conftest import ROOT

    animation = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml").animation
    config = LinkConfig(16, 1 / 64, "ar")
    first = backend.upload(SceneGeometry.build(animation.frame(0.0), config))
    moved = backend.upload(SceneGeometry.build(animation.frame(0.3), config))
    for name in ("tree_offset", "face_levels", "node_ids", "cosine_weight"):
        assert getattr(moved, name) is getattr(first, name), name
    assert moved.faces.buffer.int_ptr != first.faces.buffer.int_ptr
    runtime = backend.runtime
    assert not np.array_equal(runtime.to_host(moved.faces), runtime.to_host(first.faces))
    other = backend.upload(SceneGeometry.build(animation.frame(0.0), LinkConfig(4, 1 / 64, "ar")))
    assert other.cosine_weight is not first.cosine_weight
