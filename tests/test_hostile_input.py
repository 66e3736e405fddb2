"""Hostile and extreme input: every case found so far, kept as a plain regression test.

Each one used to end in a traceback, a silently wrong result or a runaway allocation; each must
now be a one-line ConfigError naming the file (or option), the key and the expected value,
raised before any work.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.core.image import camera_rays
from framework.core.scene import Camera, Face, Scene, load_scene
from framework.core.yamlfile import LOADERS, MAX_DEPTH, parse_yaml
from framework.harness.sweep.animation_file import load_animated_scenario
from framework.flow.roots import root_chunk
from framework.harness.models.memory import (BYTES_PER_ROOT_LINK, check_memory, estimate_bytes,
                                             estimate_parts)
from framework.harness.sweep.scenario import load_scenario
from tests.conftest import CORNELL_BOX, ROOT

runner = CliRunner()
BOX_TEXT = CORNELL_BOX.read_text()
DYNAMIC_TEXT = (ROOT / "scenarios" / "dynamic.yaml").read_text().replace(
    "scene: scenes/cornell_box.yaml", f"scene: {CORNELL_BOX}")
ALIAS_BOMB = textwrap.dedent("""\
    note: &a0 [x, x, x, x, x, x, x, x, x, x]
    """) + "".join(f"note{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
                   f"*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]\n" for i in range(1, 9))


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _one_line(error: BaseException) -> str:
    text = str(error)
    assert "\n" not in text and len(text) < 400, text
    return text


def _scenario(scene: str = str(CORNELL_BOX), extra: str = "") -> str:
    return (f"scene: {scene}\naxes: {{bins: [16], a_min: [1/4], method: [ar]}}\n"
            + textwrap.dedent(extra))


# ----- the YAML reader: alias bombs, encodings, nesting, repeated keys --------------------
def test_alias_bomb_in_a_scene_description_is_refused_at_the_anchor(tmp_path):
    text = BOX_TEXT.replace("description: Canonical", "description: &d Canonical", 1)
    path = _write(tmp_path, "scene.yaml", text + "note: [*d, *d]\n")
    with pytest.raises(ConfigError, match="anchors or aliases") as info:
        load_scene(path)
    assert info.value.key == "line 2, column 14"
    assert str(path) in _one_line(info.value)


@pytest.mark.parametrize("where", ["scenario", "animated"])
def test_alias_bomb_in_a_note_writes_nothing(tmp_path, where):
    """The campaign's 3.6 KB scenario reached 7 GB and wrote a 1.8 GB manifest.json."""
    text = _scenario() if where == "scenario" else DYNAMIC_TEXT
    path = _write(tmp_path, "bomb.yaml", text.replace("note:", "old_note:") + ALIAS_BOMB)
    assert path.stat().st_size < 4096
    command = (["run", str(path), "--out", str(tmp_path / "run")] if where == "scenario" else
               ["animate", str(path), "--out", str(tmp_path / "a.gif"),
                "--results", str(tmp_path / "results")])
    result = runner.invoke(app, command)
    assert isinstance(result.exception, ConfigError), result.output
    assert "anchors or aliases" in _one_line(result.exception)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bomb.yaml"]


@pytest.mark.parametrize("kind", ["scene", "scenario", "animated"])
def test_non_utf8_files_name_the_byte_offset(tmp_path, kind):
    text = {"scene": BOX_TEXT, "scenario": _scenario(), "animated": DYNAMIC_TEXT}[kind]
    data = text.encode().replace(b"name: floor", b"name: fl\xffor", 1) if kind == "scene" \
        else b"# caf\xe9\n" + text.encode()
    path = tmp_path / f"{kind}.yaml"
    path.write_bytes(data)
    offset = data.index(b"\xff" if kind == "scene" else b"\xe9")
    load = {"scene": load_scene, "scenario": load_scenario, "animated": load_animated_scenario}
    with pytest.raises(ConfigError, match="UTF-8 text") as info:
        load[kind](path)
    assert info.value.key == f"byte {offset}"
    _one_line(info.value)


@pytest.mark.parametrize("loader", LOADERS, ids=lambda loader: loader.__name__)
@pytest.mark.parametrize("text", ["[" * 5000 + "]" * 5000, "a:\n" + "".join(
    "  " * i + f"k{i}:\n" for i in range(1, 5000)) + "  " * 5000 + "1\n"])
