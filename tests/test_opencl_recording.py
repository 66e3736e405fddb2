"""OpenCL's recorded command sequences (``device_recording``): a replay computes what the live
run did on the buffers' current contents, a recording's temporaries are reused within it and
never handed outside it, reading the device while recording raises, and a fast link creation
replays without converting or setting a single kernel argument, reads only its status, flags
an overflow, and for IV recodes only the links its reduction keeps."""

from __future__ import annotations

import numpy as np
import pytest

cl = pytest.importorskip("pyopencl")

from backends.opencl import OpenCLBackend
from backends.opencl.kernels.scan import exclusive_scan
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.flow.pipeline import create_links, untimed
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box
from tests.devices import usable, why_none

DEVICES = usable(OpenCLBackend)


@pytest.fixture(scope="module")
def runtime():
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    return OpenCLBackend(DEVICES[0]).runtime


@pytest.fixture(scope="module")
def backend():
    if not DEVICES:
        pytest.skip("no OpenCL device present")
    return OpenCLBackend(DEVICES[0])


def _scan_of(values: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(values)]).astype(np.int32)


def test_a_replay_scans_the_inputs_current_contents(runtime):
    rng = np.random.default_rng(3)
    first = rng.integers(0, 2, 5000).astype(np.int8)
    values = runtime.upload(first)
    total = runtime.empty(1, np.int32)
    with runtime.recording() as recorded:
        out = exclusive_scan(runtime, "flag", values, first.size, None, total)
    runtime.finish()
    assert recorded.launches >= 1
    for _ in range(2):
        again = rng.integers(0, 2, first.size).astype(np.int8)
        runtime.copy(values, runtime.upload(again), again.size)
        recorded.replay()
        np.testing.assert_array_equal(runtime.to_host(out), _scan_of(again))
        assert runtime.read_item(total, 0) == again.sum()


def test_an_empty_scan_is_recorded_too(runtime):
    """The zero fills of a scan of length 0 are commands of the recording, not run once."""
    values = runtime.full(4, np.int8, 1)
    total = runtime.full(1, np.int32, 7)
    with runtime.recording() as recorded:
        out = exclusive_scan(runtime, "flag", values, 0, None, total)
    runtime.fill(total, 7)
    recorded.replay()
    assert runtime.read_item(total, 0) == 0 and runtime.read_item(out, 0) == 0


def test_temporaries_are_reused_within_a_recording_only(runtime):
    with runtime.recording() as recorded:
        temporary = runtime.empty(1000, np.int32)
        handle = temporary.buffer.int_ptr
        del temporary
        again = runtime.empty(1000, np.int32)
        assert again.buffer.int_ptr == handle
        del again
    outside = [runtime.empty(1000, np.int32) for _ in range(4)]
    assert handle not in {array.buffer.int_ptr for array in outside}
    assert recorded.nbytes >= 4000
    assert runtime.live_bytes() >= recorded.nbytes


@pytest.mark.parametrize("read", ["to_host", "read_item"])
def test_reading_the_device_while_recording_raises(runtime, read):
    array = runtime.full(2, np.int32, 1)
    with runtime.recording(), pytest.raises(RuntimeError, match="while recording"):
        getattr(runtime, read)(*((array,) if read == "to_host" else (array, 0)))


def test_recordings_do_not_nest(runtime):
    with runtime.recording(), pytest.raises(RuntimeError, match="already recording"):
        with runtime.recording():
            pass


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_fast_link_creation_replays_without_setting_arguments(monkeypatch, method):
    """The second fast call replays the recording: no kernel is looked up, no argument set,
    and the links, tree and recoded links equal the staged run's."""
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    backend = OpenCLBackend(DEVICES[0])
    config = LinkConfig(64, 1 / 256, method, push_down=1)
    _, staged = link_creation(backend, cornell_box(), config, "staged")
    geometry = SceneGeometry.build(cornell_box(), config)
    timer = untimed(backend)
    scene = create_links(backend, geometry, timer, "fast").scene    # observes, plans, records
    programs = backend.runtime.programs
    for name in ("kernel", "new_kernel"):
        monkeypatch.setattr(programs, name, lambda *a: pytest.fail("a kernel looked up"))
    monkeypatch.setattr(cl.Kernel, "set_args", lambda *a: pytest.fail("arguments set"))
    fast = create_links(backend, geometry, timer, "fast", scene)
    monkeypatch.undo()
    assert backend.links_to_host(fast.links).as_set() == staged.links.as_set()
    np.testing.assert_array_equal(backend.tree_to_host(fast.tree).key, staged.tree.key)
    assert backend.recoded_to_host(fast.recoded).src.size == staged.recoded.src.size


