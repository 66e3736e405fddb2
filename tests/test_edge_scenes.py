"""Edge scenes on every backend and in the reports: a scene without links, a face without links,
a run where every point errored; and torch's ray casting in chunks.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image
from typer.testing import CliRunner

from framework.cli.app import app
from framework.core.config import LinkConfig
from framework.core.outputs import CompactTree
from framework.core.registry import get_backend
from framework.harness.measure.runs import host_link_creation
from framework.core.scene import load_scene
from framework.harness.models.traffic import bounce_bytes, num_roots
from tests.test_output_paths import LIGHT_ARGS, PAIR

runner = CliRunner()
# A floor lit from above and a face under it that faces down: no face sees another, no links.
NO_LINKS = PAIR.replace(PAIR[PAIR.index("- {name: left"):PAIR.index("- {name: away")], "").replace(
    "[-2, -1, 0]", "[0, -1, 0]")


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _render(tmp_path, scene, name, backend_device) -> np.ndarray:
    backend, device = backend_device
    out = tmp_path / f"{name}.png"
    result = runner.invoke(app, ["render", str(scene), *LIGHT_ARGS, "--backend", backend,
                                 "--device", device, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return np.asarray(Image.open(out), dtype=np.int64)


def test_a_scene_without_links_renders_like_the_reference(tmp_path, backend_device):
    scene = _write(tmp_path, "nolinks.yaml", NO_LINKS)
    got = _render(tmp_path, scene, "got", backend_device)
    want = _render(tmp_path, scene, "want", ("reference", "cpu"))
    assert want.max() > 0  # the lamp and the directly lit floor are drawn
    assert np.abs(got - want).max() <= 1


def test_the_traffic_model_counts_the_roots_that_are_there(tmp_path):
    scene = load_scene(_write(tmp_path, "pair.yaml", PAIR))
    _, host = host_link_creation("reference", "cpu", scene, LinkConfig(16, 1 / 4))
    roots = num_roots(host.tree)
    assert roots == len(scene.faces)  # the face that sees nothing keeps its root
    patches = host.tree.num_patches
    assert bounce_bytes(10, patches, roots, 8, method_iv=False) > 0
    with pytest.raises(ValueError, match="not a compact tree"):
        bounce_bytes(10, patches, roots + 1, 8, method_iv=False)
    empty = CompactTree(*(np.zeros(0, dtype=np.int64) for _ in range(4)))
    assert num_roots(empty) == 0 and bounce_bytes(0, 0, 0, 8, method_iv=True) == 0


def _sweep(tmp_path, scene_text: str, backend: str, device: str, bounces: int = 1):
    tmp_path.mkdir(exist_ok=True)
    scene = _write(tmp_path, "scene.yaml", scene_text)
    scenario = _write(tmp_path, "sweep.yaml", (
        f"name: edge\nscene: {scene}\naxes: {{bins: [16], a_min: [1/4], method: [ar, iv], "
        f"backend: [{backend}], device: ['{device}']}}\n"
        f"measure: {{modes: [staged], warmup: 0, repeats: 1, bounces: {bounces}}}\n"))
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out)])
    return result, out


@pytest.mark.parametrize("text", [PAIR, NO_LINKS], ids=["a face without links", "no links"])
def test_bounce_bytes_are_what_the_tree_holds(tmp_path, backend_device, text):
    result, out = _sweep(tmp_path, text, *backend_device)
    assert result.exit_code == 0, result.output
    rows = pd.read_csv(out / "results.csv")
    light = rows[rows["stage"] == "IT1"]
    assert len(light) and not (light["bytes"] < 0).any(), light[["method", "bytes"]]
    bin_bytes = get_backend(backend_device[0]).light_bin_bytes
    if bin_bytes is None:
        return  # the backend counts its own bytes, or none
    summary = pd.read_csv(out / "summary.csv").set_index("method")
    roots = len(load_scene(tmp_path / "scene.yaml").faces)  # every face keeps its root
    for row in light[light["phase"] == "measure"].itertuples():
        counts = summary.loc[row.method]
        assert row.bytes == bounce_bytes(int(counts["NL"]), int(counts["NP"]), roots, 8,
                                         row.method == "iv", bin_bytes)


def test_report_site_on_runs_without_links_or_without_a_good_point(tmp_path, monkeypatch):
    result, out = _sweep(tmp_path / "a", NO_LINKS, "reference", "cpu", bounces=0)
    assert result.exit_code == 0, result.output
    site = runner.invoke(app, ["report", str(out), "--site", str(tmp_path / "site-a")])
    assert site.exit_code == 0, site.output
    monkeypatch.setattr("framework.harness.sweep.runner.measure_point", _raise)
    result, out = _sweep(tmp_path / "b", PAIR, "reference", "cpu")
    assert result.exit_code == 1, result.output  # every point errored
    site = runner.invoke(app, ["report", str(out), "--site", str(tmp_path / "site-b")])
    assert site.exit_code == 0, site.output
    written = {p.name for p in (tmp_path / "site-b").iterdir()}
    assert {"index.html", "table1.md", "links_per_second.png", "stages.png"} <= written


def _raise(*args, **kwargs):
    raise RuntimeError("broken")


def test_torch_rays_in_chunks_equal_rays_at_once():
    torch = pytest.importorskip("torch", reason="torch is not installed")
    from backends.torch.render import nearest_hits

    generator = torch.Generator().manual_seed(7)
    direction = torch.nn.functional.normalize(torch.randn(1000, 3, generator=generator), dim=1)
    origin, u, v = (torch.randn(12, 3, generator=generator) for _ in range(3))
    start = torch.tensor([0.1, 0.2, 0.3])
    whole = nearest_hits(start, direction, origin, u, v, chunk=len(direction))
    assert (whole[0] >= 0).sum() > 10  # some rays hit
    for chunk in (1, 7, 256):
        for got, want in zip(nearest_hits(start, direction, origin, u, v, chunk=chunk), whole):
            torch.testing.assert_close(got, want, rtol=0, atol=0)
