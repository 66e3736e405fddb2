"""The OpenCL exclusive scan in both flavours (chunks, tiled), each forced on the device present
(PoCL here) through ``LINKBENCH_OPENCL_SCAN``: every variant against numpy.cumsum at lengths
around a tile, with the length on the device and the total written there too, and link
creation giving the same results with either flavour."""

from __future__ import annotations

import numpy as np
import pytest

cl = pytest.importorskip("pyopencl")

from backends.opencl import OpenCLBackend
from backends.opencl.kernels import scan
from framework.core.config import LinkConfig
from framework.core.errors import ConfigError
from framework.harness.measure.runs import link_creation
from tests.conftest import cornell_box
from tests.devices import usable, why_none

DEVICES = usable(OpenCLBackend)
FLAVOURS = ("chunks", "tiled")
#: Lengths by name: around one tile of the flavour's device (resolved per runtime and variant).
LENGTHS = ("0", "1", "2", "tile-1", "tile", "tile+1", "1000003")
#: Oracle code -> (children, final) of the decision variant (common.cl's codes).
DECISION_CHILDREN = np.array([0, 0, 4, 4, 16], np.int64)


@pytest.fixture(scope="module")
def runtime():
    if not DEVICES:
        pytest.skip(why_none(OpenCLBackend))
    return OpenCLBackend(DEVICES[0]).runtime


@pytest.fixture(params=FLAVOURS)
def flavour(request, monkeypatch):
    monkeypatch.setenv(scan.FLAVOUR_VARIABLE, request.param)
    return request.param


def _length(name: str, runtime, variant: str) -> int:
    tile = scan.tile_size(runtime, variant)
    return {"tile-1": tile - 1, "tile": tile, "tile+1": tile + 1}.get(name) or int(name)


