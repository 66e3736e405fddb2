"""The reference backend's results, computed once per scene x configuration and reused.

Every measured mode of every point is gated against the reference (``harness.measure.point``), on
every backend and in every run, so the reference's link creation and light are kept: in memory
for the process, and on disk (``$LINKBENCH_CACHE``, else ``$XDG_CACHE_HOME/linkbench`` or
``~/.cache/linkbench``; ``LINKBENCH_CACHE=off`` keeps memory only). The key is a digest of the
scene's content, the configuration, the bounces, the linkbench version and the reference
backend's and the flow's sources, so an edit of either never serves a stale result. Each file
holds a digest of its key and arrays: a file that cannot be read, is not a regular file, or
was edited or renamed since (a tampered reference would make the backend under test look
wrong) is computed again and replaced. The digest guards against damage and mistakes, not
against someone who can write the cache and recompute it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import io
import os
import zipfile
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from framework.core.atomic import write_file
from framework.core.config import LinkConfig
from framework.core.geometry import SceneGeometry
from framework.core.outputs import CompactTree, LightField, LinkSet, RecodedLinks
from framework.core.registry import create_backend, get_backend
from framework.core.safe_read import open_regular
from framework.core.scene import Scene
from framework.harness.gate.conformance import HostLinkCreation
from framework.harness.sweep.resolved import digest_of, scene_digest

T = TypeVar("T")
CACHE_VARIABLE = "LINKBENCH_CACHE"
_LINK_FIELDS = {"links": ("sender", "receiver"), "tree": ("key", "level", "parent", "first_child"),
                "recoded": ("src", "dst", "kind", "weight", "dist")}
_LIGHT_FIELDS = ("incident", "exitant", "direct")


def cache_directory() -> Path | None:
    """Where reference results are kept on disk (None: memory only)."""
    chosen = os.environ.get(CACHE_VARIABLE)
    if chosen:
        return None if chosen.lower() == "off" else Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "linkbench" / "reference"


@functools.cache
def code_identity() -> str:
    """The linkbench version and a digest of the reference backend's and the flow's sources."""
    try:
        version = importlib.metadata.version("linkbench")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    import framework.flow as flow
    roots = [Path(inspect.getfile(get_backend("reference"))).parent,
             Path(inspect.getfile(flow)).parent]
    sources = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            sources.update(path.read_bytes())
    return f"{version}+{sources.hexdigest()[:16]}"


def key_of(scene: Scene, config: LinkConfig, bounces: int | None) -> str:
    """The cache key of one reference result (``bounces`` None: link creation); the light
    storage is no part of it (the reference's results are the dense storage's)."""
    return digest_of({"scene": scene_digest(scene), "config": dataclasses.asdict(config.dense()),
                      "bounces": bounces, "code": code_identity()})


CHECK = "_check"  # the array holding a file's digest
MAX_CACHE_BYTES = 2 * 2 ** 30


def content_digest(key: str, arrays: Any) -> str:
    """A digest of ``key`` (the file's name) and every array's name, dtype, shape and bytes."""
    digest = hashlib.sha256(key.encode())
    for name in sorted(n for n in arrays if n != CHECK):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _to_bytes(key: str, arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays, **{CHECK: np.array(content_digest(key, arrays))})
    return buffer.getvalue()


def _read(path: Path, decode: Callable[[Any], T]) -> T | None:
    """The value of a cache file whose digest matches its name and contents (None: absent,
    damaged, not a regular file, or edited or renamed since it was written)."""
    try:
        with open_regular(path, "reference cache file", MAX_CACHE_BYTES) as stream, \
                np.load(stream, allow_pickle=False) as arrays:
            loaded = {name: arrays[name] for name in arrays.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # ResultsError is a ValueError: a special or oversized file
    check = loaded.get(CHECK)
    if check is None or check.shape != () or str(check) != content_digest(path.stem, loaded):
        return None
    try:
        return decode(loaded)
    except (KeyError, TypeError, ValueError):
        return None


def cached_arrays(path: Path | None, compute: Callable[[], T],
                  encode: Callable[[T], dict[str, np.ndarray]],
                  decode: Callable[[Any], T]) -> tuple[T, bool]:
    """A value kept on disk as the arrays of one ``.npz`` file, with a digest of its name and
    arrays: a file edited, damaged or copied under another key's name is not trusted.

    Args:
        path: the cache file; None keeps nothing on disk.
        compute: makes the value where the file is absent or cannot be trusted.
        encode, decode: the value to named arrays, and back from a mapping of them.
    Returns:
        (the value, True when it was read from ``path``). A file that cannot be read or
        trusted is computed again and replaced (written atomically).
    """
    if path is not None:
        value = _read(path, decode)
        if value is not None:
            return value, True
    value = compute()
    if path is not None:
        payload = _to_bytes(path.stem, encode(value))
        write_file(path, lambda stream: stream.write(payload))
    return value, False


def _links_arrays(host: HostLinkCreation) -> dict[str, np.ndarray]:
    return {f"{part}.{name}": getattr(getattr(host, part), name)
            for part, names in _LINK_FIELDS.items() for name in names}


def _links_from(arrays) -> HostLinkCreation:
    parts = {part: [arrays[f"{part}.{name}"] for name in names]
             for part, names in _LINK_FIELDS.items()}
    return HostLinkCreation(links=LinkSet(*parts["links"]), tree=CompactTree(*parts["tree"]),
                            recoded=RecodedLinks(*parts["recoded"]))


class ReferenceResults:
    """Reference link creation and light per scene x configuration, in memory and on disk.

    Attributes:
        computed: how many results this instance computed (not read from memory or disk).
    """

    def __init__(self):
        self._memory: dict[str, object] = {}
        self.computed = 0

    def _get(self, key: str, compute: Callable[[], object], encode, decode):
        if key in self._memory:
            return self._memory[key]
        directory = cache_directory()
        path = None if directory is None else directory / f"{key}.npz"
        value, read = cached_arrays(path, compute, encode, decode)
        self.computed += not read
        self._memory[key] = value
        return value

    def links(self, geometry: SceneGeometry) -> HostLinkCreation:
        """Host link creation of the reference backend for ``geometry``'s scene and config."""
        from framework.harness.measure.runs import link_creation

        def compute() -> HostLinkCreation:
            return link_creation(create_backend("reference", "cpu"), geometry.scene,
                                 geometry.config)[1]
        return self._get(key_of(geometry.scene, geometry.config, None), compute,
                         _links_arrays, _links_from)

    def light(self, scene: Scene, config: LinkConfig, bounces: int) -> LightField:
        """The reference's light after ``bounces`` bounces, in the dense storage."""
        from framework.harness.measure.runs import light_run

        def compute() -> LightField:
            return light_run(create_backend("reference", "cpu"), scene, config.dense(),
                             bounces).field
        return self._get(key_of(scene, config, bounces), compute,
                         lambda f: {name: getattr(f, name) for name in _LIGHT_FIELDS},
                         lambda a: LightField(*(a[name] for name in _LIGHT_FIELDS)))


REFERENCE = ReferenceResults()
