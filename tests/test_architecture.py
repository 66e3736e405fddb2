"""The house plan (docs/architecture.md), checked on the source: the layers of ``framework/``
import only downwards, nothing imports in a cycle, GPU libraries stay inside their backends, and
every first-party backend has the same skeleton."""

from __future__ import annotations

import ast

import pytest

from tests.imports import ROOT, backend_imports, cycles, first_party, import_graph, modules

# From the top down; a module may import its own layer or a lower one.
LAYERS = ("cli", "report", "harness", "dynamic", "flow", "core")
GPU_LIBRARIES = ("warp", "torch", "pyopencl", "cupy", "triton")
# Optional extras that framework/ imports only where they are used, so that without them
# nothing else changes (the cluster, the report's charts, the path tracer, NVML).
OPTIONAL_LIBRARIES = ("ray", "plotly", "mitsuba", "pynvml")
BACKENDS = ("reference", "warp", "torch", "opencl")
# Every backend's modules, one per stage group (docs/writing-a-backend.md).
SKELETON = ("backend", "device", "scene", "patch", "refine", "tree", "recode", "reduce", "light",
            "render")
OPTIONAL = ("fast",)  # where the backend declares a fused group
BACKEND_DECLARATION_MAX_LINES = 120


# Modules directly under framework/ and the layer each sits on: the backend toolkit gathers
# the contract and the flow's fast-path helpers.
TOP_LEVEL = {"toolkit": "flow", "__main__": "cli"}
# What a backend may import from the framework: the facade and the toolkit.
BACKEND_API = ("framework", "framework.toolkit")


def layer_of(module: str) -> str | None:
    """``framework.harness.measure.point`` -> ``harness``; the facade ``framework`` sits on ``core``,
    ``framework.toolkit`` on ``flow``."""
    parts = module.split(".")
    if parts[0] != "framework":
        return None
    if len(parts) == 1:
        return "core"
    return TOP_LEVEL.get(parts[1], parts[1])


def test_every_framework_module_is_in_a_layer():
    stray = [name for name in modules() if name.startswith("framework.")
             and layer_of(name) not in LAYERS and name != "framework.__main__"]
    assert stray == [], f"modules outside the layers {LAYERS}: {stray}"


def test_framework_imports_only_downwards():
    known = set(modules())
    upward = []
    for imp in import_graph():
        source, target = layer_of(imp.source), first_party(imp.target, known)
        if source is None or target is None or layer_of(target) is None:
            continue
        if source in LAYERS and LAYERS.index(layer_of(target)) < LAYERS.index(source):
            upward.append(f"{imp.source}:{imp.line} imports {target} "
                          f"({source} -> {layer_of(target)})")
    assert upward == [], "\n".join(upward)


def test_backends_use_only_the_contract_layers():
    """A backend builds on the contract and the flow (its fast paths reuse the framework's
    capacity plans), never on the harness, the reports or the command line."""
    known = set(modules())
    wrong = [f"{imp.source}:{imp.line} imports {imp.target}" for imp in import_graph()
             if imp.source.startswith("backends.")
             and (target := first_party(imp.target, known)) is not None
             and layer_of(target) not in (None, "core", "flow")]
    assert wrong == [], "\n".join(wrong)


def test_backends_import_only_the_facade_and_the_toolkit():
    """The backend toolkit is declared (docs/writing-a-backend.md): a backend imports
    ``framework`` or ``framework.toolkit``, no other framework module."""
    wrong = [f"{imp.source}:{imp.line} imports {imp.target}" for imp in import_graph()
             if imp.source.startswith("backends.") and imp.target.split(".")[0] == "framework"
             and imp.target not in BACKEND_API]
    assert wrong == [], "\n".join(wrong)


REPORTS_RULE = ("reports/ holds what the framework's public modules and libraries make, never a "
                "backend's internals: read a backend through Backend and its hooks (a linkbench "
                "command such as `linkbench profile`), or make backend-specific measurements a "
                "benchmark under tests/benchmarks/")


