"""Bad scene files, scenarios and parameters give errors naming file, key, observed, expected."""

from __future__ import annotations

import textwrap

import pytest

from framework.core.config import LinkConfig, check_bins, parse_amin
from framework.core.errors import ConfigError
from framework.core.scene import load_scene
from framework.harness.sweep.scenario import load_scenario
from tests.conftest import CORNELL_BOX

GOOD_FACE = "{name: a, origin: [0, 0, 0], u: [1, 0, 0], v: [0, 1, 0], albedo: [0.5, 0.5, 0.5]}"


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize("face, key, fragment", [
    ("{name: flat, origin: [0, 0, 0], u: [1, 0, 0], v: [2, 0, 0], albedo: [0.5, 0.5, 0.5]}",
     "faces[1](flat).u x faces[1](flat).v", "non-zero area for face 'flat'"),
    ("{name: bad, origin: [0, .nan, 0], u: [1, 0, 0], v: [0, 1, 0], albedo: [0.5, 0.5, 0.5]}",
     "faces[1](bad).origin", "3 finite numbers"),
    ("{name: dim, origin: [0, 0, 0], u: [1, 0, 0], v: [0, 1, 0], albedo: [1.5, 0.5, 0.5]}",
     "faces[1](dim).albedo", "components in [0.0, 1.0]"),
    ("{name: odd, origin: [0, 0, 0], u: [1, 0, 0], v: [0, 1, 0], albedo: [0.5, 0.5, 0.5], colour: 1}",
     "faces[1].colour", "unknown key"),
    ("{origin: [0, 0, 0], u: [1, 0, 0], v: [0, 1, 0], albedo: [0.5, 0.5, 0.5]}",
     "faces[1].name", "non-empty printable string"),
])
def test_bad_faces_name_the_face_and_key(tmp_path, face, key, fragment):
    path = _write(tmp_path, "scene.yaml", f"faces:\n- {GOOD_FACE}\n- {face}\n")
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    assert info.value.key == key
    assert str(path) in str(info.value)
    assert fragment in str(info.value)


def test_malformed_yaml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="valid YAML"):
        load_scene(_write(tmp_path, "broken.yaml", "faces: [\n"))
    with pytest.raises(ConfigError, match="readable scene file"):
        load_scene(tmp_path / "absent.yaml")


@pytest.mark.parametrize("value, fragment", [(65, "e.g. 64 or 100"), (0, "4 k^2"), ("64", "4 k^2")])
def test_bins_must_be_four_k_squared(value, fragment):
    with pytest.raises(ConfigError, match=fragment.replace("^", r"\^")):
        check_bins(value)


def test_amin_accepts_fractions_and_rejects_nonpositive():
    assert parse_amin("1/1024") == 1 / 1024
    assert parse_amin(0.25) == 0.25
    for bad in ("0", -1, "x", "1/0", True):
        with pytest.raises(ConfigError):
            parse_amin(bad)


def _scenario(tmp_path, body):
    return _write(tmp_path, "scenario.yaml", f"scene: {CORNELL_BOX}\n" + textwrap.dedent(body))


@pytest.mark.parametrize("body, key, fragment", [
    ("axes: {bins: [64, 48], a_min: [1/16], method: [ar]}\n", "axes.bins[1]", "4 k^2"),
    ("axes: {bins: [64], a_min: [1/16, 0], method: [ar]}\n", "axes.a_min[1]", "A_min > 0"),
    ("axes: {bins: [64], a_min: [1/16], method: [xx]}\n", "axes.method[0]", "one of"),
    ("axes: {bins: [64], a_min: [1/16], method: [ar], colour: [1]}\n", "axes.colour", "unknown axis"),
    ("axes: {bins: [64], a_min: [1/16], method: [ar]}\nrepeat: 3\n", "repeat", "unknown key"),
    ("axes: {bins: [64], a_min: [1/16]}\n", "axes.method", "missing"),
    ("axes: {bins: [64], a_min: [1/16], method: [ar]}\nmeasure: {repeats: 0}\n",
     "measure.repeats", "an integer from 1 to"),
    ("axes: {bins: [64, 256], a_min: [1/16], method: [ar]}\nzip: [[bins, a_min]]\n",
     "zip[0]", "equal length"),
    ("axes: {bins: [64], a_min: [1/16], method: [ar]}\nexclude: [{bins: 64}]\n",
     "exclude", "at least one point"),
    ("axes: {bins: [256], a_min: [1/1000000], method: [ar]}\n", "memory_limit_gb", "GiB"),
])
def test_bad_scenarios_name_file_and_key(tmp_path, body, key, fragment):
    path = _scenario(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert str(path) in str(info.value)
    assert fragment in str(info.value)


def test_memory_estimate_is_in_the_message(tmp_path):
    path = _scenario(tmp_path, "axes: {bins: [256], a_min: [1/1000000], method: [ar]}\n")
    with pytest.raises(ConfigError, match=r"estimated \d+\.\d\d GiB"):
        load_scenario(path)


def test_axes_expand_as_product_with_zip_and_exclusions(tmp_path):
    path = _scenario(tmp_path, """\
        axes: {bins: [64, 256], a_min: [1/16, 1/64], method: [ar, iv], push_down: [0, 1]}
        zip: [[bins, a_min]]
        exclude: [{bins: 256, method: iv}, {push_down: 1, method: ar}]
        """)
    configs = [p.config for p in load_scenario(path).points]
    assert len(configs) == 2 * 2 * 2 - 2 - 2
    assert LinkConfig(64, 1 / 16, "iv", 1) in configs
    assert LinkConfig(256, 1 / 64, "ar", 0) in configs
    assert all((c.bins, c.a_min) in ((64, 1 / 16), (256, 1 / 64)) for c in configs)


def test_committed_scenarios_load():
    from tests.conftest import ROOT
    sizes = {}
    for name in ("table1", "table2", "smoke", "default"):
        sizes[name] = len(load_scenario(ROOT / "scenarios" / f"{name}.yaml").points)
    assert sizes["table1"] == 16
    assert sizes["table2"] == 2
