"""Property-based fuzzing of every input linkbench reads: scene, scenario and animated scenario
files, raw bytes, and command-line values.

Each generated input must end in success or in one line of linkbench's own errors
(``LinkbenchError``): never another exception, a hang (a 60 s alarm per example, far above the
milliseconds one takes), or a file written outside the test's directory. Inputs start from the
project's own files and are mutated at random paths with hostile values (huge integers, NaN,
wrong types, empty or nested collections, odd text).

Derandomized, so CI sees the same examples every run; ``LINKBENCH_FUZZ_EXAMPLES`` scales the
number of examples per test (e.g. 2000 for a long search).
"""

from __future__ import annotations

import contextlib
import copy
import os
import signal
from pathlib import Path
from typing import Any

import pytest
import yaml

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis (the test extra) is not installed")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from framework.cli.app import app  # noqa: E402
from framework.core.errors import LinkbenchError  # noqa: E402
from framework.core.scene import load_scene  # noqa: E402
from framework.harness.sweep.animation_file import load_animated_scenario  # noqa: E402
from framework.harness.sweep.scenario import load_scenario  # noqa: E402
from tests.conftest import CORNELL_BOX, ROOT  # noqa: E402
from tests.test_output_paths import PAIR  # noqa: E402

EXAMPLES = int(os.environ.get("LINKBENCH_FUZZ_EXAMPLES", "0")) or None
HANG_SECONDS = 60
BOX = yaml.safe_load(CORNELL_BOX.read_text())
SCENARIO = {"name": "fuzz", "scene": str(CORNELL_BOX),
            "axes": {"bins": [16, 64], "a_min": ["1/4", 0.0625], "method": ["ar", "iv"],
                     "push_down": [0, 1], "backend": ["reference"], "device": ["all"]},
            "zip": [["bins", "a_min"]], "exclude": [{"bins": 16, "method": "iv"}],
            "measure": {"modes": ["staged"], "warmup": 0, "repeats": 1},
            "memory_limit_gb": 8}
SCENARIO_INLINE = dict(SCENARIO, scene=BOX)
ANIMATED = yaml.safe_load((ROOT / "scenarios" / "dynamic.yaml").read_text())
ANIMATED["scene"] = str(CORNELL_BOX)
runner = CliRunner()


def fuzz(examples: int):
    """Derandomized settings with ``examples`` (scaled by LINKBENCH_FUZZ_EXAMPLES), no
    database (nothing written beside the tests) and no deadline (the alarm guards hangs)."""
    return settings(max_examples=EXAMPLES or examples, derandomize=True, database=None,
                    deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                          HealthCheck.too_slow])


@contextlib.contextmanager
def no_hang():
    """Fails the example if it runs for HANG_SECONDS (Unix; elsewhere a no-op)."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def alarm(signum, frame):
        raise AssertionError(f"an input ran for more than {HANG_SECONDS} s")
    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(HANG_SECONDS)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def outcome(call, *args, **kwargs) -> Any:
    """``call``'s result, or None where it raised a one-line LinkbenchError; anything else fails
    the example."""
    with no_hang():
        try:
            return call(*args, **kwargs)
        except LinkbenchError as error:
            assert "\n" not in str(error), str(error)
            return None


# ----- hostile values and mutations -------------------------------------------------------
HUGE = st.integers(min_value=10 ** 18, max_value=10 ** 400) | st.integers(max_value=-10 ** 18)
NUMBERS = (st.integers(-3, 600) | HUGE | st.floats(allow_nan=True, allow_infinity=True)
           | st.sampled_from([0, -0.0, 1e-320, 5e-324, 1e308, True, False]))
TEXT = st.sampled_from(["", "1/0", "1/1024", "nan", "²", "all", "ar", "iv", "tall_*", "centre",
                        "\x00", "é", "a" * 300]) | st.text(max_size=6)
LEAF = NUMBERS | TEXT | st.none()
HOSTILE = st.recursive(LEAF, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(TEXT, inner, max_size=3), max_leaves=8)


def _mutate(draw, data: Any, depth: int = 0) -> Any:
    """``data`` with one value, at a random path, replaced by a hostile one (or a key or an
    item added or removed)."""
    if not isinstance(data, (dict, list)) or not data or depth >= 8:
        return draw(HOSTILE)
    slots = sorted(data, key=str) if isinstance(data, dict) else range(len(data))
    slot = draw(st.sampled_from(slots))
    action = draw(st.sampled_from(["descend", "descend", "descend", "replace", "delete", "add"]))
    if action == "descend":
        data[slot] = _mutate(draw, data[slot], depth + 1)
    elif action == "replace":
        data[slot] = draw(HOSTILE)
    elif action == "delete":
        del data[slot]
    elif isinstance(data, dict):
        data[draw(TEXT)] = draw(HOSTILE)
    else:
        data.append(draw(HOSTILE))
    return data


@st.composite
def mutated(draw, base: dict) -> dict:
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        data = _mutate(draw, data)
    return data


def _write_yaml(directory: Path, data: Any) -> Path:
    path = directory / "input.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    return path


@pytest.fixture(scope="module", autouse=True)
def nothing_written_outside(tmp_path_factory):
    """The repository's top level and scenarios are as they were after the whole module."""
    def listing() -> list[str]:
        return sorted(str(p.relative_to(ROOT)) for top in (ROOT, ROOT / "scenarios")
                      for p in top.iterdir())
    before = listing()
    yield
    assert listing() == before


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A fresh current directory: relative outputs (``results/...``) land in it."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ----- the properties ---------------------------------------------------------------------
@fuzz(120)
@given(data=mutated(BOX))
def test_scene_files(workdir, data):
    outcome(load_scene, _write_yaml(workdir, data))