def test_reports_import_no_backend():
    found = backend_imports(ROOT / "reports")
    assert found == [], REPORTS_RULE + ":\n" + "\n".join(found)


def test_the_reports_rule_finds_a_backend_import_anywhere_in_a_file(tmp_path):
    script = tmp_path / "reports" / "gpu" / "probe.py"
    script.parent.mkdir(parents=True)
    script.write_text("import numpy\nfrom framework.core.stages import Backend\n"
                      "from backends.warp import device\n\n"
                      "def main():\n    import backends.opencl.device_runtime\n")
    assert backend_imports(tmp_path / "reports", tmp_path) == [
        "reports/gpu/probe.py:3 imports backends.warp.device",
        "reports/gpu/probe.py:6 imports backends.opencl.device_runtime"]


def test_no_import_cycles():
    known = set(modules())
    edges: dict[str, set[str]] = {}
    for imp in import_graph():
        target = first_party(imp.target, known)
        if target is not None and target != imp.source:
            edges.setdefault(imp.source, set()).add(target)
    assert cycles(edges) == []


def test_framework_imports_no_gpu_library_at_module_level():
    found = [f"{imp.source}:{imp.line} imports {imp.target}" for imp in import_graph()
             if imp.source.startswith("framework") and imp.top_level
             and imp.target.split(".")[0] in GPU_LIBRARIES + OPTIONAL_LIBRARIES]
    assert found == [], "\n".join(found)


def test_a_backend_imports_no_other_backend():
    found = [f"{imp.source}:{imp.line} imports {imp.target}" for imp in import_graph()
             if imp.source.startswith("backends.") and imp.target.startswith("backends.")
             and imp.source.split(".")[1] != imp.target.split(".")[1]]
    assert found == [], "\n".join(found)


def test_no_command_line_or_main_block_under_backends():
    offenders = []
    for name, path in modules().items():
        if not name.startswith("backends."):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""]
                if any(n.split(".")[0] in ("argparse", "typer", "click") for n in names):
                    offenders.append(f"{name}:{node.lineno} imports a command-line library")
            if isinstance(node, ast.Compare) and isinstance(node.left, ast.Name) \
                    and node.left.id == "__name__":
                offenders.append(f"{name}:{node.lineno} has a __main__ block")
    assert offenders == [], "\n".join(offenders)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_has_the_common_skeleton(backend):
    names = {name.split(".")[-1] for name in modules() if name.startswith(f"backends.{backend}.")}
    missing = [m for m in SKELETON if m not in names]
    assert missing == [], f"backends/{backend} lacks {missing} (docs/writing-a-backend.md)"


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_modules_are_named_for_the_skeleton(backend):
    """Beyond the skeleton, a module is named for the one it serves (``fast_plan`` beside
    ``fast``) or is device code under ``kernels/``, so two backends compare file by file."""
    prefix = f"backends.{backend}."
    odd = [name for name in modules() if name.startswith(prefix)
           and not name[len(prefix):].startswith("kernels")
           and name[len(prefix):].split("_")[0] not in SKELETON + OPTIONAL]
    assert odd == [], f"backends/{backend} has modules outside the skeleton: {odd}"


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_declaration_is_short(backend):
    lines = (ROOT / "backends" / backend / "backend.py").read_text().count("\n")
    assert lines <= BACKEND_DECLARATION_MAX_LINES, (
        f"backends/{backend}/backend.py has {lines} lines; the stages belong in its modules")


MAX_FILE_LINES = 400


def test_no_python_file_is_over_400_lines():
    """Small files (STYLE.md 12): every Python file of the project, tests and reports included."""
    long = [f"{path.relative_to(ROOT)}: {lines} lines" for path in sorted(ROOT.rglob("*.py"))
            if not any(part.startswith(".") for part in path.relative_to(ROOT).parts)
            and "build" not in path.relative_to(ROOT).parts
            and (lines := path.read_text().count("\n")) > MAX_FILE_LINES]
    assert long == [], "\n".join(long)