def _values(variant: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(input values, what each adds to the scan as int64) for ``variant``."""
    rng = np.random.default_rng(seed)
    if variant == "decision":
        codes = rng.integers(0, 5, n).astype(np.int8)
        return codes, (DECISION_CHILDREN[codes] << 32) + (codes == 1)
    if variant == "flag":
        flags = (rng.random(n) < 0.3).astype(np.int8)
        return flags, flags.astype(np.int64)
    counts = rng.integers(0, 5, n).astype(np.int32)
    return counts, counts.astype(np.int64)


def _exclusive(added: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(added, dtype=np.int64)])


@pytest.mark.parametrize("variant", sorted(scan.VARIANTS))
@pytest.mark.parametrize("length", LENGTHS)
def test_scan_matches_cumsum(runtime, flavour, variant, length):
    n = _length(length, runtime, variant)
    values, added = _values(variant, n, seed=n)
    scanned = scan.exclusive_scan(runtime, variant, runtime.upload(values), n)
    got = runtime.to_host(scanned)
    assert got.dtype == scan.VARIANTS[variant][1] and got.shape == (n + 1,)
    np.testing.assert_array_equal(got, _exclusive(added))
    assert scan.scan_total(runtime, scanned) == int(added.sum())


@pytest.mark.parametrize("variant", sorted(scan.VARIANTS))
@pytest.mark.parametrize("length, capacity", [(0, 700), (1, 1), (1000, 5000), (40_001, 40_001),
                                              (99_999, 250_003)])
def test_scan_takes_its_length_from_the_device(runtime, flavour, variant, length, capacity):
    """Launches sized for ``capacity``, the length in n_at: values past it (here nonzero) are
    not summed, out[length] and total_at hold the total."""
    values, added = _values(variant, capacity, seed=capacity)
    dtype = scan.VARIANTS[variant][1]
    n_at = runtime.upload(np.array([length], np.int32))
    total_at = runtime.full(1, dtype, -1)
    scanned = scan.exclusive_scan(runtime, variant, runtime.upload(values), capacity, n_at,
                                  total_at)
    want = _exclusive(added[:length])
    np.testing.assert_array_equal(runtime.to_host(scanned, length + 1), want)
    assert runtime.to_host(total_at)[0] == want[-1]


@pytest.mark.parametrize("local", [1, 2, 32])
def test_tiled_scan_holds_for_any_power_of_two_group(runtime, monkeypatch, local):
    """Small tiles: many slices' carries and more tile sums than the partials' work-group."""
    monkeypatch.setenv(scan.FLAVOUR_VARIABLE, "tiled")
    monkeypatch.setitem(scan.TILE_LOCAL, runtime.named.kind, local)
    monkeypatch.setattr(scan, "_TILE_LOCAL_CHOSEN", {})
    assert scan.tile_size(runtime, "count") == local * scan.TILE_ITEMS
    n = 3 * scan.PARTIAL_GROUP * local * scan.TILE_ITEMS + 5
    values, added = _values("count", n, seed=local)
    scanned = scan.exclusive_scan(runtime, "count", runtime.upload(values), n)
    np.testing.assert_array_equal(runtime.to_host(scanned), _exclusive(added))


def test_tile_fits_the_device(runtime):
    for variant, (_, dtype) in scan.VARIANTS.items():
        local = scan.tile_local_size(runtime, variant)
        assert local & (local - 1) == 0 and local <= runtime.device.max_work_group_size
        assert 2 * local * np.dtype(dtype).itemsize <= runtime.device.local_mem_size


def test_an_unknown_flavour_is_a_config_error(runtime, monkeypatch):
    monkeypatch.setenv(scan.FLAVOUR_VARIABLE, "serial")
    with pytest.raises(ConfigError, match="LINKBENCH_OPENCL_SCAN.*'serial'.*chunks or tiled"):
        scan.exclusive_scan(runtime, "flag", runtime.full(4, np.int8, 1), 4)


@pytest.mark.parametrize("mode", ["staged", "fast"])
@pytest.mark.parametrize("method", ["ar", "iv"])
def test_link_creation_is_the_same_with_either_flavour(runtime, monkeypatch, mode, method):
    """Every scan of link creation (refinement, topology, push-down, IV compaction) is exact,
    so both flavours give identical link sets, trees and recoded links (fast: the second call,
    a replay of the plan that the first one observed). The links are a set: one-pass rounds
    write them in the order their work-groups claim, so links and recoded links are compared
    in a sorted order."""
    config = LinkConfig(64, 1 / 64, method, push_down=1)
    results = {}
    for name in FLAVOURS:
        monkeypatch.setenv(scan.FLAVOUR_VARIABLE, name)
        backend = OpenCLBackend(DEVICES[0])
        for _ in range(2 if mode == "fast" else 1):
            _, results[name] = link_creation(backend, cornell_box(), config, mode)
    chunks, tiled = results["chunks"], results["tiled"]
    assert len(chunks.links.sender) > 1000
    assert chunks.links.as_set() == tiled.links.as_set()
    for name, (want, got) in {"tree": (chunks.tree, tiled.tree),
                              "recoded": (chunks.recoded.take(chunks.recoded.order()),
                                          tiled.recoded.take(tiled.recoded.order()))}.items():
        for key, array in vars(want).items():
            np.testing.assert_array_equal(getattr(got, key), array, err_msg=f"{name}.{key}")


def test_tiled_scan_sets_its_ticket_back_and_replays(runtime, monkeypatch):
    """The last tile's work-group resets the runtime's ticket, so scans in a row, recorded and
    live, each see 0: a recording replayed three times between live scans scans right each time."""
    monkeypatch.setenv(scan.FLAVOUR_VARIABLE, "tiled")
    n = 5 * scan.tile_size(runtime, "count") + 3
    values, added = _values("count", n, seed=7)
    device_values = runtime.upload(values)
    with runtime.recording() as recording:
        recorded = scan.exclusive_scan(runtime, "count", device_values, n)
    for _ in range(3):
        recording.replay()
        live = scan.exclusive_scan(runtime, "count", device_values, n)
        np.testing.assert_array_equal(runtime.to_host(recorded), _exclusive(added))
        np.testing.assert_array_equal(runtime.to_host(live), _exclusive(added))
        assert runtime.to_host(scan._ticket(runtime))[0] == 0