@fuzz(80)
@given(data=mutated(SCENARIO) | mutated(SCENARIO_INLINE))
def test_scenario_files(workdir, data):
    outcome(load_scenario, _write_yaml(workdir, data))


@fuzz(80)
@given(data=mutated(ANIMATED))
def test_animated_scenario_files(workdir, data):
    outcome(load_animated_scenario, _write_yaml(workdir, data))


YAML_PIECES = st.sampled_from(["a: 1\n", "a: &x [1]\n", "b: *x\n", "[", "]", "{", "}", "- ",
                               "  ", "\t", "? ", ": ", "!!binary zz", "!!timestamp x",
                               "2001-13-45", "<<: {a: 1}\n", "---\n", "%YAML 1.1\n", "#", "'",
                               '"\\', "\n", "9" * 50])


@fuzz(60)
@given(raw=st.binary(max_size=64) | st.lists(YAML_PIECES, max_size=30).map(
    lambda parts: "".join(parts).encode()))
def test_raw_bytes_as_every_kind_of_file(workdir, raw):
    path = workdir / "raw.yaml"
    path.write_bytes(raw)
    for load in (load_scene, load_scenario, load_animated_scenario):
        outcome(load, path)


def _cli_values():
    size = st.sampled_from(["512x512", "4x4", "0x4", "²x²", "1e3x1", "100000x100000", "x",
                            "8192x8193", "3X3"]) | TEXT
    vector = st.sampled_from(["0.5,0.5,3", "0.5,0.5,0", "0.5,8,3", "1e400,0,0", "nan,0,0",
                              "0,0", "a,b,c"]) | TEXT
    number = st.sampled_from(["1", "0", "-1", "nan", "inf", "1e30", "99999999999999999999",
                              "1/1024", "1e-20", "1/0"]) | TEXT
    options = {"--amin": number, "--bins": number, "--size": size, "--exposure": number,
               "--camera-position": vector, "--look-at": vector, "--fov": number,
               "--bounces": number, "--push-down": number, "--memory-limit-gb": number,
               "--method": st.sampled_from(["ar", "iv", "xx"])}
    return st.fixed_dictionaries({}, optional=options)


class LinksReached(Exception):
    """Raised instead of creating links: every option passed its checks."""


def _invoke(args: list[str], values: dict[str, str]) -> None:
    """Runs the command line; it must stop at LinksReached, a one-line LinkbenchError, or
    typer's own usage error (exit status 2: a non-integer --bins ...)."""
    for option, value in values.items():
        args += [option, value]
    with no_hang():
        result = runner.invoke(app, args)
    error = result.exception
    if isinstance(error, SystemExit):
        assert result.exit_code == 2, result.output
        return
    assert isinstance(error, (LinksReached, LinkbenchError)), (args, repr(error))
    assert "\n" not in str(error)


def _reached(*args, **kwargs):
    raise LinksReached


@fuzz(100)
@given(values=_cli_values())
def test_render_options(workdir, monkeypatch, values):
    monkeypatch.setattr("framework.cli.options.run_light", _reached)
    _invoke(["render", str(CORNELL_BOX), "--out", str(workdir / "x.png")], values)
    assert not (workdir / "x.png").exists()