def _observed_plan(backend, config):
    from framework.core.geometry import SceneGeometry
    from framework.flow.capacity import observe_link_creation, plan_capacities

    geometry = SceneGeometry.build(cornell_box(), config)
    scene = backend.upload(geometry)
    _, sizes = observe_link_creation(backend, geometry, scene)
    return scene, sizes, plan_capacities(sizes, geometry.tree.size)


def _plan(backend, scene, capacities):
    """The link-creation schedule of ``capacities`` lowered by ``OpenCLLowering``, recorded."""
    import functools

    from backends.opencl.fast_plan import OpenCLLowering
    from framework.flow.schedule import link_creation_build

    build = link_creation_build(functools.partial(OpenCLLowering, backend.runtime))
    return build(scene, capacities)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_fast_replay_reads_only_its_status(backend, monkeypatch, method):
    """A replay of a link creation plan enqueues everything and reads 5 ints, once."""
    scene, sizes, capacities = _observed_plan(backend, LinkConfig(64, 1 / 64, method,
                                                                  push_down=1))
    plan = _plan(backend, scene, capacities)
    reads = []
    runtime = backend.runtime
    monkeypatch.setattr(runtime, "read_item", lambda *a: pytest.fail("read_item in a replay"))
    original = type(runtime).to_host
    monkeypatch.setattr(runtime, "to_host",
                        lambda array, length=None: reads.append(array.length)
                        or original(runtime, array, length))
    status = plan.replay(scene)
    assert reads == [5]
    assert not status.overflow
    assert (status.links, status.patches) == (sizes.pushed[-1], sizes.patches)


