"""Frames posed on the device (``Backend.upload_posed``, ``Capabilities.device_posing``): Warp's
posed records equal, byte for byte, those of the host's posed geometry, on every frame of the
dynamic scene and of an animation with every kind of track; frames posed on the device equal
those posed on the host; the choice of posing is checked.

The Warp cases are skipped where Warp is not installed.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib

import numpy as np
import pytest

from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.geometry import SceneGeometry
from framework.core.registry import create_backend
from framework.dynamic.animation import Animation, Group, KeyframeTrack, LinearPath, OrbitPath, SpinPath
from framework.dynamic.frames import device_posing, frame_camera, pose, run_frames
from framework.dynamic.rigid import rotation_vector
from framework.flow.frame_graph import CaptureRefused, FrameGraphs
from framework.harness.sweep.animation_file import load_animated_scenario
from tests.conftest import ROOT, cornell_box

CONFIG = LinkConfig(16, 1 / 64, "ar")


def _warp_devices() -> list[str]:
    try:
        from backends.warp import WarpBackend
    except ImportError:
        return []
    return [d.name for d in WarpBackend.devices()]


DEVICES = _warp_devices()
needs_warp = pytest.mark.skipif(not DEVICES, reason="Warp not installed")


def _posing_backends() -> list[str]:
    """The installed backends that pose on the CPU device (Warp, Torch)."""
    names = []
    for name in ("warp", "torch"):
        try:
            importlib.import_module(f"backends.{name}")
        except ImportError:
            continue
        names.append(name)
    return names


POSING_BACKENDS = _posing_backends()


def _dynamic(frames: int = 4):
    loaded = load_animated_scenario(ROOT / "scenarios" / "dynamic.yaml", frames=frames)
    return dataclasses.replace(loaded, bounces=2, config=CONFIG,
                               render=dataclasses.replace(loaded.render, width=12, height=8))


def _every_track() -> Animation:
    """The box with its short block spinning about a tilted axis, the tall block on keyframes,
    the back wall sliding to and fro and the light orbiting."""
    scene = cornell_box()
    names = [f.name for f in scene.faces]
    short = tuple(i for i, n in enumerate(names) if n.startswith("short_"))
    tall = tuple(i for i, n in enumerate(names) if n.startswith("tall_"))
    keys = KeyframeTrack(np.array([0.0, 0.4, 1.0]), np.array([[0, 0, 0], [0.02, 0, -0.03],
                                                             [0, 0.01, 0]], dtype=float),
                         np.stack([rotation_vector((0, 1, 0), a) for a in (0, 70, 200)]))
    axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    groups = (Group("short", short, (), np.array([0.3, 0.1, 0.3]), SpinPath(axis, 1.7, 12.0)),
              Group("tall", tall, (), np.array([0.65, 0.3, 0.6]), keys),
              Group("back", (names.index("back"),), (), np.zeros(3),
                    LinearPath(np.zeros(3), np.array([0, 0, -0.01]), 0.5, pingpong=True)),
              Group("light", (), (0,), np.array([0.5, 0.995, 0.5]),
                    OrbitPath(np.array([0.5, 0.995, 0.5]), np.array([0.0, 1.0, 0.0]), 0.1,
                              1.0, 30.0)))
    return Animation(scene, groups, 1.0)


def _records(scene) -> dict[str, bytes]:
    return {"faces": scene.data.faces.numpy().tobytes(), "lights": scene.lights.numpy().tobytes(),
            "albedo": scene.albedo.numpy().tobytes(),
            "emission": scene.emission.numpy().tobytes()}


def _differing(make, animation: Animation, times) -> list[tuple[float, str]]:
    """(t, table) of every table that device posing on a backend of ``make()`` writes
    differently from the host upload on another. Both keep their scenes alive, so neither
    reuses a slot the other filled (a fresh slot holds only what its own upload wrote)."""
    rest = SceneGeometry.build(animation.scene, CONFIG)
    host_backend, device_backend = make(), make()
    wrong, alive = [], []
    for t in times:
        alive.append(host_backend.upload(SceneGeometry.build(animation.frame(t), CONFIG)))
        alive.append(device_backend.upload_posed(rest, animation.poses(t)))
        host, device = _records(alive[-2]), _records(alive[-1])
        wrong += [(float(t), role) for role in host if host[role] != device[role]]
    return wrong


@needs_warp
@pytest.mark.parametrize("device", DEVICES)
def test_warp_poses_every_frame_as_the_host_does(device):
    from backends.warp import WarpBackend

    make = functools.partial(WarpBackend, device)
    dynamic = _dynamic().animation
    assert _differing(make, dynamic, dynamic.times(36)) == []
    animation = _every_track()
    assert _differing(make, animation, np.linspace(0.0, 2.3, 24)) == []


@needs_warp
@pytest.mark.parametrize("device", DEVICES)
def test_warp_frames_posed_on_the_device_equal_those_posed_on_the_host(device):
    from backends.warp import WarpBackend

    assert_frames_posed_alike(functools.partial(WarpBackend, device))


def assert_frames_posed_alike(make) -> None:
    """Four fast frames of the dynamic box on a backend of ``make()`` posed on the host and on
    another posed on the device have the same counts and pixels."""
    scenario = _dynamic()
    camera = frame_camera(scenario)
    host = run_frames(make(), scenario, 4, camera, "fast", posing="host")
    posed = run_frames(make(), scenario, 4, camera, "fast", posing="device")
    assert len(host) == len(posed) == 4
    for a, b in zip(host, posed):
        assert a.counts == b.counts
        np.testing.assert_array_equal(a.pixels, b.pixels)


def test_posing_choices_are_checked():
    reference = create_backend("reference", "cpu")
    assert not device_posing(reference, "auto") and not device_posing(reference, "host")
    with pytest.raises(ConfigError, match="posing.*reference declares no device posing"):
        device_posing(reference, "device")
    with pytest.raises(ConfigError, match="posing.*'sideways'.*auto"):
        device_posing(reference, "sideways")
    with pytest.raises(NotImplementedError, match="no device posing"):
        reference.upload_posed(SceneGeometry.build(cornell_box(), CONFIG),
                               _dynamic().animation.poses(0.0))


def test_the_pose_table_poses_as_the_scene_frame_does():
    animation = _every_track()
    table = animation.poses(0.37)
    framed = pose(dataclasses.replace(_dynamic(), animation=animation), 0.37)
    assert table.rotation.shape == (4, 3, 3) and table.face_group.dtype == np.int32
    assert list(table.light_group) == [3]
    moved = np.flatnonzero(table.face_group >= 0)
    rest = SceneGeometry.build(animation.scene, CONFIG)
    assert not np.array_equal(framed.faces.origin[moved], rest.faces.origin[moved])
    still = np.flatnonzero(table.face_group < 0)
    np.testing.assert_array_equal(framed.faces.origin[still], rest.faces.origin[still])


def test_a_pose_table_lays_out_its_rows_and_checks_its_members():
    table = _every_track().poses(0.37)
    rows = np.zeros(4 * 15)
    table.rows(rows)
    np.testing.assert_array_equal(rows.reshape(4, 15)[:, :9], table.rotation.reshape(4, 9))
    np.testing.assert_array_equal(rows.reshape(4, 15)[:, 12:], table.translation)
    table.check_members(table.face_group.shape[0], 1)
    with pytest.raises(ValueError, match="pose table for 16 faces and 1 lights; the rest scene "
                                         "has 15 and 1"):
        table.check_members(15, 1)
    wrong = dataclasses.replace(table, light_group=np.array([4], dtype=np.int32))
    with pytest.raises(ValueError, match="names group 4 of 4"):
        wrong.check_members(16, 1)


def _same_table(a, b) -> bool:
    """Whether two PoseTables hold the same arrays, bit for bit."""
    names = ("rotation", "pivot", "translation", "face_group", "light_group")
    return all(getattr(a, n).dtype == getattr(b, n).dtype
               and getattr(a, n).tobytes() == getattr(b, n).tobytes() for n in names)


def _refused_capture(issue):
    raise CaptureRefused("no graphs on the CPU: every use of a key runs directly")


def _recorded_frames(monkeypatch, name: str, pose_ahead: bool, graphed: bool):
    """Four fast frames of the dynamic box (one warm-up, three timed) posed on the device of a
    ``name`` CPU backend, and the host's events in order: ("table", t) for each
    ``Animation.poses``, ("upload", table) for each ``upload_posed``, ("pixels",) for each wait
    for a frame's pixels. ``graphed`` runs each frame through the frame-graph path, with
    every capture refused (so each runs directly)."""
    events, poses = [], Animation.poses

    def table(self, t):
        events.append(("table", float(t)))
        return poses(self, t)

    backend = create_backend(name, "cpu")
    upload_posed, issue_display = backend.upload_posed, backend.issue_display

    def uploading(rest, posed):
        events.append(("upload", posed))
        return upload_posed(rest, posed)

    def displaying(*args, **kwargs):
        read = issue_display(*args, **kwargs)
        return lambda out=None: events.append(("pixels",)) or read(out)

    monkeypatch.setattr(Animation, "poses", table)
    monkeypatch.setattr(backend, "upload_posed", uploading)
    monkeypatch.setattr(backend, "issue_display", displaying)
    if graphed:
        graphs = FrameGraphs(_refused_capture, lambda graph: None, lambda: None)
        monkeypatch.setattr(backend, "frame_graphs", lambda: graphs)
    scenario = _dynamic(frames=3)
    frames = run_frames(backend, scenario, 3, frame_camera(scenario), "fast", warmup=1,
                        pose_ahead=pose_ahead, posing="device",
                        frame_graph="on" if graphed else "off")
    monkeypatch.setattr(Animation, "poses", poses)
    return scenario, frames, events


@pytest.mark.skipif(not POSING_BACKENDS, reason="no backend that poses on the CPU")
@pytest.mark.parametrize("graphed", [False, True], ids=["stages", "frame-graph"])
@pytest.mark.parametrize("name", POSING_BACKENDS)
def test_frames_posed_on_the_device_take_the_pose_table_made_during_the_frame_before(
        monkeypatch, name, graphed):
    """Posed ahead, frame n + 1's pose table is made once, before frame n's pixels are waited
    for, and is the table of frame n + 1's own time; posed in line (``pose_ahead=False``, what
    ``--no-pose-ahead`` passes), each frame makes its own after the frame before has its
    pixels. The frames' counts and pixels are the same either way."""
    runs = {}
    for ahead in (True, False):
        scenario, frames, events = _recorded_frames(monkeypatch, name, ahead, graphed)
        times = [float(t) for t in scenario.animation.times(3)]
        uploads = [i for i, e in enumerate(events) if e[0] == "upload"][1:]  # after the warm-up
        assert len(uploads) == 3 and [f.t for f in frames] == times
        for t, at in zip(times, uploads):
            assert _same_table(events[at][1], scenario.animation.poses(t)), (ahead, t)
        tables = [i for i, e in enumerate(events) if e[0] == "table"][1:]
        assert [events[i][1] for i in tables] == times, "one table a frame, at its own time"
        for n in (1, 2):
            waits = [i for i in range(uploads[n - 1], uploads[n]) if events[i] == ("pixels",)]
            assert waits, f"frame {n - 1} read no pixels"
            made_during = tables[n] < waits[0]
            assert made_during == ahead and uploads[n - 1] < tables[n] < uploads[n]
        runs[ahead] = frames
    for ahead, inline in zip(runs[True], runs[False], strict=True):
        assert ahead.counts == inline.counts
        np.testing.assert_array_equal(ahead.pixels, inline.pixels)
    assert len({f.pixels.tobytes() for f in runs[True]}) == 3  # the frames differ


def test_pose_tables_share_their_members_and_keep_the_poses_of_their_time():
    """``Animation.poses`` works the groups' members out once (read-only, shared by every
    table) and an orbit's plane once; each table's poses are still those of its time."""
    animation = _every_track()
    first, later = animation.poses(0.1), animation.poses(0.8)
    assert first.face_group is later.face_group and not first.face_group.flags.writeable
    assert not np.array_equal(first.translation, later.translation)
    orbit = animation.groups[3].track
    assert orbit.basis is orbit.basis
    fresh = Animation(animation.scene, animation.groups, animation.duration)
    assert _same_table(fresh.poses(0.8), later)