ANIMATE_OPTIONS = {"--frames": st.sampled_from(["1", "0", "-1", "100000000", "x"]) | TEXT,
                   "--size": st.sampled_from(["64x64", "²x²", "8000x8000", "0x1"]) | TEXT,
                   "--bounces": st.sampled_from(["0", "3", "5000", "-1"]),
                   "--push-down": st.sampled_from(["0", "2", "3", "-1"]),
                   "--mode": st.sampled_from(["staged", "fast", "refinement", "x"])}


@fuzz(60)
@given(values=st.fixed_dictionaries({}, optional=ANIMATE_OPTIONS))
def test_animate_options(workdir, monkeypatch, values):
    monkeypatch.setattr("framework.cli.commands.animate.prepare_ms", _reached)
    scenario = workdir / "dynamic.yaml"
    scenario.write_text(yaml.safe_dump(ANIMATED))
    _invoke(["animate", str(scenario), "--out", str(workdir / "a.gif"), "--results",
             str(workdir / "r")], values)
    assert sorted(p.name for p in workdir.iterdir()) == ["dynamic.yaml"]


# ----- scenario names and output paths: nothing lands outside the test's directory ----------
NAMES = (st.sampled_from(["/tmp/escaped", "../x", "a/b/c", "../../../x", "..", ".", "", "~",
                          "$HOME", "-rf", "a" * 300, "nul\x00", "c:\\x", "é/ü"])
         | st.text(alphabet="ab./\\-_ é\x00~", max_size=12))
PIECES = st.sampled_from(["..", ".", "x.png", "y.npy", "d", "f", "fifo", "new", "",
                          "x.png", "y.npy", "new", "new"])  # new paths drawn more often
PATHS = st.lists(PIECES, min_size=1, max_size=3).map(lambda parts: "/".join(parts))


def _listing(directory: Path) -> set[str]:
    return {p.name for p in directory.iterdir()}


@pytest.fixture
def deep(tmp_path, monkeypatch):
    """A current directory three levels inside tmp_path (so ``../../..`` is still inside it),
    with a directory ``d``, a regular file ``f`` and a FIFO ``fifo``."""
    work = tmp_path / "a" / "b" / "c"
    (work / "d").mkdir(parents=True)
    (work / "f").write_text("f")
    os.mkfifo(work / "fifo")
    (tmp_path / "pair.yaml").write_text(PAIR)
    monkeypatch.chdir(work)
    return work


def _outside_unchanged(tmp_path: Path, before: set[str]) -> None:
    assert _listing(tmp_path.parent) == before
    assert (tmp_path / "a" / "b" / "c" / "fifo").is_fifo()
    assert (tmp_path / "a" / "b" / "c" / "d").is_dir()


@fuzz(40)
@given(name=NAMES)
def test_scenario_names_stay_inside_results(tmp_path, deep, name):
    before = _listing(tmp_path.parent)
    scenario = dict(SCENARIO, name=name, scene=str(tmp_path / "pair.yaml"),
                    axes={"bins": [16], "a_min": ["1/4"], "method": ["ar"],
                          "backend": ["reference"]}, zip=[], exclude=[])
    path = _write_yaml(tmp_path, scenario)
    with no_hang():
        result = runner.invoke(app, ["run", str(path)])
    error = result.exception
    assert result.exit_code == 0 or isinstance(error, LinkbenchError), (name, repr(error))
    assert "\n" not in str(error or "")
    event("run" if result.exit_code == 0 else type(error).__name__)
    for run in (deep / "results").iterdir():
        assert run.parent == deep / "results" and not run.name.startswith(".")
    assert sorted(_listing(tmp_path)) == ["a", "input.yaml", "pair.yaml"]
    _outside_unchanged(tmp_path, before)


@fuzz(60)
@given(out=PATHS, raw=st.none() | PATHS, force=st.booleans())
def test_output_paths_are_checked_before_any_write(tmp_path, deep, out, raw, force):
    before = _listing(tmp_path.parent)
    args = ["render", str(tmp_path / "pair.yaml"), "--bins", "16", "--amin", "1/4", "--bounces",
            "0", "--out", out, *(["--raw", raw] if raw is not None else []),
            *(["--force"] if force else [])]
    with no_hang():
        result = runner.invoke(app, args)
    error = result.exception
    assert result.exit_code == 0 or isinstance(error, LinkbenchError), (args, repr(error))
    assert "\n" not in str(error or "")
    event("written" if result.exit_code == 0 else type(error).__name__)
    if result.exit_code == 0:
        assert all(Path(p).is_file() for p in (out, raw) if p is not None)
    _outside_unchanged(tmp_path, before)