def test_fast_replay_flags_an_overflow(backend):
    import dataclasses

    scene, sizes, capacities = _observed_plan(backend, LinkConfig(64, 1 / 64, "iv"))
    for field, value in (("links", sizes.links // 2), ("kept", sizes.kept // 2),
                         ("patches", sizes.patches // 2),
                         ("rounds", capacities.rounds[:-2])):
        tight = dataclasses.replace(capacities, **{field: value})
        assert _plan(backend, scene, tight).replay(scene).overflow, field


@pytest.mark.parametrize("one_pass", [True, False], ids=["one-pass", "two-pass"])
def test_fast_iv_recodes_only_the_kept_links_as_the_staged_flow_does(backend, one_pass):
    """IV's lowering reduces before it recodes: the form factor runs over the kept links only
    (``recode_kept``, never ``recode_links``), in the schedule's order, the bin search and
    the one-pass write minimum fused into ``link_keys``, and the recoded links equal the
    staged run's bit for bit, in both forms of the write minimum; a direct run of
    the steps writes where a replay does."""
    from backends.opencl.fast_plan import ROUNDS
    from framework.flow.schedule import link_creation_schedule

    if one_pass and not backend.runtime.int64_atomics:
        pytest.skip("device without 64-bit atomics: only the two-pass form exists")
    owner = backend if one_pass else OpenCLBackend(DEVICES[0], use_int64_atomics=False)
    config = LinkConfig(64, 1 / 64, "iv", push_down=1)
    _, staged = link_creation(owner, cornell_box(), config, "staged")
    scene, sizes, capacities = _observed_plan(owner, config)
    plan = _plan(owner, scene, capacities)
    assert plan.trace == link_creation_schedule(capacities, "iv").steps

    def recoded_after(issue):
        issue()
        status = plan.settle()
        assert not status.overflow and status.recoded == sizes.kept
        recoded = owner.recoded_to_host(plan.result(status)[2])
        return recoded.take(recoded.order())

    want = staged.recoded.take(staged.recoded.order())
    runtime = owner.runtime
    runtime.launched = []
    try:
        direct = recoded_after(plan.record)
        names = [name for name, _ in runtime.launched]
    finally:
        runtime.launched = None
    assert "recode_kept" in names and "recode_links" not in names
    keeper = ("keep_one_pass" if ROUNDS.value(runtime.named.kind) == "one-pass"
              else "compact_kept")
    # one launch keys the links and (with 64-bit atomics) writes the minimum
    assert "bin_search" not in names and "write_minimum_key" not in names
    assert names.index("link_keys" if one_pass else "write_minimum_dist") \
        < names.index(keeper) < names.index("recode_kept")
    for got in (direct, recoded_after(lambda: plan.issue(scene))):
        for name in ("src", "dst", "kind", "weight", "dist"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)


def test_fast_ar_searches_its_bins_in_the_recode(backend):
    """AR's lowering searches the bins inside ``recode_links`` (no ``bin_search`` launch), and
    its recoded links, kind included, equal the staged run's bit for bit."""
    config = LinkConfig(64, 1 / 64, "ar", push_down=1)
    _, staged = link_creation(backend, cornell_box(), config, "staged")
    scene, sizes, capacities = _observed_plan(backend, config)
    plan = _plan(backend, scene, capacities)
    runtime = backend.runtime
    runtime.launched = []
    try:
        plan.record()
        status = plan.settle()
        names = [name for name, _ in runtime.launched]
    finally:
        runtime.launched = None
    assert "recode_links" in names and "bin_search" not in names
    recoded = backend.recoded_to_host(plan.result(status)[2])
    got = recoded.take(recoded.order())
    want = staged.recoded.take(staged.recoded.order())
    for name in ("src", "dst", "kind", "weight", "dist"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)


def test_scalars_are_packed_as_the_kernel_declares_them(runtime):
    """Python and NumPy scalars of any width go into the parameters' own types (``count``
    is an int, ``value`` a float): the live launch and a recorded one agree."""
    from backends.opencl.kernels.programs import declare_scalars

    source = ("__kernel void put(__global float *out, const int count, const float value) {"
              " if (get_global_id(0) < count) out[get_global_id(0)] = value * count; }")
    kernel = declare_scalars(cl.Program(runtime.context, source).build(
        options=["-cl-kernel-arg-info"]).put)
    out = runtime.full(4, np.float32, 0.0)
    kernel(runtime.queue, (4,), None, out.buffer, np.int64(3), 0.5)
    np.testing.assert_array_equal(runtime.to_host(out), [1.5, 1.5, 1.5, 0.0])


def test_a_vector_passed_by_value_is_refused(runtime):
    from backends.opencl.kernels.programs import declare_scalars

    source = "__kernel void k(__global float *out, const float4 v) { out[0] = v.x; }"
    program = cl.Program(runtime.context, source).build(options=["-cl-kernel-arg-info"])
    with pytest.raises(TypeError, match="float4"):
        declare_scalars(program.k)


def test_live_launches_are_listed_with_their_events(runtime):
    values = runtime.upload(np.ones(300, np.int8))
    runtime.launched = []
    try:
        exclusive_scan(runtime, "flag", values, 300)
        names = [name for name, _ in runtime.launched]
        for _, event in runtime.launched:
            event.wait()
    finally:
        runtime.launched = None
    assert names and all(name.startswith("scan_") for name in names)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_the_fused_bounce_replays_its_recording_once_its_keys_repeat(monkeypatch, method):
    """The light states of one tree are the same arrays every transport, so the fused
    bounces' keys repeat: a key met a second time is recorded, and then replays without
    looking up a kernel or setting an argument, and its light equals the staged one's."""
    from framework.core.stages import StageGroup
    from framework.flow.transport import transport

    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    backend = OpenCLBackend(DEVICES[0])
    geometry = SceneGeometry.build(cornell_box(), LinkConfig(16, 1 / 64, method))
    timer = untimed(backend)
    creation = create_links(backend, geometry, timer, "fast")
    creation = create_links(backend, geometry, timer, "fast", creation.scene)

    def lit(mode):
        light = transport(backend, creation.scene, creation.tree, creation.recoded, 3, timer,
                          mode)
        return backend.light_to_host(light.light, light.direct)

    staged = lit("staged")
    lit("fast"), lit("fast"), lit("fast")
    bounces = backend.fused(StageGroup.BOUNCE)
    uses = bounces.uses
    assert uses.captured >= 1
    replayed = uses.replayed
    light = backend.init_light(creation.scene, creation.tree,
                               backend.direct_light(creation.scene, creation.tree))
    for name in ("kernel", "new_kernel"):
        monkeypatch.setattr(backend.runtime.programs, name,
                            lambda *a: pytest.fail("a kernel looked up"))
    monkeypatch.setattr(cl.Kernel, "set_args", lambda *a: pytest.fail("arguments set"))
    for _ in range(3):
        light = bounces(creation.scene, creation.tree, creation.recoded, light)
    monkeypatch.undo()
    fast = backend.light_to_host(light, light.direct)
    assert uses.replayed == replayed + 3
    for name in ("incident", "exitant"):
        np.testing.assert_allclose(getattr(fast, name), getattr(staged, name), rtol=1e-5,
                                   atol=1e-6, err_msg=name)


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_one_pass_rounds_equal_three_pass_rounds(backend, monkeypatch, method):
    """A round in one launch (``round_one_pass``) gives the same link set, tree and recoded
    links as the oracle, scan and refine, in fewer launches; both raise the flag when a round's
    capacity is too small."""
    import dataclasses

    from backends.opencl.fast_plan import ROUNDS

    config = LinkConfig(64, 1 / 64, method, push_down=1)
    results, launches = {}, {}
    for form in ROUNDS.choices:
        monkeypatch.setenv(ROUNDS.variable, form)
        scene, sizes, capacities = _observed_plan(backend, config)
        plan = _plan(backend, scene, capacities)
        status = plan.replay(scene)
        assert not status.overflow and status.links == sizes.pushed[-1]
        links, compact, recoded, rounds = plan.result(status)
        results[form] = (backend.links_to_host(links).as_set(),
                         backend.tree_to_host(compact).key.tolist(), rounds,
                         sorted(zip(*(backend.recoded_to_host(recoded).__dict__[k].tolist()
                                      for k in ("src", "dst", "weight")))))
        launches[form] = plan.lowering.recorded.launches
        tight = dataclasses.replace(capacities, rounds=(*capacities.rounds[:2],
                                                        capacities.rounds[2] // 2,
                                                        *capacities.rounds[3:]))
        assert _plan(backend, scene, tight).replay(scene).overflow, form
    assert results["one-pass"] == results["three-pass"]
    # a three-pass round is an oracle, a scan (2 tiled launches, 3 in chunks) and a refine
    from backends.opencl.kernels import scan

    scan_launches = {"tiled": 2, "chunks": 3}[scan.flavour(backend.runtime)]
    rounds = len(capacities.rounds)
    assert launches["one-pass"] <= launches["three-pass"] - (1 + scan_launches) * rounds


@pytest.mark.parametrize("method", ["ar", "iv"])
def test_a_moving_scenes_frames_replay_their_bounce_recordings(monkeypatch, method):
    """With the light states' rooms grown from the first (the GPU's pool), the frames of a
    moving scene, whose NP and level counts change from frame to frame, meet the same bounce
    keys: each is recorded once and replayed by the later frames, and their counts and pixels
    equal those of bounces never recorded."""
    import dataclasses

    from backends.opencl import fast, light_states
    from framework.core.stages import StageGroup
    from framework.dynamic.frames import frame_camera, run_frames
    from tests.test_device_posing import CONFIG, _dynamic

    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    frames = 6
    scenario = dataclasses.replace(_dynamic(frames), bounces=3,
                                   config=dataclasses.replace(CONFIG, method=method))
    camera = frame_camera(scenario)
    recorded = OpenCLBackend(DEVICES[0])
    recorded._light_states = light_states.StatePool(grow_first=True)
    posing = "device" if recorded.capabilities.device_posing else "host"
    uses = recorded.fused(StageGroup.BOUNCE).uses
    after: list[tuple[int, int]] = []   # (recorded, replayed) after each timed frame
    replays = run_frames(recorded, scenario, frames, camera, "fast", posing=posing,
                         on_frame=lambda _: after.append((uses.captured, uses.replayed)))
    assert len({result.counts.num_patches for result in replays}) > 1, "NP never changed"
    # each key (at most one a bounce: AR alternates its Lin buffers) is met in the first timed
    # frame, recorded at its second use and replayed at every later one
    second = after[1][0]
    assert 1 <= second <= scenario.bounces
    assert [made for made, _ in after[1:]] == [second] * (frames - 1), "recorded again"
    assert [b - a for (_, a), (_, b) in zip(after[1:], after[2:])] == \
        [scenario.bounces] * (frames - 2)
    monkeypatch.setattr(fast.FusedBounce, "DIRECT_USES", 10 ** 6)
    live = run_frames(OpenCLBackend(DEVICES[0]), scenario, frames, camera, "fast",
                      posing=posing)
    for a, b in zip(replays, live):
        assert a.counts == b.counts
        np.testing.assert_array_equal(a.pixels, b.pixels)