def test_nesting_five_thousand_deep_is_a_config_error(loader, text):
    with pytest.raises(ConfigError, match="nest") as info:
        parse_yaml(text, "deep.yaml", loader)
    _one_line(info.value)
    assert parse_yaml("[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1), "ok.yaml", loader)


@pytest.mark.parametrize("loader", LOADERS, ids=lambda loader: loader.__name__)
def test_repeated_keys_are_refused_with_both_lines(loader):
    with pytest.raises(ConfigError, match=r"first at line 1, column 1") as info:
        parse_yaml("bins: 64\na_min: 1/16\nbins: 256\n", "dup.yaml", loader)
    assert info.value.key == "line 3, column 1"
    assert info.value.observed == "bins"


def test_repeated_key_in_a_face_is_refused(tmp_path):
    text = BOX_TEXT.replace("  albedo: [0.885809, 0.698859, 0.666422]\n",
                            "  albedo: [0.885809, 0.698859, 0.666422]\n  albedo: [1, 1, 1]\n", 1)
    with pytest.raises(ConfigError, match="given once per mapping"):
        load_scene(_write(tmp_path, "scene.yaml", text))


@pytest.mark.parametrize("loader", LOADERS, ids=lambda loader: loader.__name__)
def test_pyyaml_errors_keep_line_and_column(loader):
    with pytest.raises(ConfigError, match="valid YAML") as info:
        parse_yaml("faces:\n  - {name: a\n  - b\n", "broken.yaml", loader)
    assert info.value.key == "line 4, column 1"  # where the flow mapping should have closed
    with pytest.raises(ConfigError, match="month must be in 1..12"):
        parse_yaml("t: 2001-13-45\n", "date.yaml", loader)


def test_a_fifo_or_directory_is_not_read(tmp_path):
    with pytest.raises(ConfigError, match="not a file"):
        load_scene(tmp_path)


# ----- values in files ----------------------------------------------------------------------
def test_a_400_digit_integer_in_a_vector(tmp_path):
    huge = "9" * 400
    path = _write(tmp_path, "scene.yaml", BOX_TEXT.replace("origin: [0.0, 1.0, 0.0]",
                                                           f"origin: [0.0, {huge}, 0.0]", 1))
    with pytest.raises(ConfigError, match="3 finite numbers") as info:
        load_scene(path)
    assert info.value.key == "faces[1](ceiling).origin"
    _one_line(info.value)
    animated = _write(tmp_path, "animated.yaml", DYNAMIC_TEXT.replace(
        "translate: [-0.05, 0.0, 0.05]", f"translate: [-0.05, {huge}, 0.05]"))
    with pytest.raises(ConfigError, match="3 finite numbers"):
        load_animated_scenario(animated)
    radius = _write(tmp_path, "radius.yaml", DYNAMIC_TEXT.replace("radius: 0.15", f"radius: {huge}"))
    with pytest.raises(ConfigError, match="radius"):
        load_animated_scenario(radius)


@pytest.mark.parametrize("extra, key", [
    ("exclude: 5\n", "exclude"),
    ("exclude: {bins: 16}\n", "exclude"),
    ("zip: [[[bins]]]\n", "zip"),
    ("memory_limit_gb: .nan\n", "memory_limit_gb"),
    ("memory_limit_gb: -.inf\n", "memory_limit_gb"),
])
def test_wrong_types_in_a_scenario(tmp_path, extra, key):
    with pytest.raises(ConfigError) as info:
        load_scenario(_write(tmp_path, "s.yaml", _scenario(extra=extra)))
    assert info.value.key == key
    _one_line(info.value)


def test_a_nan_memory_limit_does_not_switch_the_guard_off(tmp_path):
    path = _write(tmp_path, "s.yaml", _scenario(extra="memory_limit_gb: .nan\n"))
    with pytest.raises(ConfigError, match="positive finite"):
        load_scenario(path)
    with pytest.raises(ConfigError, match="--memory-limit-gb"):
        load_scenario(_write(tmp_path, "ok.yaml", _scenario()), float("nan"))
    animated = _write(tmp_path, "a.yaml", DYNAMIC_TEXT + "memory_limit_gb: .nan\n")
    with pytest.raises(ConfigError, match="memory_limit_gb"):
        load_animated_scenario(animated)


def test_axes_whose_product_is_huge_are_refused_before_expanding(tmp_path):
    many = ", ".join(["1/4"] * 400)
    path = _write(tmp_path, "s.yaml", f"scene: {CORNELL_BOX}\naxes: {{bins: [{', '.join(['16'] * 400)}],"
                  f" a_min: [{many}], method: [ar]}}\n")
    with pytest.raises(ConfigError, match="160000 points"):
        load_scenario(path)


# ----- cameras ---------------------------------------------------------------------------------
@pytest.mark.parametrize("up", [(0.0, 0.0, 1.0), (0.0, 0.0, -2.0), (0.0, 0.0, 0.0)])
def test_camera_up_parallel_or_zero_is_refused_at_load(tmp_path, up):
    text = BOX_TEXT.replace("  up: [0, 1, 0]\n", f"  up: {list(up)}\n")
    assert text != BOX_TEXT
    with pytest.raises(ConfigError, match="not parallel to the view direction") as info:
        load_scene(_write(tmp_path, "scene.yaml", text))
    assert info.value.key == "camera.up"


@pytest.mark.parametrize("up", [(0.0, 0.0, 1.0), (0.0, 0.0, 0.0)])
def test_camera_rays_refuse_a_camera_built_in_code(up):
    camera = Camera(position=(0.5, 0.5, 3.0), look_at=(0.5, 0.5, 0.0), up=up, width=4, height=4)
    with pytest.raises(ConfigError, match="not parallel") as info:
        camera_rays(camera)
    assert info.value.key == "camera.up"
    position, directions = camera_rays(Camera((0.5, 0.5, 3.0), (0.5, 0.5, 0.0), width=4, height=4))
    assert directions.shape == (4, 4, 3) and np.isfinite(directions).all()


def test_every_backend_refuses_a_degenerate_camera(backend_device):
    from framework.core.registry import create_backend
    from framework.core.stages import RenderOptions
    from framework.harness.measure.runs import light_run

    name, device = backend_device
    backend = create_backend(name, device)
    run = light_run(backend, load_scene(CORNELL_BOX), LinkConfig(16, 1 / 4), 0)
    camera = Camera(position=(0.5, 0.5, 3.0), look_at=(0.5, 0.5, 0.0), up=(0.0, 0.0, 1.0),
                    width=4, height=4)
    with pytest.raises(ConfigError, match="camera.up"):
        backend.render(run.creation.scene, run.creation.tree, run.light.light, camera,
                       RenderOptions())


@pytest.mark.parametrize("width", ["1000000000000000000000000000000", "1.0e+30", "0", "-3"])
def test_camera_width_is_bounded(tmp_path, width):
    scene = _write(tmp_path, "scene.yaml", BOX_TEXT.replace("  width: 512\n", f"  width: {width}\n"))
    with pytest.raises(ConfigError, match="camera.width") as info:
        load_scene(scene)
    _one_line(info.value)


# ----- the memory guard -------------------------------------------------------------------
def _tiny_faces(count: int) -> Scene:
    rng = np.random.default_rng(0)
    origins = rng.uniform(0.0, 1.0, size=(count, 3))
    return Scene(faces=tuple(Face(f"f{i}", tuple(o), (1e-3, 0.0, 0.0), (0.0, 1e-3, 0.0),
                                  (0.5, 0.5, 0.5)) for i, o in enumerate(origins.tolist())))


def test_many_tiny_faces_are_refused_by_what_grows_with_their_pairs():
    """10,000 faces were estimated at 0.005 GiB and reached 7.8 GB in 60 s; the root round is
    chunked, but the final links of root pairs still grow with the F (F - 1) pairs."""
    with pytest.raises(ConfigError, match=r"face pairs: \d+\.\d\d GiB") as info:
        check_memory(_tiny_faces(10000), LinkConfig(64, 1 / 64), 8.0, "tiny.yaml")
    _one_line(info.value)


def test_thousands_of_faces_pass_the_guard_its_root_round_bounded_by_one_chunk():
    """3,000 faces (9 million root pairs, 8.6 GiB when every pair was queued at once) are
    within the default 8 GiB: the root round holds one chunk of pairs at a time."""
    scene = _tiny_faces(3000)
    estimate = check_memory(scene, LinkConfig(64, 1 / 64), 8.0, "tiny.yaml")
    parts = estimate_parts(scene, LinkConfig(64, 1 / 64))
    assert parts["root chunk"] == root_chunk() * BYTES_PER_ROOT_LINK < 2 ** 30 + 1
    assert estimate < 4 * 2 ** 30


def test_many_tiny_faces_in_a_file_are_refused_before_links(tmp_path):
    """3,000 faces under a limit of 1 GiB: their root round's estimate (a chunk of pairs and
    the final links the pairs may make) is over it."""
    faces = "".join(f"- {{name: f{i}, origin: [{i % 50 / 50}, {i // 50 / 60}, 0.5], u: [0.001, 0, 0],"
                    " v: [0, 0.001, 0], albedo: [0.5, 0.5, 0.5]}\n" for i in range(3000))
    scene = _write(tmp_path, "tiny.yaml", "faces:\n" + faces)
    result = runner.invoke(app, ["links", str(scene), "--bins", "64", "--amin", "1/64",
                                 "--memory-limit-gb", "1", "--out", str(tmp_path / "l.npz")])
    assert isinstance(result.exception, ConfigError), result.output
    assert "face pairs" in _one_line(result.exception)


def test_a_tiny_amin_is_refused_by_the_estimate_not_a_negative_number(box):
    estimate = estimate_bytes(box, LinkConfig(64, 1e-20))
    assert estimate > 2 ** 63  # int64 would have wrapped to a negative size
    with pytest.raises(ConfigError, match="GiB"):
        check_memory(box, LinkConfig(64, 1e-300), 8.0, "command line", "--memory-limit-gb")


def test_estimate_counts_the_image_and_the_kept_frames(box):
    config = LinkConfig(64, 1 / 16)
    plain = estimate_bytes(box, config)
    image = estimate_bytes(box, config, image=(1000, 1000))
    frames = estimate_bytes(box, config, image=(1000, 1000), frames=100)
    assert plain < image < frames
    with pytest.raises(ConfigError, match=r"\(frames: \d+\.\d\d GiB\)"):
        check_memory(box, config, 8.0, "a.yaml", image=(1024, 1024), frames=1000)


# ----- command-line values ------------------------------------------------------------------
def _render(tmp_path, *options):
    return runner.invoke(app, ["render", str(CORNELL_BOX), "--out", str(tmp_path / "x.png"),
                               "--bins", "16", "--amin", "1/4", *options])


@pytest.mark.parametrize("options, key", [
    (["--amin", "1e-20"], "--memory-limit-gb"),
    (["--size", "100000x100000"], "--size"),
    (["--size", "²x²"], "--size"),
    (["--size", "40000x40000"], "--size"),
    (["--exposure", "inf"], "--exposure"),
    (["--camera-position", "1e400,0,0", "--look-at", "0,0,0"], "--camera-position"),
    (["--camera-position", "0.5,0.5,3", "--look-at", "0.5,8,3"], "camera.up"),
    (["--bins", "99999999999999999999"], "--bins"),
    (["--bounces", "1000000000"], "--bounces"),
    (["--memory-limit-gb", "nan"], "--memory-limit-gb"),
])
def test_render_checks_options_before_any_work(tmp_path, monkeypatch, options, key):
    def no_links(*args, **kwargs):
        raise AssertionError("links were built before the options were checked")
    monkeypatch.setattr("framework.cli.options.run_light", no_links)
    result = _render(tmp_path, *options)
    assert isinstance(result.exception, ConfigError), result.output
    assert result.exception.key == key
    _one_line(result.exception)
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("options, key", [
    (["--amin", "1e-20"], "--memory-limit-gb"),
    (["--memory-limit-gb", "nan"], "--memory-limit-gb"),
    (["--bins", "65"], "--bins"),
])
def test_links_checks_options_before_any_work(tmp_path, options, key):
    result = runner.invoke(app, ["links", str(CORNELL_BOX), "--bins", "64", "--amin", "1/16",
                                 "--out", str(tmp_path / "l.npz"), *options])
    assert isinstance(result.exception, ConfigError), result.output
    assert result.exception.key == key
    assert not (tmp_path / "l.npz").exists()


@pytest.mark.parametrize("options, key", [
    (["--size", "²x²"], "--size"),
    (["--size", "30000x30000"], "--size"),
    (["--size", "8000x8000"], "memory_limit_gb"),
    (["--frames", "100000000"], "--frames"),
    (["--frames", "50000", "--size", "4096x4096"], "memory_limit_gb"),
    (["--bounces", "5000"], "--bounces"),
])
def test_animate_checks_options_before_any_work(tmp_path, options, key):
    scenario = _write(tmp_path, "a.yaml", DYNAMIC_TEXT)
    result = runner.invoke(app, ["animate", str(scenario), "--out", str(tmp_path / "a.gif"),
                                 "--results", str(tmp_path / "r"), *options])
    assert isinstance(result.exception, ConfigError), result.output
    assert result.exception.key == key
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml"]


@pytest.mark.parametrize("measure", ["{repeats: 10000000000}", "{warmup: 200000}",
                                     "{min_time_s: .inf}", "{min_time_s: 1.0e+9}",
                                     "{bounces: 5000}", "{repeats: 2, max_repeats: 10000000}"])
def test_measure_settings_that_would_run_for_days_are_refused(tmp_path, measure):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"scene: {CORNELL_BOX}\naxes: {{bins: [16], a_min: [1/4]}}\n"
                        f"measure: {measure}\n")
    with pytest.raises(ConfigError, match="measure"):
        load_scenario(scenario)
